"""The report a researcher reads: the paper's figures, statistics and claims for stored trials.

`experiments` splits a table of trials (one row per stored trial, as orchestrator.report.selection
reads them) into the experiments of Sec. 4; `build` turns them into a document (a list of
blocks: headings, paragraphs, tables, figures) and `write` renders it as report.md with PNG
figures beside it and as a self-contained report.html (figures inline, base64 PNG). No I/O but
`write`; no statistics here (orchestrator.report.stats, orchestrator.report.claims, orchestrator.report.analyze).
"""
from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from orchestrator.report import analyze, calibration, claims, johansson as johansson_report, stats
from orchestrator.report.claims import NAMES, PAPER_STRATEGIES, fmt_p
from orchestrator.report.figures import COLOURS, png

# the varied variable of a named experiment (otherwise inferred; docs/choices.md "The report and gazelab analyze")
VARIABLE = {"sensitivity": "threshold_cm", "noise": "noise", "fov": "fov"}
AXIS = {"threshold_cm": "reach/grasp threshold (cm)", "noise": "observation-noise factor",
        "fov": "field of view (degrees, H x V)"}
REFERENCE = "oracle"                  # an upper bound, not in the paper: shown, never tested
_NOT_CONDITIONS = {"strategy", "seed", "sweep", "experiment"}


def value_label(variable: str, row) -> str:
    if variable == "fov":
        return f"{row['fov_h']:g}x{row['fov_v']:g}"
    return f"{row[variable]:g}"


def strategy_order(names) -> list[str]:
    names = set(names)
    first = [s for s in (*PAPER_STRATEGIES, REFERENCE) if s in names]
    return first + sorted(names - set(first))


@dataclass
class Experiment:
    """The trials of one experiment of one sweep, with the varied variable's values in order."""
    sweep: str
    name: str
    variable: str                        # threshold_cm | noise | fov | a combination | "" (strategy only)
    values: list[str]
    trials: pd.DataFrame                 # every stored trial (any status), with columns value and x
    mechanisms: dict = field(default_factory=dict)    # strategy -> analyze.figures (filled by the caller)
    calibration: dict = field(default_factory=dict)   # value -> strategy -> calibration.Reliability (the caller)
    calibration_causes: dict = field(default_factory=dict)    # value -> calibration.causes rows (the caller)

    @property
    def data(self) -> pd.DataFrame:
        """Completed trials only: strategy, value, x, placed."""
        d = self.trials[self.trials.status == "completed"]
        return d[["strategy", "value", "x", "placed"]].reset_index(drop=True)

    @property
    def failed(self) -> pd.DataFrame:
        return self.trials[self.trials.status != "completed"]

    @property
    def strategies(self) -> list[str]:
        return strategy_order(self.data.strategy.unique())

    @property
    def title(self) -> str:
        return self.name if not self.sweep or self.sweep == self.name else f"{self.name} (sweep {self.sweep})"

    @property
    def axis(self) -> str:
        return AXIS.get(self.variable, self.variable or "condition")


def experiments(trials: pd.DataFrame) -> list[Experiment]:
    """Split stored trials into experiments by (sweep, experiment). A trial without an
    experiment name takes its sweep's name ('trials' if none). The varied variable is the
    experiment's own (sensitivity -> threshold, noise -> noise, fov -> FoV), else the one of
    threshold, noise, FoV with more than one value among its trials (several: all of them)."""
    t = trials.copy()
    t["sweep"] = t.sweep.fillna("")
    t["experiment"] = [e or s or "trials" for e, s in zip(t.experiment.fillna(""), t.sweep.fillna(""))]
    t["placed"] = t.objects_placed.astype(float)
    out = []
    for (sweep, name), g in t.groupby(["sweep", "experiment"], sort=False):
        g = g.copy()
        variable = VARIABLE.get(name)
        if variable is None:
            varied = [v for v, cols in (("threshold_cm", ["threshold_cm"]), ("noise", ["noise"]),
                                        ("fov", ["fov_h", "fov_v"])) if len(g[cols].drop_duplicates()) > 1]
            variable = "+".join(varied)
        if variable in ("threshold_cm", "noise", "fov"):
            g["value"] = [value_label(variable, r) for _, r in g.iterrows()]
            g["x"] = g["fov_h" if variable == "fov" else variable].astype(float)
        elif variable:
            parts = variable.split("+")
            g["value"] = [" / ".join(f"{p} {value_label(p, r)}" for p in parts) for _, r in g.iterrows()]
            g["x"] = pd.factorize(g.value, sort=True)[0].astype(float)
        else:
            g["value"] = [f"{r.threshold_cm:g} cm, noise {r.noise:g}, {r.fov_h:g}x{r.fov_v:g}" for r in g.itertuples()]
            g["x"] = 0.0
        order = g.drop_duplicates("value").sort_values("x", ascending=(variable != "fov"))
        out.append(Experiment(sweep, name, variable, list(order.value), g))
    known = list(VARIABLE)                      # the paper's order: Sec. 4.1, 4.2, 4.3, then the rest
    return sorted(out, key=lambda e: (e.sweep, known.index(e.name) if e.name in known else len(known), e.name))


