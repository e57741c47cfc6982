"""Sweeps: the experiments of Sec. 4 as grids of trials (pure: what to run, no I/O but reading a file).

A sweep is a name (what the store's `trials.sweep` holds) and one or more experiments. An
experiment varies one or more trial settings over listed values (their product), keeps the others
fixed, and runs every strategy at every value: `trials` trials each, trial i with seed
seed_base + i, the same seeds for every strategy and value (a paired design).

The named sweeps follow Sec. 4, every strategy plus the oracle bound, 15 trials of 300 s:
  sensitivity  threshold 0.5-3.0 cm in steps of 0.5 (noise 1.0, FoV 60x40)      Sec. 4.1
  noise        observation noise 1.0, 1.5, 2.0, 2.5 (threshold 1.0 cm, FoV 60x40)  Sec. 4.2
  fov          FoV 60x40, 50x35, 40x30, 35x25, 25x20 (threshold 1.0, noise 1.0),
               with visual search on                                             Sec. 4.3
  paper        the three above
  quick        3 trials of each strategy at the default condition (a few minutes on 2 cores)
  ablation     the readings kept as switches (docs/choices.md): the defaults and each alternative
               alone, at threshold 1.0 / 0.5 cm x noise 1.0 / 2.0, 10 trials, the paper's five strategies
  johansson    Johansson's task (Sec. 5.2): the paper's five strategies, 20 trials each, threshold
               1.0 cm, noise 1.0, FoV 60x40, trials of at most JOHANSSON_DURATION_S (300 s)
  rewards      the rewards task (Sec. 6: HRLU and LRHU objects, to tell RU from RUG): the paper's five
               strategies, 15 trials of 300 s, threshold 1.0 cm, noise 1.0, FoV 60x40
  robustness   sensitivity and noise once per setting of the unknowns (orchestrator/run/robustness.py),
               the paper's five strategies, ROBUSTNESS_TRIALS trials
A sweep file (TOML) names its own; `load_toml` reports a wrong key or value with its line.

A sweep's size (`Sweep.size`: trials x cells x strategies, summed over its experiments) is counted
before any trial of it is built, and a sweep of more than MAX_TRIALS is refused (SweepTooLarge,
exit 2, one line with the count); `max_trials` (the CLI's --max-trials) raises the limit.
"""
from __future__ import annotations

import itertools
import re
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from protocol.config import STRATEGIES, SWITCHES, ConfigError, TrialConfig, parse_fov
from orchestrator.run.installed import check_installed

DEFAULT_TRIALS = 15          # Sec. 4: 15 trials of 5 minutes per strategy
DEFAULT_DURATION_S = 300.0
DEFAULT_SEED_BASE = 1
# The most trials a sweep may have unless --max-trials says more: 15 times the largest named sweep
# (robustness, 3200). Building the plan takes about 0.4 ms and 2.5 KB per trial (2800 configs in
# ~1.1 s here), so 50,000 is ~20 s and ~130 MB before the first trial runs; the trials themselves,
# at a few wall seconds each on two cores, would take days.
MAX_TRIALS = 50_000
# settings a sweep sets itself: not allowed in a file's [vary] or [fixed]
OWN_SETTINGS = ("sweep", "experiment", "seed", "strategy")
TOP_KEYS = ("name", "experiment", "task", "strategies", "trials", "duration_s", "seed_base", "vary", "fixed")


@dataclass(frozen=True)
class Experiment:
    name: str
    vary: dict[str, list]                # setting -> values (their product); {} = strategies only
    fixed: dict[str, Any]
    strategies: tuple[str, ...] = STRATEGIES

    def size(self) -> int:
        """How many cells (combinations of the varied values), counted, not built."""
        n = 1
        for values in self.vary.values():
            n *= len(values)
        return n

    def cells(self) -> list[dict]:
        """Every combination of the varied values, each merged over the fixed settings."""
        keys = list(self.vary)
        return [{**self.fixed, **dict(zip(keys, combo))} for combo in itertools.product(*self.vary.values())]


@dataclass(frozen=True)
class Sweep:
    name: str
    experiments: tuple[Experiment, ...]
    trials: int = DEFAULT_TRIALS
    duration_s: float = DEFAULT_DURATION_S
    seed_base: int = DEFAULT_SEED_BASE

    def size(self) -> int:
        """Its number of trials, counted before any is built: trials x cells x strategies."""
        return self.trials * sum(e.size() * len(e.strategies) for e in self.experiments)

    def configs(self) -> list[TrialConfig]:
        """The whole grid, trial index outermost: a sweep stopped part-way leaves every cell with
        about the same number of trials."""
        out = []
        for i in range(self.trials):
            for exp in self.experiments:
                for cell in exp.cells():
                    for strategy in exp.strategies:
                        out.append(check_installed(TrialConfig(
                            **{"duration_s": self.duration_s, **cell}, strategy=strategy,
                            seed=self.seed_base + i, sweep=self.name, experiment=exp.name)))
        return out


