"""Memory service: keeps the visual memory and publishes beliefs after every sim event.

reads:  sim/event of the events that end an arm's action; perception/observations, which carry
        the events that end a fixation (each event n comes once, from one of the two)
writes: memory/beliefs (seq n = the memory after applying event n, tagged like the event and
        repeating who acts and the arms' results, so an arm or the gaze reads one message per event)
oracle trials (the upper bound, not in the paper): the events carry every landmark's true position
        and memory holds it as a Dirac belief, so the arms' Q-MDP runs unchanged on the truth
answers: memory/query?seq=N -> the beliefs once seq >= N is applied, else an error saying where it is
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from protocol.codec import encode
from protocol.messages import BELIEF_ECHO, make
from robots.tasks import MOVING as CARRIED
from services.memory.visual_memory import VisualMemory
from services.models import check_models, load_om
from services.runtime.service import SeqBuffer, Service


# The filters run in float64; their particles travel as float32 (resolution 0.06 um at 1 m):
# half the bytes of the largest message, which each acting arm and the gaze decode per event.
WIRE_DTYPE = np.float32


class MemoryService(Service):
    name = "memory"

    def __init__(self, *a, om=None, **kw):
        super().__init__(*a, **kw)
        r, c = self.robot, self.config
        if om is None:
            check_models(c, r, ("memory",))      # its observation model, made for this robot
        self.vm = VisualMemory(r.table.x, r.table.y, c.particles, om or load_om(c, r), c.noise,
                               c.forget_after_s, c.forget_sd_m, self.rng, c.forgetting,
                               c.jitter, c.forgetting_clock)
        # the sim publishes event n+1 only once n is answered, which needs memory's beliefs n
        # (PROTOCOL.md, time rule 6): the one event memory can expect is the next one
        self.events = SeqBuffer(keep=1)
        self.obs = SeqBuffer(keep=1)
        self.last: dict | None = None      # the latest beliefs message (answers queries)
        self.applied = -1                  # events are applied strictly in seq order

    def inputs(self):
        return {keys.sim_event(self.trial, keys.arm_event_tags()): ("event", self.on_event),
                keys.observations(self.trial): ("observations", self.on_observations)}

    def queries(self):
        return {keys.belief_query(self.trial): self.answer_query}

    def answer_query(self, params: dict) -> dict:
        """Beliefs consistent with observation seq >= N (`?seq=N`), or an error saying where memory is."""
        try:
            want = int(params.get("seq", 0))
        except (TypeError, ValueError):
            return make("error", service=self.name, error=f"query seq must be an integer, got {params.get('seq')!r}",
                        fatal=False, count=self.rejected)
        if self.last is None or self.last["seq"] < want:
            at = -1 if self.last is None else self.last["seq"]
            return make("error", service=self.name, error=f"beliefs at seq {want} not yet applied (memory is at seq {at})",
                        fatal=False, count=self.rejected)
        return self.last

    def on_event(self, msg):
        if msg["frame"]:
            self.reject(f"event {msg['seq']} under an arm tag is a frame event")
        elif self._take(msg):
            self.expect(msg["seq"])      # events come in seq order: the sim sends n+1 after n is answered

    def on_observations(self, msg):
        if msg["event"]["seq"] != msg["seq"]:
            self.reject(f"observations {msg['seq']} carry event {msg['event']['seq']}")
        elif self._take(msg["event"], msg):
            self.expect(msg["seq"])

    def _take(self, event: dict, obs: dict | None = None) -> bool:
        """Buffer the event (and the observations carrying it) if it is the one memory expects; an
        event already applied, or any other seq, is reported and dropped."""
        seq = event["seq"]
        if seq <= self.applied:
            self.reject(f"event {seq} came twice (memory is at seq {self.applied})")
            return False
        why = self.events.put(event)
        if why is None and obs is not None:
            why = self.obs.put(obs)          # its slot is free: it only fills with its event
        if why is not None:
            self.reject(f"event {why} (memory is at seq {self.applied})")
            return False
        return True

    def ready(self, seq):
        return seq == self.applied + 1

    def run(self, seq):
        self.applied = seq
        ev, ob = self.events.pop(seq), self.obs.pop(seq)
        self.events.advance(seq + 1)
        self.obs.advance(seq + 1)
        self.apply(ev, ob)

    def apply(self, ev: dict, ob: dict | None):
        t = ev["t"]
        if self.config.strategy == "oracle":          # the upper bound: beliefs are the true positions
            self.vm.hold_truth(t, ev["truth"])
        else:
            in_frame = {o["landmark"] for o in ob["observations"]} if ob is not None else None
            self.vm.advance(t, in_frame)
            for w in ev["world"]:
                if w["kind"] in ("placed", "fallen"):
                    self.vm.remove(w["landmark"])
                elif w["kind"] == "lifted":
                    # Johansson's task: the bar leaves its rest and its grasp site and tip go with the
                    # hand; a belief on the table plane no longer says where they are (docs/choices.md)
                    for lid in CARRIED:
                        self.vm.remove(lid)
            if ob is not None:
                self.vm.observe(t, ob["observations"])
        self.last = make("beliefs", seq=ev["seq"], t=t, **{k: ev[k] for k in BELIEF_ECHO}, landmarks=[
            {"id": lm.id, "kind": lm.kind, "particles": lm.particles.astype(WIRE_DTYPE), "last_seen": lm.last_seen}
            for lm in self.vm.landmarks.values()])
        self.bus.publish(keys.beliefs(self.trial, keys.event_tag(ev["frame"], ev["acting"])), encode(self.last))
