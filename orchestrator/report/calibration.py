"""Calibration of the arms' beliefs: Eq. 2's P(success) of each reach and grasp against its outcome.

Pure functions of trials' event logs (the records of table `events`, as `store.trial_events`
returns them); no I/O. Issue 17 item 3; docs/results.md "Calibration".

* `decisions` pairs every reach and grasp decision of one trial with its realised outcome. A
  decision is an arm's `action` record whose action is one of KINDS and that logged `p_success`
  (the success probability Q-MDP's Eq. 2 weighed for the chosen action: the share of the target's
  particles within the threshold of where the hand is sent, services/arm/qmdp.py). Its outcome is
  the arm's `outcome` record answering it (an arm's outcomes answer its actions in order); an
  action cut off by the trial's end has none and is not counted.
  Pick & place: moveToObject (reach) and graspObject (grasp). Johansson's task: the moves aimed at
  a landmark (moveToBar, moveToTarget, moveToPos1..6: reach) and graspBar (grasp). Moves to a
  container, releases and moveToTable are left out (releases and moveToTable always succeed in
  Eq. 2; a container's success region is its footprint, not the threshold).
* Each decision also carries what the log tells about why it failed or not: how many fixations had
  seen its landmark before it (`looks`; 1 = the belief rests on one look), and, where the log holds
  the landmark's true position (a `spawned` world record, and no successful grasp of it since),
  `aim_error_m`, the distance from where the hand was sent (the action's target: the belief mean,
  or the hand's aim for a grasp) to the true centre. The world judges success at the hand's true
  end position (the aim plus the controller's error) within the threshold (raised to the
  controllers' floor); `offset_m` of the outcome is that distance.
* `reliability` bins decisions by predicted P(success): BINS equal-width bins over [0, 1] (the
  last one closed, so p = 1 falls in [0.9, 1]); per bin the count, the mean predicted, the
  realised success rate and its Wilson 95% score interval. Expected calibration error ECE =
  sum_b (n_b / N) |realised_b - predicted_b|; maximum calibration error MCE = max_b of the same
  over non-empty bins; Brier score = mean (p - outcome)^2. `ece_null95` is the 95th percentile of
  the ECE of outcomes drawn Bernoulli(p) from the same p's (NULL_DRAWS draws, seeded): the ECE a
  perfectly calibrated predictor shows at this N by chance alone; an ECE above it is
  miscalibration, not noise.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from robots.tasks.registry import TASKS

ARMS = ("left", "right")
KINDS = {"moveToObject": "reach", "graspObject": "grasp",
         "moveToBar": "reach", "moveToTarget": "reach", **{f"moveToPos{i}": "reach" for i in range(1, 7)},
         "graspBar": "grasp"}
GRASPS = ("graspObject", "graspBar")      # a successful one takes the object along: its spawn position is stale
BINS = 10
Z95 = 1.959963984540054                   # the standard normal's 97.5% quantile
NULL_DRAWS = 500


@dataclass(frozen=True)
class Decision:
    """One reach or grasp decision and its realised outcome."""
    arm: str
    action: str
    kind: str                    # reach | grasp
    landmark: str | None
    t: float
    p: float                     # Eq. 2's P(success) of the chosen action
    ok: bool                     # the outcome record says success
    looks: int                   # fixations that had seen the landmark before the decision
    aim_error_m: float | None    # |action target - landmark's true centre|, where the log knows it
    offset_m: float | None       # the outcome's |hand's end position - true centre|


def decisions(events: list[dict], kinds=None) -> list[Decision]:
    """One trial's reach and grasp decisions with their outcomes (module docstring). `kinds`: the
    action names to count (default: KINDS). Raises ValueError when an outcome does not answer the
    action it pairs with (a broken log)."""
    kinds = KINDS if kinds is None else {k: KINDS.get(k, k) for k in kinds}
    events = sorted(events, key=lambda e: e["seq"])
    looks: Counter = Counter()
    truth: dict[str, np.ndarray] = {}
    pending: dict[str, list] = {a: [] for a in ARMS}          # arm -> actions awaiting their outcomes
    out: list[Decision] = []
    for e in events:
        src, kind, d = e["source"], e["kind"], e["data"]
        if src == "world" and kind == "spawned" and d.get("xy") is not None:
            truth[d["landmark"]] = np.asarray(d["xy"], dtype=float)[:2]
        elif src == "world" and kind in ("placed", "fallen"):
            truth.pop(d.get("landmark"), None)
        elif src == "gaze" and kind == "fixation":
            for s in d.get("seen") or ():
                looks[s] += 1
        elif src in ARMS and kind == "action":
            lm, tgt = d.get("landmark"), d.get("target")
            aim = None
            if lm in truth and tgt is not None:
                aim = float(np.linalg.norm(np.asarray(tgt, dtype=float)[:2] - truth[lm]))
            pending[src].append((float(e["t"]), d, looks[lm] if lm is not None else 0, aim))
        elif src in ARMS and kind == "outcome":
            if not pending[src]:
                raise ValueError(f"event {e['seq']}: an outcome of arm {src} answers no action")
            t, act, n_looks, aim = pending[src].pop(0)
            if act.get("action") != d.get("action"):
                raise ValueError(f"event {e['seq']}: arm {src}'s outcome of {d.get('action')!r} answers its "
                                 f"action {act.get('action')!r}")
            ok = d.get("outcome") == "success"
            if act.get("action") in GRASPS and ok:
                truth.pop(act.get("landmark"), None)            # it moves with the hand now
            p = act.get("p_success")
            if act.get("action") in kinds and p is not None:
                out.append(Decision(src, act["action"], kinds[act["action"]], act.get("landmark"), t, float(p), ok,
                                    n_looks, aim, None if d.get("offset_m") is None else float(d["offset_m"])))
    return sorted(out, key=lambda x: (x.t, x.arm))


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of k successes in n trials (nan, nan for n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    ph = k / n
    den = 1 + z * z / n
    centre = (ph + z * z / (2 * n)) / den
    half = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Bin:
    lo: float
    hi: float
    n: int
    predicted: float             # mean P(success) of the bin's decisions (nan if empty)
    realised: float              # their success rate (nan if empty)
    ci_low: float                # Wilson 95% interval of `realised`
    ci_high: float

    @property
    def covers(self) -> bool:
        """The interval holds the bin's mean prediction (the diagonal)."""
        return self.n > 0 and self.ci_low <= self.predicted <= self.ci_high


