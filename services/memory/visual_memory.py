"""The visual memory VM = <(e_i, pos(e_i))> of Sec. 3.2, each pos(e_i) a particle filter.

Pure logic, no I/O. The four operations of Sec. 3.2 / 3.4.1:
  new landmark seen  -> particles uniform over the table, then updated with the observation: the
                        exact posterior of that, the observation's own OM density truncated to
                        the table, is drawn directly (pf.first_look);
  landmark seen      -> weight by p(ω|g) from the OM, resample with replacement, regularise by
                        Liu & West's kernel shrinkage (pf.update; `jitter` picks the kernel);
  unseen for 1.5 s   -> N(0, 1.0 cm) added (forgetting): once per full 1.5 s unseen ("repeated",
                        the default), or only once until it is seen again ("once"); the clock
                        (`CLOCKS`) runs from when it was last seen ("timer", the default) or from
                        the first frame it was absent from ("frames": a landmark in every frame is
                        never forgotten; docs/choices.md, "Switches");
  placed or fallen   -> removed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.memory import particle_filter as pf

CLOCKS = ("timer", "frames")


def forgetting_steps(unseen_s: float, forget_after_s: float, rule: str = "repeated") -> int:
    """How many N(0, sd) forgetting steps a landmark unseen for `unseen_s` seconds has had (Sec. 3.4.1:
    "if a landmark is not seen for 1.5sec, Gaussian noise ... is added"): one per full interval
    ("repeated"), or at most one ("once")."""
    due = int(np.floor(unseen_s / forget_after_s + 1e-9))
    return due if rule == "repeated" else min(due, 1)


@dataclass
class Landmark:
    id: str
    kind: str
    particles: np.ndarray   # (J, 2)
    last_seen: float
    forgotten: int = 0      # forgetting steps applied since last seen
    absent_since: float | None = None   # clock "frames": the first frame since last seen that missed it


class VisualMemory:
    def __init__(self, table_x, table_y, n_particles: int, om, noise_factor: float,
                 forget_after_s: float, forget_sd_m: float, rng: np.random.Generator, forgetting: str = "repeated",
                 jitter: str = "shrink", clock: str = "timer"):
        if clock not in CLOCKS:
            raise ValueError(f"forgetting clock must be one of {CLOCKS}, got {clock!r}")
        self.clock = clock
        self.table_x, self.table_y = tuple(table_x), tuple(table_y)
        self.n = n_particles
        self.om = om
        self.noise_factor = noise_factor
        self.forget_after = forget_after_s
        self.forget_sd = forget_sd_m
        self.forgetting = forgetting
        self.rng = rng
        self.landmarks: dict[str, Landmark] = {}
        pf.jitter_scale(jitter, n_particles)                          # an unknown kernel is an error here
        self.kernel = jitter                                          # pf.KERNELS

    def advance(self, t: float, in_frame: set[str] | None = None):
        """Forgetting up to time t: each full 1.5 s unseen adds N(0, 1 cm) (Sec. 3.4.1).

        in_frame: the landmarks of the frame that ends at t (those it observes), None when no frame
        ends at t. Clock "timer": unseen since last seen. Clock "frames": unseen since the first
        frame that did not hold it; a landmark in the frame is not forgotten at it."""
        for lid, lm in self.landmarks.items():
            start = lm.last_seen
            if self.clock == "frames":
                if in_frame is not None:
                    if lid in in_frame:
                        lm.absent_since = None
                        continue
                    if lm.absent_since is None:
                        lm.absent_since = t
                if lm.absent_since is None:
                    continue
                start = lm.absent_since
            due = forgetting_steps(t - start, self.forget_after, self.forgetting)
            k = due - lm.forgotten
            if k > 0:
                lm.particles = pf.diffuse(self.rng, lm.particles, self.forget_sd * np.sqrt(k))
                lm.forgotten = due

    def observe(self, t: float, observations: list[dict]):
        """Apply one frame's observations (landmark, kind, omega, geometry) at time t."""
        if not observations:
            return
        new = [ob for ob in observations if ob["landmark"] not in self.landmarks]
        seen = [ob for ob in observations if ob["landmark"] in self.landmarks]
        if new:
            omega, bins = self._omega_bins(new)
            mu, cov = self.om.density(bins, self.noise_factor)                         # (L, 2), (L, 2, 2)
            clouds = pf.first_look(self.rng, omega - mu, cov, self.table_x, self.table_y, self.n)
            for i, ob in enumerate(new):
                self.landmarks[ob["landmark"]] = Landmark(ob["landmark"], ob["kind"], clouds[i], t)
        if seen:
            ids = [ob["landmark"] for ob in seen]
            omega, bins = self._omega_bins(seen)
            particles = np.stack([self.landmarks[i].particles for i in ids])          # (L, J, 2)
            loglik = self.om.log_likelihood(omega, particles, bins, self.noise_factor)    # (L, J)
            _, cov = self.om.density(bins, self.noise_factor)                          # (L, 2, 2)
            updated = pf.update(self.rng, particles, loglik, self.kernel, cov)
            for i, lid in enumerate(ids):
                lm = self.landmarks[lid]
                lm.particles = updated[i]
                lm.last_seen = t
                lm.forgotten = 0

    def _omega_bins(self, observations: list[dict]) -> tuple[np.ndarray, np.ndarray]:
        """The observations' ω (L, 2) and OM bins (L,) of their geometry."""
        omega = np.array([ob["omega"] for ob in observations], dtype=float)
        geometry = np.array([ob["geometry"] for ob in observations], dtype=float)     # (L, 5)
        return omega, self.om.bins(geometry)

    def hold_truth(self, t: float, truth: list[dict]):
        """The oracle bound (not in the paper): every landmark on the table at its true centre, all J
        particles on it (a Dirac belief, as in the learning phase of Sec. 3.3); the others removed."""
        on_table = {lm["landmark"] for lm in truth}
        for lid in [k for k in self.landmarks if k not in on_table]:
            del self.landmarks[lid]
        for lm in truth:
            self.landmarks[lm["landmark"]] = Landmark(lm["landmark"], lm["kind"],
                                                      np.tile(np.asarray(lm["xy"], dtype=float), (self.n, 1)), t)

    def remove(self, landmark: str):
        self.landmarks.pop(landmark, None)

    def means(self) -> dict[str, np.ndarray]:
        return {k: pf.mean(v.particles) for k, v in self.landmarks.items()}
