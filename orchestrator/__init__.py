"""The orchestrator: trial runner (local or Zenoh), workers and router, results store, CLI."""
