"""The trial configuration: what the orchestrator sends every service of a trial (assign.config).

A frozen dataclass validated at the edge: `TrialConfig.from_dict` raises ConfigError with one
line saying what is wrong and what is allowed.
"""
from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import numpy as np

TASKS = ("pickplace",)
STRATEGIES = ("unc", "ru", "rug", "random", "roundrobin", "oracle")
# "oracle" is not in the paper: an upper bound in which memory holds the true positions (Dirac
# beliefs) and the gaze is not needed; only its trials carry ground truth (PROTOCOL.md, event.truth)
# the paper's open readings kept as switches: field -> allowed values, the default first
SWITCHES = {
    "arm_decisions": ("after_fixation", "on_action_end"),
    "current_value": ("recomputed", "cached"),
    "lookahead_forgetting": ("on", "off"),
    "container_reach": ("physics", "threshold"),
    "forgetting": ("repeated", "once"),
    "plan_state": ("next_decision", "last_selection"),
    "imagined_update": ("resampled", "weighted"),
    # the three deviations of docs/choices.md, kept as switches
    "range_mode": ("support_plane", "belief"),
    "jitter": ("h2", "full"),
    "learning_rule": ("sequential-clear", "uniform-start"),
}
VISUAL_SEARCH = ("on", "off")
FOV_CHOICES_HINT = "e.g. 60x40, 50x35, 40x30, 35x25, 25x20"


class ConfigError(ValueError):
    """A trial configuration that cannot run; the message is one line for the user."""


def parse_fov(text: str) -> tuple[float, float]:
    try:
        h, v = (float(p) for p in str(text).lower().split("x"))
    except ValueError:
        raise ConfigError(f"--fov must be HxV in degrees ({FOV_CHOICES_HINT}), got {text!r}") from None
    if not (0 < h < 180 and 0 < v < 180):
        raise ConfigError(f"--fov angles must be in (0, 180) degrees, got {text!r}")
    return (h, v)


@dataclass(frozen=True)
class TrialConfig:
    task: str = "pickplace"
    strategy: str = "roundrobin"
    threshold_cm: float = 1.0          # Sec. 3.1 / 4.1 reach & grasp threshold
    noise: float = 1.0                 # Sec. 4.2 observation-noise factor
    fov: tuple[float, float] = (60.0, 40.0)   # Sec. 4.3, degrees
    seed: int = 1
    duration_s: float = 300.0          # Sec. 1.2: trials of 5 minutes
    sweep: str = ""
    visual_search: str = "off"         # Sec. 4.3: the visual-search perceptual action (Eq. 9), on|off
    experiment: str = ""               # which experiment of the sweep (sensitivity, noise, fov, ...)
    # -- parameters shared by every strategy (docs/choices.md) ---------------------------
    particles: int = 300               # J, particles per landmark (Sec. 3.2)
    initial_objects: int = 3           # objects on the table at t = 0
    spawn_interval_s: float = 60.0     # Sec. 1.2: a new object every 60 s
    forget_after_s: float = 1.5        # Sec. 3.4.1: unseen for 1.5 s ...
    forget_sd_m: float = 0.01          # ... adds N(0, 1.0 cm)
    range_mode: str = "support_plane"  # perception's range estimate (docs/choices.md)
    # -- readings of the paper where it is open (docs/choices.md, "Switches"); the default is the
    #    reading closest to the paper's text, the others are kept for ablations -------------
    arm_decisions: str = "after_fixation"   # when an arm selects: after the next memory update (Fig. 2a) | at its action's end
    current_value: str = "recomputed"       # Eq. (7)'s max_a V^a by Eq. (2) for the state and time M is for | the arm's last selection's
    lookahead_forgetting: str = "on"        # the look-ahead applies the forgetting memory will apply before the fixation ends
    container_reach: str = "physics"        # moveToContainer: the hand over the container, physics decides the drop | the grasp threshold
    plan_state: str = "next_decision"      # the models plan each arm's next decision | the state of its last selection
    jitter: str = "h2"                      # resampling jitter: h^2 x the OM covariance | the whole OM covariance
    learning_rule: str = "sequential-clear" # the Q-table's learning episodes (docs/choices.md) | uniform-start
    imagined_update: str = "resampled"     # the look-ahead's particle filter update: the memory's own | weighted, not resampled
    forgetting: str = "repeated"            # Sec. 3.4.1's N(0, 1 cm): every full 1.5 s unseen | once until seen again
    imagined_observations: int = 10         # O, imagined observations per perceptual action (Sec. 3.5.1)
    response_timeout_s: float = 20.0   # wall seconds the sim waits for any answer before failing the trial
    robot: str = ""                    # robot description path; "" = robots/gazebot.toml

    def __post_init__(self):
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; choose one of: {', '.join(TASKS)}")
        if self.strategy not in STRATEGIES:
            raise ConfigError(f"unknown strategy {self.strategy!r}; choose one of: {', '.join(STRATEGIES)}")
        if not self.threshold_cm > 0:
            raise ConfigError(f"--threshold must be > 0 cm, got {self.threshold_cm}")
        if not self.noise > 0:
            raise ConfigError(f"--noise must be > 0, got {self.noise}")
        if not self.duration_s > 0:
            raise ConfigError(f"--duration must be > 0 s, got {self.duration_s}")
        h, v = self.fov
        if not (0 < h < 180 and 0 < v < 180):
            raise ConfigError(f"--fov angles must be in (0, 180) degrees, got {h}x{v}")
        if self.visual_search not in VISUAL_SEARCH:
            raise ConfigError(f"--visual-search must be on or off, got {self.visual_search!r}")
        if self.particles < 10:
            raise ConfigError(f"particles must be >= 10, got {self.particles}")
        for name, allowed in SWITCHES.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not 1 <= self.imagined_observations <= 1000:
            raise ConfigError(f"imagined_observations must be in 1..1000, got {self.imagined_observations}")
        if self.range_mode not in ("support_plane", "belief"):
            raise ConfigError(f"range_mode must be support_plane or belief, got {self.range_mode!r}")

    @property
    def threshold_m(self) -> float:
        return self.threshold_cm / 100.0

    def summary_fields(self) -> dict:
        """What a trial summary says of its configuration."""
        return {"task": self.task, "strategy": self.strategy, "seed": self.seed, "threshold_cm": self.threshold_cm,
                "noise": self.noise, "fov": f"{self.fov[0]:g}x{self.fov[1]:g}",
                "visual_search": self.visual_search}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["fov"] = list(self.fov)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrialConfig":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown trial setting(s): {', '.join(sorted(unknown))}")
        d = dict(d)
        if "fov" in d:
            f = d["fov"]
            d["fov"] = parse_fov(f) if isinstance(f, str) else (float(f[0]), float(f[1]))
        try:
            return cls(**d)
        except TypeError as e:
            raise ConfigError(str(e)) from None

    def rng(self, component: str) -> np.random.Generator:
        """The component's own generator, derived from the trial seed (STYLE: one per component).

        SFC64 bits: its normals cost 25% less than PCG64's on this project's machine, and the gaze's
        look-ahead draws 160 000 of them per decision (benchmarks/gaze.py)."""
        seq = np.random.SeedSequence([int(self.seed), zlib.crc32(component.encode())])
        return np.random.Generator(np.random.SFC64(seq))