def _visual_search_on() -> dict:
    """Sec. 4.3 runs the FoV experiment with visual search; the setting exists once it is built."""
    return {"visual_search": "on"} if "visual_search" in TrialConfig.__dataclass_fields__ else {}


DEFAULT_CONDITION = {"threshold_cm": 1.0, "noise": 1.0, "fov": (60.0, 40.0)}
EXPERIMENTS = {
    "sensitivity": Experiment("sensitivity", {"threshold_cm": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]},
                              {"noise": 1.0, "fov": (60.0, 40.0)}),
    "noise": Experiment("noise", {"noise": [1.0, 1.5, 2.0, 2.5]}, {"threshold_cm": 1.0, "fov": (60.0, 40.0)}),
    "fov": Experiment("fov", {"fov": [(60.0, 40.0), (50.0, 35.0), (40.0, 30.0), (35.0, 25.0), (25.0, 20.0)]},
                      {"threshold_cm": 1.0, "noise": 1.0, **_visual_search_on()}),
    "quick": Experiment("quick", {}, dict(DEFAULT_CONDITION)),
}
# The ablation of the readings kept as switches (docs/choices.md, "Switches"): the defaults, then
# each switch's alternative alone, at threshold 1.0 and 0.5 cm and noise 1.0 and 2.0 (FoV 60x40),
# the five strategies of the paper (no oracle: it has no gaze to ablate).
ABLATION_CONDITIONS = {"threshold_cm": [1.0, 0.5], "noise": [1.0, 2.0]}
PAPER_STRATEGIES = tuple(s for s in STRATEGIES if s != "oracle")


def _ablation() -> dict[str, Experiment]:
    """ablation-defaults, then ablation-FIELD=VALUE for every alternative of every switch."""
    readings = {"defaults": {}} | {f"{f}={alt}": {f: alt} for f, (_, *alts) in SWITCHES.items() for alt in alts}
    return {f"ablation-{name}": Experiment(f"ablation-{name}", dict(ABLATION_CONDITIONS), {"fov": (60.0, 40.0), **over},
                                           PAPER_STRATEGIES) for name, over in readings.items()}


EXPERIMENTS.update(_ablation())
NAMED = {"sensitivity": ("sensitivity",), "noise": ("noise",), "fov": ("fov",), "paper": ("sensitivity", "noise", "fov"),
         "quick": ("quick",), "ablation": tuple(e for e in EXPERIMENTS if e.startswith("ablation-"))}
ABLATION_TRIALS = 10
QUICK_TRIALS = 3
# Sec. 5.2: "A total of 20 trials were performed for each of our gaze control schemes, where the
# reach/grasp sensitivity was set to 1.0cm, the observation noise to 1.0, and the FoV to 60x40";
# the five strategies of the paper (Fig. 8b-f), no oracle.
JOHANSSON_TRIALS = 20
# The trial's limit: the trials of Sec. 1.2 (5 minutes), five times the slowest median task duration
# the paper reports (Unc, 59.5 s), so that a strategy whose actions fail and are retried still has
# time to finish; the trial ends when the bar is replaced, and one that has not replaced it by then
# counts as not completed (its duration: at least the limit).
JOHANSSON_DURATION_S = 300.0
EXPERIMENTS["johansson"] = Experiment("johansson", {}, {"task": "johansson", **DEFAULT_CONDITION}, PAPER_STRATEGIES)
NAMED["johansson"] = ("johansson",)
# The experiment the paper proposes to tell RU from RUG (Sec. 6; issue 22): the rewards task at the
# default condition, the paper's five strategies, 15 trials of 300 s as Sec. 4's (DEFAULT_TRIALS).
EXPERIMENTS["rewards"] = Experiment("rewards", {}, {"task": "rewards", **DEFAULT_CONDITION}, PAPER_STRATEGIES)
NAMED["rewards"] = ("rewards",)
# The unknowns (orchestrator/run/robustness.py): Sec. 4.1 and 4.2 once per setting of the camera's noise,
# the forgetting clock and the discount unit, the paper's five strategies.
from orchestrator.run import robustness as _robustness  # noqa: E402  (needs Experiment and the grids above)
EXPERIMENTS.update(_robustness.experiments(EXPERIMENTS, PAPER_STRATEGIES))
NAMED["robustness"] = tuple(e for e in EXPERIMENTS if e.startswith(_robustness.PREFIX))


