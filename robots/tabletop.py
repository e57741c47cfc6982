"""What a simulated pick-and-place table does besides its physics, for any simulator's driver:
the task's spawning (Sec. 1.2: the initial objects, one more every spawn interval, and a new one
whenever one is placed or falls) and, for the oracle bound only, the ground truth the events
carry. A real robot's driver has neither: its world spawns its own objects.

`TabletopDriver` is the driver runtime (robots/runtime.py) with these; a subclass makes the world
(`make_robot`, which sets `self.world`). A world that spawns nothing (Johansson's task) says so
with `spawns = False`."""
from __future__ import annotations

import math

from robots.runtime import DriverRuntime


class TabletopDriver(DriverRuntime):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.world = None
        self.next_spawn = self.config.spawn_interval_s

    def on_start(self):
        if getattr(self.world, "spawns", True):
            for _ in range(self.config.initial_objects):
                self.spawn()
        else:
            self.next_spawn = math.inf

    def timers(self):
        return [(self.next_spawn, "spawn")]

    def on_timer(self, name: str):
        self.spawn()
        self.next_spawn += self.config.spawn_interval_s

    def on_world_event(self, ev: dict):
        if getattr(self.world, "spawns", True) and ev["kind"] in ("placed", "fallen"):
            self.spawn()        # Sec. 1.2: a new object whenever one is placed or falls

    def spawn(self):
        lid = self.world.spawn_object()
        self.log("world", "spawned", {"landmark": lid, "xy": [float(v) for v in self.world.true_xy(lid)]})

    def truth(self) -> dict:
        """The oracle bound only (not in the paper): the true centre of every landmark on the table,
        for memory to hold as Dirac beliefs. No other strategy's events carry it."""
        if self.config.strategy != "oracle":
            return {}
        return {"truth": [{"landmark": lid, "kind": kind, "xy": [float(p[0]), float(p[1])]}
                          for lid, kind, p in self.world.landmarks()]}
