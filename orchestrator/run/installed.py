"""A trial's configuration checked against what this installation has: the registered drivers
and the shipped robot descriptions. It runs where a trial is built (the CLI, a sweep's grid, the
trial runners); TrialConfig (protocol/config.py) checks only its own fields.
"""
from __future__ import annotations

from protocol.config import ConfigError, TrialConfig
from robots.description import DescriptionError, is_path, known_robots, robot_named
from robots.registry import driver_names


def check_installed(config: TrialConfig) -> TrialConfig:
    """The config, checked against what is installed (ConfigError, one line, if it does not fit):
    its driver is registered (robots/registry.py), its robot a description this host knows (shipped,
    registered by a package, received by content) or the path of one, and its
    field of view lies within that robot's camera's range. TrialConfig checks its own fields
    only: the protocol knows neither the driver registry nor the robot descriptions."""
    if config.driver not in driver_names():
        raise ConfigError(f"unknown driver {config.driver!r}; installed drivers: {', '.join(driver_names()) or 'none'}")
    if config.robot and config.robot not in known_robots() and not is_path(config.robot):
        raise ConfigError(f"robot must name a robot description ({', '.join(known_robots())}: shipped or "
                          f"registered in gazelab.robots) or be the path of a .toml file, got {config.robot!r}")
    try:
        (h0, v0), (h1, v1) = robot_named(config.robot).camera.fov_range()
    except DescriptionError as e:
        raise ConfigError(str(e)) from None
    for name, x, lo, hi in (("horizontal", config.fov[0], h0, h1), ("vertical", config.fov[1], v0, v1)):
        if not lo <= x <= hi:
            raise ConfigError(f"--fov {name} angle must be a finite number in [{lo:g}, {hi:g}] degrees "
                              f"(the camera's range), got {x!r}")
    return config
