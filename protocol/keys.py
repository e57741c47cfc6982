"""Key expressions (docs/architecture.md, 'Protocol'): gazelab/<trial>/<service>/<topic>.

One trial's traffic lives under its own prefix, so it never reaches another trial's services.
Who publishes and who reads each key is declared once, in protocol/graph.py.
"""
from __future__ import annotations

import re

ROOT = "gazelab"
_ID = re.compile(r"^[A-Za-z0-9_.-]+$")


def _check(part: str) -> str:
    if not isinstance(part, str) or not _ID.match(part):
        raise ValueError(f"key part {part!r} may only hold letters, digits, '_', '.', '-'")
    return part


def trial(trial_id: str) -> str:
    """Prefix of all traffic of one trial."""
    return f"{ROOT}/{_check(trial_id)}"


# -- routing tags -------------------------------------------------------------------------
# An event (and the beliefs that answer it) is published under a tag saying who must act on it:
# "frame" or "arm", then "+<arm>" for every arm that must answer, e.g. "frame+left", "arm+right".
# Each service subscribes to the tags it needs, so nobody decodes traffic it would drop.
def event_tag(frame: bool, acting) -> str:
    return ("frame" if frame else "arm") + "".join(f"+{_check(a)}" for a in acting)


def any_tag() -> str:                # every event
    return "*"


def frame_tags() -> str:             # perception, gaze: the events that end a fixation
    return "frame$*"


def arm_event_tags() -> str:        # memory: the events that end an arm's action (frames come via perception)
    return "arm$*"


def arm_tags(arm: str) -> str:       # an arm: the events it must answer
    return f"$*+{_check(arm)}$*"


# -- simulator / robot driver -------------------------------------------------------------
def sim_event(t: str, tag: str) -> str:   # an event of the trial (its tag: who must act on it)
    return f"{trial(t)}/sim/event/{tag}"


def sim_log(t: str) -> str:         # event-log records (fixations, actions, outcomes)
    return f"{trial(t)}/sim/log"


def sim_summary(t: str) -> str:     # the trial's scored summary at its end
    return f"{trial(t)}/sim/summary"


# -- perception, memory, arms, gaze -------------------------------------------------------
def observations(t: str) -> str:    # perception's triangulated observations
    return f"{trial(t)}/perception/observations"


def beliefs(t: str, tag: str) -> str:     # memory's beliefs after every event, under its tag
    return f"{trial(t)}/memory/beliefs/{tag}"


def belief_query(t: str) -> str:    # memory queryable: beliefs consistent with observation seq >= N
    return f"{trial(t)}/memory/query"


def arm_command(t: str, arm: str) -> str:   # an arm's command (its state, action and target)
    return f"{trial(t)}/arm/{_check(arm)}/command"


def gaze_command(t: str) -> str:    # where to look next
    return f"{trial(t)}/gaze/command"


# -- control and errors -------------------------------------------------------------------
def control(t: str) -> str:         # start / stop
    return f"{trial(t)}/@control"


def ready(t: str, service: str) -> str:   # a service joined the trial
    return f"{trial(t)}/@ready/{_check(service)}"


def ready_all(t: str) -> str:
    return f"{trial(t)}/@ready/*"


def orchestrator_token(t: str) -> str:   # liveliness token of the orchestrator running the trial
    return f"{trial(t)}/@orchestrator"


def errors(t: str, sender: str) -> str:   # a rejected message or a failure, under its sender's login
    return f"{trial(t)}/@errors/{_check(sender)}"


def errors_all(t: str) -> str:      # the orchestrator: every sender's errors
    return f"{trial(t)}/@errors/*"


def sender(key: str) -> str:
    """The login a key speaks for: its last chunk (@errors/<sender>, @ready/<sender>). The router's
    rules let each login publish only under its own name (protocol/graph.py), so a receiver takes
    the sender from the key, never from a field of the payload."""
    return str(key).rsplit("/", 1)[-1]


# -- workers (long-lived processes, docs/architecture.md, 'Scale') -----------------
def worker_token(kind: str, worker_id: str) -> str:   # liveliness token of a worker process
    return f"{ROOT}/@workers/{_check(kind)}/{_check(worker_id)}"


def workers(kind: str = "*") -> str:
    return f"{ROOT}/@workers/{kind}/*"


def worker_assign(kind: str, worker_id: str) -> str:  # join a trial / leave it
    return f"{worker_token(kind, worker_id)}/assign"


def parse_worker_token(key: str) -> tuple[str, str]:
    parts = str(key).split("/")
    return parts[2], parts[3]


# -- results (orchestrator/results/server.py: answered from the results store) ---------------
RESULTS = f"{ROOT}/@results"


def results_all() -> str:                 # the results server's queryable
    return f"{RESULTS}/**"


def results_trial(trial_id: str) -> str:  # a trial's summary
    return f"{RESULTS}/trial/{_check(trial_id)}"


def results_sweep(name: str) -> str:      # a sweep's trials: id, strategy, settings, status, placed
    return f"{RESULTS}/sweep/{_check(name)}"


def results_sweep_summary(name: str) -> str:   # per experiment, strategy and value: n, mean placed
    return f"{results_sweep(name)}/summary"


def parse_results_key(key: str) -> tuple[str, str]:
    """('trial', id) | ('sweep', name) | ('summary', name); ValueError saying why for any other key."""
    parts = str(key).split("/")
    if parts[:2] == [ROOT, "@results"]:
        rest = parts[2:]
        if len(rest) == 2 and rest[0] == "trial":
            return "trial", _check(rest[1])
        if len(rest) == 2 and rest[0] == "sweep":
            return "sweep", _check(rest[1])
        if len(rest) == 3 and rest[0] == "sweep" and rest[2] == "summary":
            return "summary", _check(rest[1])
    raise ValueError(f"{key!r} is not a results key: ask {RESULTS}/trial/<id>, {RESULTS}/sweep/<name> "
                     f"or {RESULTS}/sweep/<name>/summary")
