"""Every gaze strategy by its name (protocol/config.py's STRATEGIES): the paper's three models of
Sec. 3.5 (models.py: Unc, RU, RUG) and the baselines (strategies.py: random, round robin, oracle)."""
from __future__ import annotations

import numpy as np

from services.gaze.models import RU, RUG, Unc
from services.gaze.strategies import OracleGaze, RandomGaze, RoundRobinGaze, Strategy


def strategies() -> dict[str, type[Strategy]]:
    return {c.name: c for c in (Unc, RU, RUG, RandomGaze, RoundRobinGaze, OracleGaze)}


def make_strategy(name: str, rng: np.random.Generator, **kw) -> Strategy:
    table = strategies()
    if name not in table:
        raise ValueError(f"unknown strategy {name!r}; choose one of: {', '.join(table)}")
    return table[name](rng, **kw)