def conditions(exp: Experiment) -> list[str]:
    """The settings every trial of the experiment shares (from the stored configs), except the
    varied variable, the strategy and the seed."""
    cfgs = [json.loads(c) for c in exp.trials.config]
    varied = {"threshold_cm": {"threshold_cm"}, "noise": {"noise"}, "fov": {"fov"}}
    skip = set(_NOT_CONDITIONS)
    for part in exp.variable.split("+"):
        skip |= varied.get(part, set())
    keys = sorted(set().union(*cfgs) - skip) if cfgs else []
    out = []
    for k in keys:
        vals = {json.dumps(c.get(k), sort_keys=True) for c in cfgs}
        if len(vals) == 1:
            v = cfgs[0].get(k)
            out.append(f"{k}={'x'.join(f'{a:g}' for a in v)}" if k == "fov" and isinstance(v, list) else f"{k}={v!r}")
        else:
            out.append(f"{k}: {len(vals)} different")
    return out


def fixed_conditions(exp: Experiment) -> str:
    """The paper's three variables and the trial length where they do not vary."""
    t, parts = exp.trials, []
    varied = exp.variable.split("+")
    if "threshold_cm" not in varied and t.threshold_cm.nunique() == 1:
        parts.append(f"threshold {t.threshold_cm.iloc[0]:g} cm")
    if "noise" not in varied and t.noise.nunique() == 1:
        parts.append(f"noise {t.noise.iloc[0]:g}")
    if "fov" not in varied and len(t[["fov_h", "fov_v"]].drop_duplicates()) == 1:
        parts.append(f"FoV {t.fov_h.iloc[0]:g}x{t.fov_v.iloc[0]:g}")
    d = sorted(t.duration_s.unique())
    parts.append(f"{d[0]:g} s" if len(d) == 1 else f"{d[0]:g}-{d[-1]:g} s")
    return ", ".join(parts)


# -- figures ------------------------------------------------------------------------------
def performance_figure(exp: Experiment) -> bytes:
    """Fig. 4b/5b/6b: top, objects placed (mean, 95% CI) per strategy over the values;
    bottom, each strategy's mean over its best mean (the CI scaled alike)."""
    from matplotlib.figure import Figure

    cs = stats.cells(exp.data)
    fig = Figure(figsize=(7.0, 6.4))
    top, bottom = fig.subplots(2, 1, sharex=True)
    xs = np.arange(len(exp.values))
    strategies = exp.strategies
    width = 0.04 * (len(strategies) - 1)
    peak = 1.0
    for i, s in enumerate(strategies):
        dx = (i / max(1, len(strategies) - 1) - 0.5) * width
        m = np.array([cs[(s, v)].mean if (s, v) in cs else np.nan for v in exp.values])
        lo = np.array([cs[(s, v)].ci_low if (s, v) in cs else np.nan for v in exp.values])
        hi = np.array([cs[(s, v)].ci_high if (s, v) in cs else np.nan for v in exp.values])
        err = np.nan_to_num(np.vstack([m - lo, hi - m]))
        style = dict(color=COLOURS.get(s), marker="o", ms=4, capsize=3, lw=1.4, label=NAMES.get(s, s))
        if s == REFERENCE:
            style.update(ls="--", marker="s", label="Oracle (bound)")
        top.errorbar(xs + dx, m, yerr=err, **style)
        best = np.nanmax(m) if np.isfinite(m).any() else np.nan
        if best > 0:
            bottom.errorbar(xs + dx, m / best, yerr=err / best, **style)
            peak = max(peak, float(np.nanmax(m / best + err[1] / best)))
    top.set_ylabel("objects placed")
    top.grid(alpha=0.3)
    top.legend(fontsize=8, ncol=3, loc="best")
    bottom.set_ylabel("proportion of best case")
    bottom.set_ylim(0, min(peak, 1.6) * 1.05)          # a CI of a few trials can reach far above 1
    bottom.set_xlim(-0.5, len(xs) - 0.5)
    bottom.grid(alpha=0.3)
    long = len(exp.values) >= 8 or max(len(v) for v in exp.values) > 12
    bottom.set_xticks(xs, exp.values, rotation=20 if long else 0, ha="right" if long else "center")
    bottom.set_xlabel(exp.axis)
    top.set_title(f"{exp.title}: mean and 95% CI per strategy", fontsize=10)
    return png(fig)


