"""The orchestrator: the top floor, which runs trials and sweeps and turns them into results.

It may import every floor below (protocol, the robot description, the service shell, the
science, the drivers); nothing below imports it (pyproject.toml's import contracts). Its rooms:

* `cli/`: the `gazelab` command line, the only place argparse lives.
* `run/`: running trials: one trial (local or Zenoh), its collector, sweeps and their grid, the
  local runner, the worker pool, workers and routers, the local cluster, the router's security.
* `results/`: the SQLite results store, its export, and its answers on a router.
* `measures/`: pure functions of one trial's event log: the score, Johansson's metrics.
* `report/`: from many trials to the report: statistics, the paper's claims, the analysis,
  figures and the report's document writers.
* `conformance/`: the conformance suite a robot driver is checked by.
"""
