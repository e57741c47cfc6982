"""The trial configuration: what the orchestrator sends every service of a trial (assign.config).

A frozen dataclass validated at the edge: `TrialConfig.from_dict` raises ConfigError with one
line saying what is wrong and what is allowed.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass

import numpy as np

from protocol.errors import ConfigError  # noqa: F401 - spelled protocol.config.ConfigError by its users

TASKS = ("pickplace", "johansson", "rewards")   # Sec. 1.2 / 4 (two arms, objects appear), Sec. 5 (one arm, the bar),
                                                # Sec. 6 (pick & place with HRLU and LRHU objects)
DEFAULT_TASK = TASKS[0]
# what a task's trial may set of the fields below: task -> field -> (the one value it takes, why);
# the tasks themselves are robots/tasks/registry.py's objects
TASK_FIELDS = {
    "pickplace": {},
    "johansson": {
        "frames": ("detections", "--frames images: only the pick & place world renders pictures so far; "
                                 "task johansson takes --frames detections"),
        "visual_search": ("off", "--visual-search is for pickplace: Johansson's task (Sec. 5) has no search"),
        "learning_rule": ("sequential-clear",
                          "learning_rule is for pickplace: Johansson's task has one Q-table (single-bar episodes)"),
        "discount_unit": ("second",
                          "discount_unit is for pickplace: Johansson's Q-table is learnt with the discount per second"),
    },
    "rewards": {
        "frames": ("detections", "--frames images: the rewards task's objects have no hues of their own yet; "
                                 "task rewards takes --frames detections"),
        "learning_rule": ("sequential-clear", "learning_rule is for pickplace: the rewards task has one Q-table"),
        "discount_unit": ("second", "discount_unit is for pickplace: the rewards task's Q-table is learnt with "
                                    "the discount per second"),
    },
}
STRATEGIES = ("unc", "ru", "rug", "random", "roundrobin", "oracle")
GROUND_TRUTH_STRATEGIES = ("oracle",)      # their events must carry event.truth: a driver without it refuses them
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
    "forgetting_clock": ("timer", "frames"),
    "discount_unit": ("second", "decision"),
    # the three deviations of docs/choices.md, kept as switches
    "range_mode": ("support_plane", "belief"),
    "jitter": ("shrink", "h2", "full"),
    "learning_rule": ("sequential-clear", "uniform-start"),
}
# how, not what: implementation settings whose other values compute the same model with other
# floating-point bits (not readings of the paper, so not in SWITCHES: the ablation sweep does not
# iterate them). At its default such a field is left out of `to_dict` (the start event, the
# store's config and config_hash), so the trials made before it keep their bytes and --resume.
IMPLEMENTATION = {
    # the gaze's look-ahead (Sec. 3.5.1): numpy's batched kernels | compiled ones (numba,
    # services/gaze/fused.py; the same model, other bits: docs/choices.md, docs/results.md)
    "lookahead_kernel": ("numpy", "fused"),
}
FUSED_JITTER = ("shrink",)         # the resampled update's kernels services/gaze/fused.py implements
VISUAL_SEARCH = ("on", "off")
CLOCKS = ("sim", "wall")           # robots/runtime.py: discrete-event sim time, or real time
# what the camera sends at a fixation's end (docs/architecture.md, "Frames"): the landmarks' pixel
# centroids as the simulator projects them, or RGB images that perception segments itself
FRAMES = ("detections", "images")
FOV_CHOICES_HINT = "e.g. 60x40, 50x35, 40x30, 35x25, 25x20"


SEED_END = 2 ** 63                 # seeds in [0, 2^63): SQLite's INTEGER and numpy's SeedSequence
MAX_THRESHOLD_CM = 100.0           # a threshold wider than the table (55 x 90 cm) means nothing
MAX_NOISE = 100.0                  # observation noise factor (Sec. 4.2 uses 1-4)
MIN_DURATION_S = 1.0
SPAWN_CAPACITY = 18                # objects the spawn region surely holds (docs/choices.md)


def _in(name: str, x, lo: float, hi: float, integer: bool = False, lo_open: bool = False,
        hi_open: bool = False, unit: str = ""):
    """Raise ConfigError unless x is a finite number (an integer if `integer`) in [lo, hi]."""
    ok_type = isinstance(x, int) if integer else isinstance(x, (int, float))
    ok = (ok_type and not isinstance(x, bool) and (integer or math.isfinite(x))
          and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi))
    if not ok:
        f = str if integer else (lambda v: f"{v:g}")
        rng = f"{'(' if lo_open else '['}{f(lo)}, {f(hi)}{')' if hi_open else ']'}"
        raise ConfigError(f"{name} must be {'an integer' if integer else 'a finite number'} in {rng}{unit}, got {x!r}")


# every number's range: field -> (its name in the error, lo, hi, how), checked by TrialConfig and
# exported in its JSON Schema (`json_schema`); duration_s's upper end is the spawner's (below)
RANGES = {
    "imagined_observations": ("imagined_observations", 1, 1000, {"integer": True}),
    "seed": ("--seed", 0, SEED_END, {"integer": True, "hi_open": True}),
    "threshold_cm": ("--threshold", 0, MAX_THRESHOLD_CM, {"lo_open": True, "unit": " cm"}),
    "noise": ("--noise", 0, MAX_NOISE, {"lo_open": True}),
    "particles": ("particles", 10, 100_000, {"integer": True}),
    "initial_objects": ("initial_objects", 0, SPAWN_CAPACITY, {"integer": True}),
    "spawn_interval_s": ("spawn_interval_s", 1.0, 3600.0, {}),
    "forget_after_s": ("forget_after_s", 0, 3600.0, {"lo_open": True}),
    "forget_sd_m": ("forget_sd_m", 0, 1.0, {}),
    "response_timeout_s": ("response_timeout_s", 0, 3600.0, {"lo_open": True}),
    "duration_s": ("--duration", MIN_DURATION_S, SPAWN_CAPACITY * 3600.0, {"unit": " s"}),
}


def _ranged(config, name: str):
    label, lo, hi, how = RANGES[name]
    _in(label, getattr(config, name), lo, hi, **how)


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
    task: str = DEFAULT_TASK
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
    jitter: str = "shrink"                  # resampling kernel (services/memory/particle_filter.py KERNELS): Liu & West's shrinkage | h^2 x the OM covariance | the whole OM covariance
    learning_rule: str = "sequential-clear" # the Q-table's learning episodes (docs/choices.md) | uniform-start
    imagined_update: str = "resampled"     # the look-ahead's particle filter update: the memory's own | weighted, not resampled
    forgetting: str = "repeated"            # Sec. 3.4.1's N(0, 1 cm): every full 1.5 s unseen | once until seen again
    forgetting_clock: str = "timer"         # Sec. 3.4.1's "not seen for 1.5 s": since last seen | since the first frame it was absent from
    discount_unit: str = "second"           # Eq. (1)'s gamma^{k_a}: k_a the action's duration in s | 1 per decision (its own Q-table)
    lookahead_kernel: str = "numpy"         # IMPLEMENTATION: the look-ahead's numpy kernels | fused (numba) ones
    imagined_observations: int = 10         # O, imagined observations per perceptual action (Sec. 3.5.1)
    response_timeout_s: float = 20.0   # wall seconds the sim waits for any answer before failing the trial
    robot: str = ""                    # a robot description's name (shipped, or registered in gazelab.robots) or its file's path; "" = gazebot
    driver: str = "sapien"             # the robot's driver, by its name in the gazelab.drivers registry (robots/registry.py)
    clock: str = "sim"                 # sim: discrete-event sim time | wall: real time (robots/runtime.py)
    frames: str = "detections"         # the camera's frames: detections (pixel centroids) | images (RGB, rendered)

    def __post_init__(self):
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; choose one of: {', '.join(TASKS)}")
        if self.strategy not in STRATEGIES:
            raise ConfigError(f"unknown strategy {self.strategy!r}; choose one of: {', '.join(STRATEGIES)}")
        if self.visual_search not in VISUAL_SEARCH:
            raise ConfigError(f"--visual-search must be on or off, got {self.visual_search!r}")
        if self.frames not in FRAMES:
            raise ConfigError(f"--frames must be one of {', '.join(FRAMES)}, got {self.frames!r}")
        if "frames" in TASK_FIELDS[self.task] and self.frames != TASK_FIELDS[self.task]["frames"][0]:
            raise ConfigError(TASK_FIELDS[self.task]["frames"][1])
        for name, allowed in {**SWITCHES, **IMPLEMENTATION}.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if (self.lookahead_kernel == "fused" and self.imagined_update == "resampled"
                and self.jitter not in FUSED_JITTER):
            raise ConfigError(f"lookahead_kernel fused implements jitter {', '.join(FUSED_JITTER)} only, got jitter "
                              f"{self.jitter!r}: use lookahead_kernel numpy (or imagined_update weighted)")
        for name, (only, why) in TASK_FIELDS[self.task].items():
            if getattr(self, name) != only:
                raise ConfigError(why)
        _ranged(self, "imagined_observations")
        if not isinstance(self.experiment, str) or len(self.experiment) > 200:
            raise ConfigError("experiment must be a name of at most 200 characters")
        # -- ranges: every number finite and within what the trial can serve (README "Using it") --
        for name in ("seed", "threshold_cm", "noise", "particles", "initial_objects", "spawn_interval_s",
                     "forget_after_s", "forget_sd_m", "response_timeout_s"):
            _ranged(self, name)
        # the spawner: nothing placed, one object more per spawn interval, into a region that holds
        # SPAWN_CAPACITY objects (docs/choices.md); a longer trial would fail with "no free spot"
        longest = (SPAWN_CAPACITY - self.initial_objects) * self.spawn_interval_s
        _in("--duration", self.duration_s, MIN_DURATION_S, longest, unit=" s")
        if not isinstance(self.sweep, str) or len(self.sweep) > 200:
            raise ConfigError("sweep must be a name of at most 200 characters")
        if self.clock not in CLOCKS:
            raise ConfigError(f"--clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if not isinstance(self.robot, str):
            raise ConfigError(f"robot must be the name or path of a robot description, got {self.robot!r}")
        if not (isinstance(self.fov, (tuple, list)) and len(self.fov) == 2):
            raise ConfigError(f"--fov must be two angles HxV, got {self.fov!r}")
        _in("--fov horizontal angle", self.fov[0], 0, 180, lo_open=True, hi_open=True, unit=" degrees")
        _in("--fov vertical angle", self.fov[1], 0, 180, lo_open=True, hi_open=True, unit=" degrees")
        # the driver, the robot and the field of view within its camera's range are checked
        # against what is installed where a trial is built (orchestrator/run/trial.py, check_installed):
        # the protocol knows neither the driver registry nor the robot descriptions

    @property
    def needs_truth(self) -> bool:
        """Whether the trial's events must carry the ground truth (event.truth): the oracle bound's."""
        return self.strategy in GROUND_TRUTH_STRATEGIES

    @property
    def threshold_m(self) -> float:
        return self.threshold_cm / 100.0

    def summary_fields(self) -> dict:
        """What a trial summary says of its configuration."""
        return {"task": self.task, "strategy": self.strategy, "seed": self.seed, "threshold_cm": self.threshold_cm,
                "noise": self.noise, "fov": f"{self.fov[0]:g}x{self.fov[1]:g}",
                "visual_search": self.visual_search}

    def to_dict(self) -> dict:
        """Every field, but the IMPLEMENTATION fields at their default (left out: see IMPLEMENTATION)."""
        d = asdict(self)
        d["fov"] = list(self.fov)
        for name, (default, *_) in IMPLEMENTATION.items():
            if d[name] == default:
                del d[name]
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


# -- the JSON Schema of a TrialConfig (exported with the messages' by `gazelab protocol schema`) ------

NOT_NAN = {"not": {"minimum": 1, "maximum": 0}}
"""A number node's guard against NaN: no number is both >= 1 and <= 0, but a validator that lets
NaN pass comparisons (NaN < x is false) lets NaN pass both, so `not` rejects it; one that fails
NaN on comparisons already rejects it by the node's own minimum/maximum (protocol/document.py)."""
_FINITE = 1.7976931348623157e308
_STRINGS = {"task": TASKS, "strategy": STRATEGIES, "visual_search": VISUAL_SEARCH, "clock": CLOCKS,
            "frames": FRAMES, **SWITCHES, **IMPLEMENTATION}