# -- the document -------------------------------------------------------------------------
def _slug(text):
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "experiment"


def _mean_ci(c: stats.Cell | None) -> str:
    if c is None:
        return "-"
    if not np.isfinite(c.ci_low):
        return f"{c.mean:.2f} (n={c.n})"
    return f"{c.mean:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}] (n={c.n})"


def means_table(exp: Experiment) -> list[list[str]]:
    cs = stats.cells(exp.data)
    rows = [[exp.axis, *(NAMES.get(s, s) for s in exp.strategies)]]
    for v in exp.values:
        rows.append([v, *(_mean_ci(cs.get((s, v))) for s in exp.strategies)])
    rows.append(["robustness (mean proportion of best)",
                 *(_num(stats.robustness(exp.data, s, exp.values)) for s in exp.strategies)])
    return rows


def _num(x, fmt="{:.2f}"):
    return "-" if x is None or not np.isfinite(x) else fmt.format(x)


def anova_block(exp: Experiment) -> list:
    d = exp.data[exp.data.strategy != REFERENCE]
    if d.strategy.nunique() < 2 and d.value.nunique() < 2:
        return [("p", "ANOVA: needs at least two strategies or two values (besides the oracle).")]
    t = stats.anova_two_way(d)
    rows = [["source", "sum of squares", "df", "F", "p"]]
    for name, r in t.iterrows():
        rows.append([name, _num(r.sum_sq), _num(r.df, "{:g}"), _num(r.F), fmt_p(r.p)])
    kind = "Two-way" if d.strategy.nunique() > 1 and d.value.nunique() > 1 else "One-way"
    if kind == "Two-way" and "*" not in t.attrs["model"]:
        kind += " (additive: a cell is empty or none has two trials, so no interaction term)"
    return [("p", f"{kind} ANOVA of objects placed (statsmodels ols + anova_lm, type II sums of squares; "
                  f"model {t.attrs['model']}), {d.strategy.nunique()} strategies x {d.value.nunique()} values, "
                  f"{len(d)} trials, oracle excluded."),
            ("table", rows)]


def ttest_block(exp: Experiment) -> list:
    d = exp.data[exp.data.strategy != REFERENCE]
    others = [s for s in exp.strategies if s not in ("rug", REFERENCE)]
    if "rug" not in set(d.strategy) or not others:
        return [("p", "t-tests of RUG against each strategy: no data (RUG or the others not in this selection).")]
    rows = [[exp.axis, *(f"RUG vs {NAMES.get(o, o)}" for o in others)]]
    for v in exp.values:
        cells_ = []
        for o in others:
            t = stats.ttest(d, "rug", o, v)
            cells_.append("-" if not np.isfinite(t.mean_a) or not np.isfinite(t.mean_b) else
                          f"{t.difference:+.2f}, t={_num(t.t)}, p={fmt_p(t.p)}")
        rows.append([v, *cells_])
    return [("p", "Two-tailed unpaired (Student) t-tests of RUG against each strategy at each value "
                  "(scipy.stats.ttest_ind): RUG's mean minus the other's, t, p."), ("table", rows)]


