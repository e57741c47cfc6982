"""Drivers by name: the `gazelab.drivers` entry point group (docs/architecture.md, 'The seam').

A driver is a class built like every service, `Driver(trial_id, config, bus, robot)`, most
simply a subclass of `robots.runtime.DriverRuntime`. A package makes its driver known by
declaring it in its own pyproject.toml, e.g.

    [project.entry-points."gazelab.drivers"]
    myrobot = "myrobot.driver:MyRobotDriver"

and a trial chooses it with `TrialConfig.driver` (`gazelab trial --driver myrobot`). gazelab's
own: `sapien` (robots/sapien_sim/driver.py).
"""
from __future__ import annotations

import functools
from importlib.metadata import entry_points

from protocol.errors import GazelabError

GROUP = "gazelab.drivers"
DEFAULT_DRIVER = "sapien"


class UnknownDriver(GazelabError, LookupError):
    """A driver name no installed package registers; the message lists the ones there are."""
    exit_code = 2


@functools.lru_cache(maxsize=1)
def _entries() -> dict:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def driver_names() -> tuple[str, ...]:
    """The names of the installed drivers."""
    return tuple(sorted(_entries()))


def driver_class(name: str):
    """The driver class registered under `name` (imported now: a worker loads only its own)."""
    ep = _entries().get(name)
    if ep is None:
        have = ", ".join(driver_names()) or "none (is gazelab installed? `make setup`)"
        raise UnknownDriver(f"unknown driver {name!r}; installed drivers: {have}")
    return ep.load()
