"""The project's own tools, run from the repository's root: the reference trials' fingerprints
(`reference_logs.py`) and the import contract import-linter has no type for (`import_contracts.py`)."""