@dataclass(frozen=True)
class Reliability:
    n: int
    bins: list[Bin]
    ece: float
    mce: float
    brier: float
    predicted: float             # mean P(success) over all decisions
    realised: float              # success rate over all decisions
    ece_null95: float            # module docstring
    extra: dict = field(default_factory=dict)

    @property
    def miscalibrated_bins(self) -> list[Bin]:
        return [b for b in self.bins if b.n and not b.covers]


def _bin_index(p: np.ndarray, n_bins: int) -> np.ndarray:
    return np.minimum((p * n_bins).astype(int), n_bins - 1)


def _ece(p: np.ndarray, y: np.ndarray, idx: np.ndarray, n_bins: int) -> np.ndarray:
    """ECE of one or many outcome vectors y (..., N) for the same p (N,)."""
    sp = np.bincount(idx, weights=p, minlength=n_bins)
    y2 = np.atleast_2d(y).astype(float)
    sy = np.stack([np.bincount(idx, weights=r, minlength=n_bins) for r in y2])
    return np.abs(sy - sp).sum(axis=-1) / len(p)


def reliability(p, ok, n_bins: int = BINS, seed: int = 0, null_draws: int = NULL_DRAWS) -> Reliability:
    """The reliability table of predictions p (N,) in [0, 1] and outcomes ok (N,) (module docstring)."""
    p = np.asarray(p, dtype=float).ravel()
    y = np.asarray(ok, dtype=bool).ravel()
    if p.shape != y.shape:
        raise ValueError(f"{len(p)} predictions but {len(y)} outcomes")
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    if len(p) and (np.nanmin(p) < 0 or np.nanmax(p) > 1 or np.isnan(p).any()):
        raise ValueError("predictions must lie in [0, 1]")
    nan = float("nan")
    if len(p) == 0:
        return Reliability(0, [Bin(i / n_bins, (i + 1) / n_bins, 0, nan, nan, nan, nan) for i in range(n_bins)],
                           nan, nan, nan, nan, nan, nan)
    idx = _bin_index(p, n_bins)
    bins = []
    for i in range(n_bins):
        m = idx == i
        n = int(m.sum())
        if n:
            k = int(y[m].sum())
            lo, hi = wilson(k, n)
            bins.append(Bin(i / n_bins, (i + 1) / n_bins, n, float(p[m].mean()), k / n, lo, hi))
        else:
            bins.append(Bin(i / n_bins, (i + 1) / n_bins, 0, nan, nan, nan, nan))
    ece = float(_ece(p, y, idx, n_bins)[0])
    mce = max(abs(b.realised - b.predicted) for b in bins if b.n)
    rng = np.random.default_rng(seed)
    null = _ece(p, rng.random((null_draws, len(p))) < p, idx, n_bins) if null_draws else np.array([nan])
    return Reliability(len(p), bins, ece, float(mce), float(np.mean((p - y) ** 2)), float(p.mean()), float(y.mean()),
                       float(np.quantile(null, 0.95)))