def claims_rows(pairs) -> list[list[str]]:
    rows = [["section", "claim (paper)", "test", "verdict", "p", "detail"]]
    for c, v in pairs:
        rows.append([c.section, c.text, c.test, v.verdict, fmt_p(v.p), v.detail])
    return rows


def mechanism_block(exp: Experiment) -> list:
    if not exp.mechanisms:
        return []
    if not any(f.get("n", {}).get("fixations") for f in exp.mechanisms.values()):
        return [("p", "Mechanism figures: no event records for these trials.")]
    return [("p", "Mechanism figures (gazelab analyze) over the experiment's completed trials, pooled over "
                  "values: decisions, fixations and arm time are counted across trials."),
            ("table", analyze.format_table({NAMES.get(s, s): f for s, f in exp.mechanisms.items()}))]


def build(exps: list[Experiment], header: dict, johansson=None, rewards=None, pictures: list | None = None) -> list:
    """The document: a header, then per experiment its figure, tables, tests and claims, then
    the paper's claims whose experiment is not in the selection, then the pictures of a trial per
    strategy (`pictures`: orchestrator.report.pictures.blocks), then Johansson's task (Sec. 5,
    orchestrator.report.johansson) and the rewards task (Sec. 6, orchestrator.report.rewards) if the
    selection holds their trials."""
    if rewards is not None and johansson is None and not exps:     # the rewards task alone
        from orchestrator.report import rewards as rewards_report
        return [("h", 1, "gazelab report: Nunez-Varela & Wyatt (2013), Sec. 6's proposed experiment"),
                ("p", f"Store {header['db']}; sweep {header['sweep']}; generated {header['date']}. "
                      f"{header['trials']} trials selected: {header['completed']} completed, {header['failed']} failed "
                      f"(failed trials are listed and not used); stored {header['stored_from']} to "
                      f"{header['stored_to']}.")] + rewards_report.section(rewards)
    doc: list = [("h", 1, "gazelab report: Nunez-Varela & Wyatt (2013), Sec. 4"
                  + (" and 5" if johansson is not None and exps else "") if exps or johansson is None
                  else "gazelab report: Nunez-Varela & Wyatt (2013), Sec. 5")]
    doc.append(("p", f"Store {header['db']}; sweep {header['sweep']}; generated {header['date']}. "
                     f"{header['trials']} trials selected: {header['completed']} completed, {header['failed']} failed "
                     f"(failed trials are listed and not used); stored {header['stored_from']} to {header['stored_to']}."
                     + (f" {header['interfered']} trials were interfered with: messages were rejected while they ran "
                        "(listed under 'Interfered trials')." if header.get("interfered") else "")))
    doc.append(("p", "Error bars and intervals: t-based 95% confidence intervals of the mean. "
                     "Oracle (acts on the true positions, not in the paper) is an upper bound: shown in the figures "
                     "and tables, left out of the ANOVA, t-tests and claims."))
    if exps:
        rows = [["experiment", "varied", "values", "fixed", "strategies", "trials (completed / failed)"]]
        for e in exps:
            rows.append([e.title, e.axis, ", ".join(e.values), fixed_conditions(e), ", ".join(NAMES.get(s, s) for s in e.strategies),
                         f"{len(e.data)} / {len(e.failed)}"])
        doc += [("h", 2, "Conditions"), ("table", rows)]
    abl = ablation_rows(exps)
    if abl:
        doc += [("h", 2, "Ablation: each switch alone against the defaults"),
                ("p", "Objects placed per trial, mean [95% CI] (n trials). Rows: the defaults, then each reading of "
                      "the paper kept as a switch set to its alternative alone (docs/choices.md, 'Switches'); "
                      "a * marks a cell whose CI does not overlap the defaults' CI of the same strategy and condition.")]
        for cond, rows in abl:
            doc += [("h", 3, cond), ("table", rows)]
    failed = pd.concat([e.failed.assign(exp=e.title) for e in exps]) if exps else pd.DataFrame()
    if len(failed):
        rows = [["trial", "experiment", "strategy", "value", "seed", "status", "error"]]
        for r in failed.itertuples():
            rows.append([r.trial_id, r.exp, r.strategy, r.value, str(r.seed), r.status, (r.error or "")[:160]])
        doc += [("h", 2, f"Failed trials ({len(failed)})"), ("table", rows)]
    interfered = pd.concat([e.trials[e.trials.interference.fillna("").astype(bool)].assign(exp=e.title)
                            for e in exps]) if exps and "interference" in exps[0].trials else pd.DataFrame()
    if len(interfered):
        rows = [["trial", "experiment", "strategy", "value", "seed", "status", "interference"]]
        for r in interfered.itertuples():
            rows.append([r.trial_id, r.exp, r.strategy, r.value, str(r.seed), r.status, r.interference[:200]])
        doc += [("h", 2, f"Interfered trials ({len(interfered)})"),
                ("p", "Messages were rejected while these trials ran (a malformed or unexpected message, or one "
                      "that named another sender: docs/security.md). They are kept in the analysis; each row says "
                      "how many were rejected, by whom, and the first one's reason."),
                ("table", rows)]
    from orchestrator.report import robustness as robustness_report   # the unknowns' map; its experiments get no detail of their own
    doc += robustness_report.section(exps)
    for exp in robustness_report.others(exps):
        d = exp.data
        doc.append(("h", 2, f"Experiment {exp.title}: objects placed against {exp.axis}"))
        n = d.groupby(["strategy", "value"]).size()
        doc.append(("p", f"{len(exp.trials)} trials ({len(d)} completed, {len(exp.failed)} failed); "
                         f"{len(exp.strategies)} strategies x {len(exp.values)} values; "
                         f"trials per cell {n.min() if len(n) else 0}-{n.max() if len(n) else 0}. "
                         f"Varied: {exp.axis} = {', '.join(exp.values)}."))
        doc.append(("p", "Conditions: " + "; ".join(conditions(exp))))
        if len(d):
            doc.append(("fig", f"fig-{_slug(exp.title)}.png", performance_figure(exp),
                        f"{exp.title}: top, objects placed (mean, 95% CI); bottom, each strategy's mean over its best "
                        "mean over the values (CI scaled by the same factor)."))
            doc += [("h", 3, "Means and 95% confidence intervals"), ("table", means_table(exp))]
            doc += [("h", 3, "ANOVA")] + anova_block(exp)
            doc += [("h", 3, "RUG against each strategy")] + ttest_block(exp)
        mech = mechanism_block(exp)
        if mech:
            doc += [("h", 3, "Mechanisms")] + mech
        cl = claims.claims_for(exp.name)
        if cl:
            doc += [("h", 3, f"The paper's claims (Sec. {cl[0].section})"),
                    ("table", claims_rows((c, claims.evaluate(c, d)) for c in cl))]
    cal = [(e, calibration.report_blocks(e.calibration, e.title, _slug(e.title), e.strategies, NAMES,
                                                     e.calibration_causes, COLOURS)) for e in robustness_report.others(exps)]
    if any(b for _, b in cal):
        doc += [("h", 2, "Calibration: P(success) of Eq. 2 against realised success"),
                ("p", "For every reach (moveToObject) and grasp (graspObject) decision of the completed trials, "
                      "the success probability Eq. 2 weighed for it and whether it succeeded (orchestrator/report/calibration.py).")]
        for e, blocks in cal:
            if blocks:
                doc += [("h", 3, e.title)] + blocks
    names = {e.name for e in exps}
    missing = [c for c in claims.CLAIMS if c.experiment not in names]
    if missing and (exps or johansson is None):
        doc += [("h", 2, "The paper's claims without an experiment in this selection"),
                ("table", claims_rows((c, claims.evaluate(c, None)) for c in missing))]
    doc.append(("p", "Verdicts: holds = every comparison the claim makes goes its way, significant at its level "
                     "(p = the largest of theirs); does not hold = one goes the other way at p < .05 (p = the "
                     "smallest of those); not significant = neither; no data = a strategy, value or cell (>= 2 "
                     "trials) it needs is not in the store."
                     + (" Robustness = the mean over values of a strategy's "
                        "mean over its best mean; its differences are tested by a bootstrap (2000 resamples of the "
                        "trials in every cell)." if exps or johansson is None else "")))
    doc += pictures or []
    if johansson is not None:
        doc += johansson_report.section(johansson)
    if rewards is not None:
        from orchestrator.report import rewards as rewards_report
        doc += rewards_report.section(rewards)
    return doc


