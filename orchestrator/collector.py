"""What the orchestrator hears of a trial: its event log, its summary, its errors."""
from __future__ import annotations

from protocol import keys
from protocol.codec import DecodeError, receive
from protocol.messages import InvalidMessage


class Collector:
    def __init__(self, bus, trial_id: str):
        self.trial = trial_id
        self.events: list[dict] = []
        self.summary: dict | None = None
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
            self.events.append(r)

    def _summary(self, m):
        self.summary = m["summary"]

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