_NOTES = {
    "duration_s": f"s; at most (SPAWN_CAPACITY - initial_objects) x spawn_interval_s, SPAWN_CAPACITY = "
                  f"{SPAWN_CAPACITY}: the spawner's region holds no more (checked by TrialConfig)",
    "robot": "a robot description's name (shipped, registered by a package, or the one assign.robot carries); "
             "\"\" = gazebot",
    "driver": "the sim role's driver, by its name in the gazelab.drivers registry",
    "sweep": "the sweep's name", "experiment": "the experiment of the sweep",
}


def _number_schema(name: str, integer: bool) -> dict:
    node: dict = {"type": "integer" if integer else "number"}
    if name in RANGES:
        _, lo, hi, how = RANGES[name]
        node["exclusiveMinimum" if how.get("lo_open") else "minimum"] = lo
        node["exclusiveMaximum" if how.get("hi_open") else "maximum"] = hi
    elif not integer:
        node.update(minimum=-_FINITE, maximum=_FINITE)
    return node if integer else {**node, **NOT_NAN}


def json_schema() -> dict:
    """TrialConfig as JSON Schema (draft 2020-12): every field's type, enum and range, and the
    fields a task fixes (TASK_FIELDS) as if/then rules. A field left out takes its default."""
    props = {}
    for name, f in TrialConfig.__dataclass_fields__.items():
        default = f.default
        if name in _STRINGS:
            node = {"enum": list(_STRINGS[name])}
        elif name == "fov":
            angle = {"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 180, **NOT_NAN}
            node = {"anyOf": [{"type": "array", "items": angle, "minItems": 2, "maxItems": 2},
                              {"type": "string", "pattern": r"^[0-9.]+[xX][0-9.]+$"}],
                    "description": "[h, v] degrees (or \"HxV\"), each in (0, 180)"}
        elif isinstance(default, bool):
            node = {"type": "boolean"}
        elif isinstance(default, int):
            node = _number_schema(name, integer=True)
        elif isinstance(default, float):
            node = _number_schema(name, integer=False)
        else:
            node = {"type": "string", **({"maxLength": 200} if name in ("sweep", "experiment") else {})}
        node.setdefault("default", list(default) if isinstance(default, tuple) else default)
        if name in _NOTES:
            node["description"] = _NOTES[name]
        props[name] = node
    rules = [{"if": {"properties": {"task": {"const": task}}, "required": ["task"]},
              "then": {"properties": {k: {"const": v, "description": why} for k, (v, why) in fixed.items()}}}
             for task, fixed in TASK_FIELDS.items() if fixed]
    return {"title": "TrialConfig", "type": "object",
            "description": "The trial configuration (protocol/config.py TrialConfig): what assign.config and the "
                           "start record's config carry. Every field is optional (its default).",
            "properties": props, "additionalProperties": False, "allOf": rules}