def of_decisions(ds, n_bins: int = BINS) -> Reliability:
    return reliability([d.p for d in ds], [d.ok for d in ds], n_bins)


def by_group(trials, n_bins: int = BINS, kinds=None) -> dict[str, dict[str, Reliability]]:
    """`trials`: iterable of (condition label, strategy, events). condition -> strategy -> the
    reliability of their pooled decisions, both in first-seen order."""
    pooled: dict[str, dict[str, list]] = {}
    for cond, strategy, events in trials:
        pooled.setdefault(cond, {}).setdefault(strategy, []).extend(decisions(events, kinds))
    return {c: {s: of_decisions(ds, n_bins) for s, ds in g.items()} for c, g in pooled.items()}


# -- text ---------------------------------------------------------------------------------
def _f(x, fmt="{:.2f}"):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def summary_rows(groups: dict[str, dict[str, Reliability]], names=None) -> list[list[str]]:
    """One row per condition x strategy: decisions, mean predicted, realised, ECE (and the null's
    95th percentile), MCE, Brier, bins whose interval misses the diagonal; the header first."""
    names = names or {}
    rows = [["condition", "strategy", "decisions", "mean P(success)", "realised", "ECE", "ECE if calibrated (95%)",
             "MCE", "Brier", "bins off the diagonal"]]
    for cond, g in groups.items():
        for s, r in g.items():
            rows.append([cond, names.get(s, s), str(r.n), _f(r.predicted), _f(r.realised), _f(r.ece, "{:.3f}"),
                         _f(r.ece_null95, "{:.3f}"), _f(r.mce), _f(r.brier, "{:.3f}"),
                         f"{len(r.miscalibrated_bins)} of {sum(1 for b in r.bins if b.n)}" if r.n else "-"])
    return rows


def bin_rows(r: Reliability) -> list[list[str]]:
    """The reliability table of one group: non-empty bins, header first."""
    rows = [["P(success) bin", "n", "mean predicted", "realised", "95% interval (Wilson)", ""]]
    for b in r.bins:
        if b.n:
            rows.append([f"[{b.lo:.1f}, {b.hi:.1f}{']' if b.hi >= 1 else ')'}", str(b.n), _f(b.predicted), _f(b.realised),
                         f"[{b.ci_low:.2f}, {b.ci_high:.2f}]", "" if b.covers else "off"])
    return rows


def to_json(r: Reliability) -> dict:
    def num(x):
        return None if isinstance(x, float) and math.isnan(x) else x
    return {"n": r.n, "ece": num(r.ece), "ece_null95": num(r.ece_null95), "mce": num(r.mce), "brier": num(r.brier),
            "predicted": num(r.predicted), "realised": num(r.realised),
            "bins": [{"lo": b.lo, "hi": b.hi, "n": b.n, "predicted": num(b.predicted), "realised": num(b.realised),
                      "ci": [num(b.ci_low), num(b.ci_high)]} for b in r.bins if b.n]}


