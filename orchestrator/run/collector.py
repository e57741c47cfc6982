"""What the orchestrator hears of a trial: its event log, its summary, its errors; and its score.

Every error is taken as its sender's: the key it came on names the login that may publish there
(gazelab/<trial>/@errors/<login>, protocol/graph.py), and one whose `service` field names another
is itself rejected, not believed. What was rejected during the trial, by whom and why first, is
the trial's `interference` (docs/security.md, 'A trial that was interfered with says so').

The driver's summary says how the run went (status, times, events); the score (objects placed,
fixations, ...) is the orchestrator's, computed from the event log when its end record comes
(orchestrator/measures/scoring.py) and written into that record and the summary.
"""
from __future__ import annotations

from orchestrator.measures.scoring import score, with_score
from orchestrator.results.snapshots import Recorder
from protocol import keys
from protocol.codec import DecodeError, receive
from protocol.messages import InvalidMessage


class Collector:
    """`snapshots`: also keep the clouds memory believed after each fixation (the beliefs of the frame
    events, thinned: orchestrator/results/snapshots.py), for `gazelab replay`."""

    def __init__(self, bus, trial_id: str, snapshots: bool = True):
        self.trial = trial_id
        self.events: list[dict] = []
        self.driver_summary: dict | None = None
        self.score: dict | None = None
        self.errors: list[dict] = []
        self.fatal: str | None = None
        self.malformed = 0              # messages the orchestrator itself rejected
        self.first_rejected: tuple[str, str] | None = None     # (service, why) of the first rejection heard
        self._logged: set[int] = set()
        self.handles = [bus.subscribe(keys.sim_log(trial_id), self._on("log", self._log)),
                        bus.subscribe(keys.sim_summary(trial_id), self._on("summary", self._summary)),
                        bus.subscribe(keys.errors_all(trial_id), self._on("error", self._error, with_key=True))]
        self.snapshots = Recorder()
        if snapshots:
            self.handles.append(bus.subscribe(keys.beliefs(trial_id, keys.frame_tags()), self._beliefs))

    def _on(self, typ, fn, with_key=False):
        def cb(key, payload):
            try:
                msg = receive(payload, typ)
            except (DecodeError, InvalidMessage) as e:
                self.reject(f"{key}: {e}")
                return
            fn(key, msg) if with_key else fn(msg)
        return cb

    def _beliefs(self, key, payload):
        """A frame event's beliefs, kept as a snapshot. Not the orchestrator's to judge: one that does
        not decode is left out of the snapshots and not counted (the services that act on it count it)."""
        try:
            msg = receive(payload, "beliefs")
        except (DecodeError, InvalidMessage):
            return
        self.snapshots.add(msg)

    def reject(self, why: str):
        """A message the orchestrator itself refuses: counted, and the first one's reason kept."""
        self.malformed += 1
        if self.first_rejected is None:
            self.first_rejected = ("orchestrator", why[:500])

    def _log(self, m):
        for r in m["records"]:
            if r["seq"] in self._logged:          # a record number comes once: a repeat is dropped
                self.reject(f"{keys.sim_log(self.trial)}: log record {r['seq']} came twice")
                continue
            self._logged.add(r["seq"])
            if r["source"] == "trial" and r["kind"] == "end" and self.score is None:
                self.score = score(self.events)        # the end record is the log's last
                r = {**r, "data": with_score(r["data"], self.score)}
            self.events.append(r)

    def _summary(self, m):
        self.driver_summary = m["summary"]

    @property
    def summary(self) -> dict | None:
        """The trial's summary, scored; None until both the driver's summary and the log's end are in."""
        if self.driver_summary is None or self.score is None:
            return None
        return with_score(self.driver_summary, self.score)

    def _error(self, key, m):
        sender = keys.sender(key)
        if m["service"] != sender:
            # a login speaks only for itself: the router let `sender` publish here, nothing more
            self.reject(f"{key}: an error from the {sender} login names service {m['service']!r} "
                        f"({'fatal' if m['fatal'] else 'not fatal'}: {m['error'][:200]!r}); not believed")
            return
        self.errors.append(m)
        if not m["fatal"] and self.first_rejected is None:
            self.first_rejected = (sender, m["error"][:500])
        if m["fatal"] and self.fatal is None:
            self.fatal = f"{m['service']}: {m['error']}"

    @property
    def finished(self) -> bool:
        return self.summary is not None or self.fatal is not None

    def rejected(self) -> dict[str, int]:
        """Malformed or unexpected messages counted by each service (and by the orchestrator)."""
        out: dict[str, int] = {}
        for e in self.errors:
            out[e["service"]] = max(out.get(e["service"], 0), e["count"])
        if self.malformed:
            out["orchestrator"] = self.malformed
        return {k: v for k, v in sorted(out.items()) if v}

    def interference(self) -> str | None:
        """One line saying that messages were rejected during the trial, how many, by whom, and the
        first one's reason; None for a trial nothing was rejected in."""
        counts = self.rejected()
        if not counts:
            return None
        total = sum(counts.values())
        line = (f"{total} message{'s' if total != 1 else ''} rejected ("
                + ", ".join(f"{k} {v}" for k, v in counts.items()) + ")")
        if self.first_rejected is not None:
            line += f"; the first, by {self.first_rejected[0]}: {self.first_rejected[1]}"
        return line

    def with_rejected(self, summary: dict) -> dict:
        """The trial's summary with its counts of rejected messages and, if any, its interference."""
        out = {**summary, "rejected": self.rejected()}
        if (why := self.interference()) is not None:
            out["interference"] = why
        return out

    def first_rejection(self) -> str:
        """For a failed trial's error: the first rejected message, by whom and why ('' if none)."""
        if self.first_rejected is None:
            return ""
        return f"; the first message rejected, by {self.first_rejected[0]}: {self.first_rejected[1]}"