def ablation_rows(exps: list[Experiment]) -> list[tuple[str, list[list[str]]]]:
    """The ablation's compact tables, one per condition: rows the experiments named 'ablation-*'
    (defaults first), columns the strategies, cells mean [CI] (n), starred when the CI does not
    overlap the defaults' of the same strategy. [] when the selection holds no ablation."""
    abl = [e for e in exps if e.name.startswith("ablation-")]
    if not abl:
        return []
    abl.sort(key=lambda e: (e.name != "ablation-defaults", e.name))
    base = abl[0] if abl[0].name == "ablation-defaults" else None
    strategies = strategy_order({s for e in abl for s in e.strategies})
    values = list(dict.fromkeys(v for e in abl for v in e.values))
    out = []
    for value in values:
        rows = [["reading", *[NAMES.get(s, s) for s in strategies]]]
        ref = {} if base is None else stats.cells(base.data[base.data.value == value])
        for e in abl:
            c = stats.cells(e.data[e.data.value == value])
            row = [e.name.removeprefix("ablation-")]
            for s in strategies:
                x = c.get((s, value))
                text = _mean_ci(x) if x is not None else "-"
                r = ref.get((s, value))
                if (e is not base and x is not None and r is not None and x.n > 1 and r.n > 1
                        and (x.ci_low > r.ci_high or x.ci_high < r.ci_low)):
                    text += " *"
                row.append(text)
            rows.append(row)
        out.append((str(value), rows))
    return out