class SweepTooLarge(ConfigError):
    """A sweep of more trials than the limit (MAX_TRIALS, or --max-trials)."""


def named(name: str, trials: int | None = None, duration_s: float | None = None,
          seed_base: int | None = None, max_trials: int | None = None) -> Sweep:
    if name not in NAMED:
        raise ConfigError(f"unknown sweep {name!r}; choose one of: {', '.join(NAMED)}, or a sweep file NAME.toml")
    default_trials = {"quick": QUICK_TRIALS, "ablation": ABLATION_TRIALS, "johansson": JOHANSSON_TRIALS,
                      "robustness": _robustness.ROBUSTNESS_TRIALS}.get(name, DEFAULT_TRIALS)
    default_duration = {"johansson": JOHANSSON_DURATION_S}.get(name, DEFAULT_DURATION_S)     # the sweep's name
    return _checked(Sweep(name, tuple(EXPERIMENTS[e] for e in NAMED[name]),
                          default_trials if trials is None else trials,
                          default_duration if duration_s is None else duration_s,
                          DEFAULT_SEED_BASE if seed_base is None else seed_base), max_trials)


def _checked(sw: Sweep, max_trials: int | None = None) -> Sweep:
    if sw.trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {sw.trials}")
    if not sw.duration_s > 0:
        raise ConfigError(f"--duration must be > 0 s, got {sw.duration_s}")
    if sw.seed_base < 0:
        raise ConfigError(f"--seed-base must be >= 0, got {sw.seed_base}")
    limit = MAX_TRIALS if max_trials is None else max_trials
    n = sw.size()
    if n > limit:
        parts = " + ".join(f"{' x '.join(str(len(v)) for v in e.vary.values()) or '1'} cell(s) x {len(e.strategies)} "
                           f"strateg{'y' if len(e.strategies) == 1 else 'ies'}" for e in sw.experiments[:3])
        more = f" + {len(sw.experiments) - 3} more experiments" if len(sw.experiments) > 3 else ""
        raise SweepTooLarge(f"sweep {sw.name!r} has {n:,} trials ({sw.trials:,} per cell x ({parts}{more})), more "
                            f"than the limit of {limit:,}; give fewer values or trials, or raise the limit with "
                            f"--max-trials {n}")
    return sw


# -- sweep files ------------------------------------------------------------------------------

_FIELDS = {f.name: f for f in fields(TrialConfig)}


def _setting(key: str, value):
    """A file's value for a TrialConfig setting, as the dataclass holds it; ConfigError if it cannot be."""
    if key == "fov":
        if isinstance(value, str):
            return parse_fov(value)
        if isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value):
            return (float(value[0]), float(value[1]))
        raise ConfigError(f"fov must be \"HxV\" or [H, V] in degrees, got {value!r}")
    default = _FIELDS[key].default
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = _is_number(value)
        value = float(value) if ok else value
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise ConfigError(f"{key} must be a {type(default).__name__}, got {value!r}")
    check_installed(TrialConfig(**{key: value}))   # the dataclass's own checks (range, choices), the installed ones
    return value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _line(text: str, table: str | None, key: str) -> int | None:
    """The line (1-based) where `key` is set in `table` (None: the top level), or None."""
    current = None
    key_re = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
    dotted = re.compile(rf"^\s*{re.escape(table)}\s*\.\s*[\"']?{re.escape(key)}[\"']?\s*=") if table else None
    header = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
    for n, line in enumerate(text.splitlines(), 1):
        m = header.match(line)
        if m:
            current = m.group(1).strip("\"' ")
            continue
        if current == table and key_re.match(line):
            return n
        if current is None and dotted is not None and dotted.match(line):
            return n
    return None


