"""What the orchestrator hears of a trial: its event log, its summary, its errors; and its score.

The driver's summary says how the run went (status, times, events); the score (objects placed,
fixations, ...) is the orchestrator's, computed from the event log when its end record comes
(orchestrator/measures/scoring.py) and written into that record and the summary.
"""
from __future__ import annotations

from orchestrator.measures.scoring import score, with_score
from protocol import keys
from protocol.codec import DecodeError, receive
from protocol.messages import InvalidMessage


class Collector:
    def __init__(self, bus, trial_id: str):
        self.trial = trial_id
        self.events: list[dict] = []
        self.driver_summary: dict | None = None
        self.score: dict | None = None
        self.errors: list[dict] = []
        self.fatal: str | None = None
        self.malformed = 0              # messages the orchestrator itself rejected
        self._logged: set[int] = set()
        self.handles = [bus.subscribe(keys.sim_log(trial_id), self._on("log", self._log)),
                        bus.subscribe(keys.sim_summary(trial_id), self._on("summary", self._summary)),
                        bus.subscribe(keys.errors(trial_id), self._on("error", self._error))]

    def _on(self, typ, fn):
        def cb(key, payload):
            try:
                fn(receive(payload, typ))
            except (DecodeError, InvalidMessage):
                self.malformed += 1
        return cb

    def _log(self, m):
        for r in m["records"]:
            if r["seq"] in self._logged:          # a record number comes once: a repeat is dropped
                self.malformed += 1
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

    def _error(self, m):
        self.errors.append(m)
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
