"""Robots: a robot is a description (robots/*.toml) plus a driver that speaks the protocol.

`robots.description` loads and validates a description; `robots.sapien_sim` is the simulated
robot (SAPIEN physics + the discrete-event clock of docs/architecture.md, 'Time').
"""