# -- the figure ---------------------------------------------------------------------------
def figure(group: dict[str, Reliability], title: str, names=None, colours=None) -> bytes:
    """A reliability diagram (PNG): realised success rate against mean predicted P(success) per
    bin, one series per strategy, Wilson 95% intervals as bars, the diagonal, each point's count;
    below, the decisions per bin."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names, colours = names or {}, colours or {}
    fig = Figure(figsize=(6.4, 6.4))
    FigureCanvasAgg(fig)
    ax, hx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="calibrated")
    series = [s for s, r in group.items() if r.n]
    width = 0.8 / max(1, len(series)) / BINS
    for i, s in enumerate(series):
        r = group[s]
        bs = [b for b in r.bins if b.n]
        dx = (i - (len(series) - 1) / 2) * width * 0.5       # a small offset so the bars do not hide each other
        x = np.array([b.predicted for b in bs]) + dx
        y = np.array([b.realised for b in bs])
        err = np.clip([[b.realised - b.ci_low for b in bs], [b.ci_high - b.realised for b in bs]], 0, None)
        line = ax.errorbar(x, y, yerr=err, marker="o", ms=4, capsize=2, lw=1, ls="none", color=colours.get(s),
                           label=f"{names.get(s, s)} (n {r.n}, ECE {r.ece:.3f})")
        for xi, yi, b in zip(x, y, bs):
            ax.annotate(str(b.n), (xi, yi), textcoords="offset points", xytext=(3, -9), fontsize=6,
                        color=line[0].get_color())
        centres = np.array([(b.lo + b.hi) / 2 for b in bs]) + (i - (len(series) - 1) / 2) * width
        hx.bar(centres, [b.n for b in bs], width=width, color=line[0].get_color())
    ax.set_xlim(0, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_ylabel("realised success rate")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    hx.set_yscale("log")
    hx.set_ylabel("decisions")
    hx.set_xlabel(f"predicted P(success) (Eq. 2), {BINS} equal-width bins")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


# -- what gazelab analyze and gazelab report show ------------------------------------------
def condition_label(task: str, threshold_cm: float, noise: float, fov_h: float, fov_v: float) -> str:
    """A stored trial's condition: the paper's three variables (and the task, if not pick & place)."""
    base = f"{threshold_cm:g} cm, noise {noise:g}, FoV {fov_h:g}x{fov_v:g}"
    named = bool(task) and (task not in TASKS or TASKS[task].named_in_labels)
    return f"{task}, {base}" if named else base


def text_lines(groups: dict[str, dict[str, Reliability]], names=None, causes=None) -> list[str]:
    """gazelab analyze's calibration part: the summary table, each group's reliability table, then
    per condition the causes table (`causes`: condition -> `causes` rows)."""
    def table(rows):
        w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        return [r[0].ljust(w[0]) + "".join(c.rjust(x + 2) for c, x in zip(r[1:], w[1:])) for r in rows]
    names = names or {}
    out = ["", f"Calibration of P(success) (Eq. 2) against realised success, reach and grasp decisions, "
               f"{BINS} equal-width bins; intervals Wilson 95%; 'ECE if calibrated' = the 95th percentile of the "
               "ECE of outcomes drawn from the predictions themselves", *table(summary_rows(groups, names))]
    for cond, g in groups.items():
        for s, r in g.items():
            if r.n:
                out += ["", f"{cond}, {names.get(s, s)}: {r.n} decisions, ECE {r.ece:.3f}", *table(bin_rows(r))]
    for cond, rows in (causes or {}).items():
        out += ["", f"{cond}, all strategies: why P(success) and success differ (" + CAUSES_NOTE + ")", *table(rows)]
    return out


def ece_table(groups: dict[str, dict[str, Reliability]], strategies, names=None) -> list[list[str]]:
    """Strategies x conditions: ECE (decisions), * where the ECE exceeds what a calibrated predictor
    shows at that count (ece_null95); header first."""
    names = names or {}
    conds = list(groups)
    rows = [["strategy", *conds]]
    for s in strategies:
        row = [names.get(s, s)]
        for c in conds:
            r = groups[c].get(s)
            row.append("-" if r is None or not r.n else
                       f"{r.ece:.3f} ({r.n})" + (" *" if r.ece > r.ece_null95 else ""))
        rows.append(row)
    return rows


def report_blocks(groups: dict[str, dict[str, Reliability]], title: str, slug: str, strategies, names=None,
                  causes=None, colours=None) -> list:
    """The report's calibration blocks of one experiment: a reliability diagram per condition, the
    table of ECE per strategy x condition, then per condition the causes table (`causes`:
    condition -> `causes` rows). [] when no trial logged a P(success)."""
    names = names or {}
    if not any(r.n for g in groups.values() for r in g.values()):
        return []
    doc: list = []
    for i, (cond, g) in enumerate(groups.items()):
        ordered = {s: g[s] for s in strategies if s in g}
        if any(r.n for r in ordered.values()):
            doc.append(("fig", f"fig-calibration-{slug}-{i + 1}.png", figure(ordered, f"{title}: {cond}", names, colours),
                        f"{title}, {cond}: realised success rate of reach and grasp decisions against their mean "
                        f"predicted P(success) (Eq. 2) in {BINS} equal-width bins, Wilson 95% intervals, counts beside "
                        "the points and below; dashed: calibrated."))
    doc += [("p", "Expected calibration error (count-weighted |realised - predicted| over the bins; decisions in "
                  "brackets); * = larger than the 95th percentile of the ECE of outcomes drawn from the predictions "
                  "themselves, i.e. miscalibration beyond chance. Causes measured: docs/results.md, 'Calibration'."),
            ("table", ece_table(groups, strategies, names))]
    for cond, rows in (causes or {}).items():
        if len(rows) > 1:
            doc += [("p", f"{cond}, all strategies: why P(success) and success differ ({CAUSES_NOTE})."),
                    ("table", rows)]
    return doc


# -- the causes of miscalibration -----------------------------------------------------------
CAUSES_NOTE = ("aim within threshold: the share of decisions whose hand was sent within the threshold of the "
               "landmark's true centre, what P(success) predicts with an exact controller; controller model: the "
               "success the controller's noise predicts given each aim")


def controller_success(aim_error_m: float, threshold_m: float, controller_sd: float | None) -> float:
    """P(the hand ends within the threshold of the true centre | it was sent aim_error_m from it),
    the world's controller adding N(0, controller_sd^2) per axis (robots/kinematic/world.py): a
    non-central chi-square with 2 degrees of freedom."""
    if controller_sd is None:
        return float("nan")
    if controller_sd <= 0:
        return float(aim_error_m <= threshold_m)
    from scipy.stats import ncx2
    return float(ncx2.cdf((threshold_m / controller_sd) ** 2, 2, (aim_error_m / controller_sd) ** 2))


def causes(items) -> list[list[str]]:
    """What the log says about why P(success) and success differ. `items`: (Decision, threshold_m
    the world judges by, controller_sd) triples. Rows (header first): reaches by the number of looks
    at their landmark (1: the belief rests on one fixation), reaches whose aim was within / beyond
    the threshold of the true centre (the belief right / wrong: what Eq. 2's P(success) predicts
    with a perfect controller), grasps. Columns: decisions, mean P(success), realised success, the
    share whose aim was within the threshold, and the success the controller's noise alone predicts
    given each aim (`controller_success`). Decisions whose truth is unknown count in the first
    three columns only."""
    items = list(items)
    rows = [["decisions", "n", "mean P(success)", "realised", "aim within threshold", "controller model"]]

    def row(label, sel):
        known = [(d, th, sd) for d, th, sd in sel if d.aim_error_m is not None]
        rows.append([label, str(len(sel)), _f(np.mean([d.p for d, _, _ in sel]) if sel else None),
                     _f(np.mean([d.ok for d, _, _ in sel]) if sel else None),
                     _f(np.mean([d.aim_error_m <= th for d, th, _ in known]) if known else None),
                     _f(float(np.mean([controller_success(d.aim_error_m, th, sd) for d, th, sd in known]))
                        if known else None)])
    reach = [x for x in items if x[0].kind == "reach"]
    for lab, f in (("reach, 1 look", lambda d: d.looks == 1), ("reach, 2 looks", lambda d: d.looks == 2),
                   ("reach, 3+ looks", lambda d: d.looks >= 3)):
        row(lab, [x for x in reach if f(x[0])])
    row("reach, aim within threshold", [x for x in reach if x[0].aim_error_m is not None and x[0].aim_error_m <= x[1]])
    row("reach, aim beyond threshold", [x for x in reach if x[0].aim_error_m is not None and x[0].aim_error_m > x[1]])
    row("reach, all", reach)
    row("grasp, all", [x for x in items if x[0].kind == "grasp"])
    return rows


def controller_sd_estimate(items, max_aim_m: float = 0.005) -> float | None:
    """The controller's per-axis sd the log implies: sqrt(mean(offset^2 - aim^2) / 2) over reaches
    with both known and aim <= max_aim_m (the hand's end = aim + an independent isotropic error;
    a large aim makes the cross term 2 aim.e, of mean 0, swamp the estimate)."""
    v = [d.offset_m ** 2 - d.aim_error_m ** 2 for d, _, _ in items
         if d.kind == "reach" and d.offset_m is not None and d.aim_error_m is not None and d.aim_error_m <= max_aim_m]
    return None if not v else float(np.sqrt(max(0.0, np.mean(v)) / 2))
