"""Running trials: one trial with every service in this process or each in its own process over a
Zenoh router (`trial`), the collector that records its event log (`collector`), the checks of a
config against what is installed (`installed`), the services of a trial by role (`services`),
sweeps as grids of configs (`sweep`) run by the local runner (`runner`) or on a pool of Zenoh
workers (`pool`), the workers and routers themselves (`worker`), a local cluster of them
(`cluster`), the router's logins and key rules (`security`), and the learning trials of the
visual search (`search_trials`)."""
