"""The results: the SQLite store of trials and their event logs (`store`), its export to CSV or
Parquet (`export`), and its answers to queries on a router (`server`, gazelab/@results/**)."""