def load_toml(path: str | Path, trials: int | None = None, duration_s: float | None = None,
              seed_base: int | None = None, max_trials: int | None = None) -> Sweep:
    """A sweep file. Top level: name (default: the file's stem), experiment (default: name),
    task, strategies (default: all), trials, duration_s, seed_base; [vary]: settings, each a list
    of values; [fixed]: other settings (any TrialConfig field but sweep/experiment/seed/strategy).
    The command line's --trials, --duration and --seed-base win over the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read sweep file {path}: {e.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: {e}") from None

    def fail(table, key, why):
        n = _line(text, table, key)
        where = f"{path}:{n}" if n else str(path)
        raise ConfigError(f"{where}: {why}")

    for k in doc:
        if k not in TOP_KEYS:
            fail(None, k, f"unknown key {k!r}; a sweep file has: {', '.join(TOP_KEYS)}")
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        fail(None, "name", f"name must be a non-empty string, got {name!r}")
    experiment = doc.get("experiment", name)
    if not isinstance(experiment, str) or not experiment.strip():
        fail(None, "experiment", f"experiment must be a non-empty string, got {experiment!r}")
    strategies = doc.get("strategies", list(STRATEGIES))
    if not isinstance(strategies, list) or not strategies:
        fail(None, "strategies", f"strategies must be a non-empty list, e.g. [\"rug\", \"random\"], got {strategies!r}")
    for s in strategies:
        if s not in STRATEGIES:
            fail(None, "strategies", f"unknown strategy {s!r}; choose from: {', '.join(STRATEGIES)}")
    if len(set(strategies)) != len(strategies):
        fail(None, "strategies", "a strategy is listed twice")
    for key, kind in (("trials", int), ("seed_base", int), ("duration_s", float)):
        if key in doc and not (_is_number(doc[key]) if kind is float else
                               isinstance(doc[key], int) and not isinstance(doc[key], bool)):
            fail(None, key, f"{key} must be a{'n integer' if kind is int else ' number'}, got {doc[key]!r}")

    fixed: dict[str, Any] = {}
    for table in ("fixed", "vary"):
        if table in doc and not isinstance(doc[table], dict):
            fail(None, table, f"{table} must be a table ([{table}] followed by settings)")
    for key in ("task", "duration_s"):
        if key in doc:
            if key in doc.get("fixed", {}):
                fail("fixed", key, f"{key} is set both at the top and in [fixed]")
            try:
                fixed[key] = _setting(key, doc[key])
            except ConfigError as e:
                fail(None, key, str(e))
    vary: dict[str, list] = {}
    for table, out in (("fixed", fixed), ("vary", vary)):
        for key, value in doc.get(table, {}).items():
            if key in OWN_SETTINGS:
                fail(table, key, f"{key} is set by the sweep itself"
                     + (" (list them in strategies)" if key == "strategy" else "")
                     + (" (see trials and seed_base)" if key == "seed" else ""))
            if key not in _FIELDS:
                known = sorted(set(_FIELDS) - set(OWN_SETTINGS))
                fail(table, key, f"unknown setting {key!r}; settings are: {', '.join(known)}")
            try:
                if table == "vary":
                    if not isinstance(value, list) or not value:
                        raise ConfigError(f"[vary] {key} must be a non-empty list of values, got {value!r}")
                    out[key] = [_setting(key, v) for v in value]
                    if len(set(out[key])) != len(out[key]):
                        raise ConfigError(f"[vary] {key} lists a value twice")
                else:
                    out[key] = _setting(key, value)
            except ConfigError as e:
                fail(table, key, str(e))
    both = set(vary) & set(fixed)
    if both:
        k = sorted(both)[0]
        fail("fixed", k, f"{k} is both varied and fixed")
    if "duration_s" in vary and duration_s is not None:
        fail("vary", "duration_s", "--duration cannot override a varied duration_s")
    if "trials" in doc and doc["trials"] < 1:
        fail(None, "trials", f"trials must be >= 1, got {doc['trials']}")
    if "seed_base" in doc and doc["seed_base"] < 0:
        fail(None, "seed_base", f"seed_base must be >= 0, got {doc['seed_base']}")
    file_duration = float(fixed.pop("duration_s", DEFAULT_DURATION_S))
    return _checked(Sweep(name, (Experiment(experiment, vary, fixed, tuple(strategies)),),
                          trials if trials is not None else doc.get("trials", DEFAULT_TRIALS),
                          duration_s if duration_s is not None else file_duration,
                          seed_base if seed_base is not None else doc.get("seed_base", DEFAULT_SEED_BASE)),
                    max_trials)


def resolve(spec: str, **over) -> Sweep:
    """A named sweep or a sweep file (a path ending in .toml)."""
    if spec.endswith(".toml"):
        return load_toml(spec, **over)
    return named(spec, **over)


def value_label(exp: Experiment, config: dict) -> str:
    """What an experiment's row is labelled by: its varied settings' values ("60x40" for a FoV)."""
    if not exp.vary:
        return "-"
    parts = []
    for k in exp.vary:
        v = config.get(k, _FIELDS[k].default)          # an IMPLEMENTATION field is stored only off its default
        text = f"{v[0]:g}x{v[1]:g}" if k == "fov" else (f"{v:g}" if isinstance(v, float) else str(v))
        parts.append(text if len(exp.vary) == 1 else f"{k}={text}")
    return ", ".join(parts)
