"""Bridges from gazelab's protocol to other middlewares' wire formats (docs/ros2.md).

A bridge speaks gazelab's protocol (protocol/) on one side, through the service shell's Zenoh
config (services/runtime/bus.py), and another system's wire format on the other. It imports no
science, no driver and no orchestrator (pyproject.toml, [tool.importlinter]).
"""