# -- rendering ----------------------------------------------------------------------------
def _md_cell(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def to_markdown(doc) -> str:
    out = []
    for b in doc:
        if b[0] == "h":
            out.append("#" * b[1] + " " + b[2])
        elif b[0] == "p":
            out.append(b[1])
        elif b[0] == "table":
            rows = b[1]
            out.append("| " + " | ".join(map(_md_cell, rows[0])) + " |")
            out.append("|" + "---|" * len(rows[0]))
            out += ["| " + " | ".join(map(_md_cell, r)) + " |" for r in rows[1:]]
        elif b[0] == "fig":
            out.append(f"![{b[3]}]({b[1]})\n\n*{b[3]}*")
        out.append("")
    return "\n".join(out)


_CSS = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.85em}"
        "td,th{border:1px solid #ccc;padding:3px 7px;vertical-align:top}th{background:#f2f2f2}"
        "img{max-width:100%}figcaption{font-size:0.85em;color:#555}")


def to_html(doc) -> str:
    e = html.escape
    out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'><title>gazelab report</title>",
           f"<style>{_CSS}</style></head><body>"]
    for b in doc:
        if b[0] == "h":
            out.append(f"<h{b[1]}>{e(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            out.append(f"<p>{e(b[1])}</p>")
        elif b[0] == "table":
            rows = b[1]
            out.append("<table><tr>" + "".join(f"<th>{e(str(c))}</th>" for c in rows[0]) + "</tr>")
            out += ["<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows[1:]]
            out.append("</table>")
        elif b[0] == "fig":
            data = base64.b64encode(b[2]).decode("ascii")
            out.append(f"<figure><img alt='{e(b[3])}' src='data:image/png;base64,{data}'>"
                       f"<figcaption>{e(b[3])}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out)


def write(doc, out_dir: Path) -> list[Path]:
    """report.md with its PNGs beside it, and the self-contained report.html."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for b in doc:
        if b[0] == "fig":
            (out_dir / b[1]).write_bytes(b[2])
            written.append(out_dir / b[1])
    (out_dir / "report.md").write_text(to_markdown(doc))
    (out_dir / "report.html").write_text(to_html(doc))
    return [out_dir / "report.html", out_dir / "report.md", *written]
