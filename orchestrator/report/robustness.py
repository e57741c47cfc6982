"""The report's "Robustness" section: the map of the paper's claims over the unknowns.

For each experiment of the robustness sweep (orchestrator/run/robustness.py: Sec. 4.1 and 4.2 once
per setting of the camera, the forgetting clock and the discount unit) one figure: rows the
paper's claims of that experiment (orchestrator.report.claims), columns the settings, each cell the
claim's verdict on that setting's trials alone: holds, not significant, does not hold, or cannot
be tested (claims' "no data": a strategy or cell it needs has no trials, or no best case to be
robust about). No I/O; the figures are PNG bytes for orchestrator.report.
"""
from __future__ import annotations

import json

from orchestrator.report import claims
from orchestrator.run.robustness import BASES, UNKNOWNS, parse_name, setting_key, setting_label, settings

VERDICTS = (claims.HOLDS, claims.NOT_SIGNIFICANT, claims.FAILS, claims.NO_DATA)
SHOWN = {claims.HOLDS: "holds", claims.NOT_SIGNIFICANT: "not significant", claims.FAILS: "does not hold",
         claims.NO_DATA: "cannot be tested"}


def _setting_of(exp) -> dict:
    """The unknowns' values of a report experiment, from its stored trials' configurations."""
    cfg = json.loads(exp.trials.config.iloc[0])
    return {k: cfg.get(k, UNKNOWNS[k][0]) for k in UNKNOWNS}


def others(exps) -> list:
    """The experiments among `exps` that are not the robustness sweep's."""
    return [e for e in exps if parse_name(e.name) is None]


def robustness_map(exps) -> dict[str, tuple[list[dict], list, list[list]]]:
    """base experiment -> (settings in the sweep's order, its claims, verdicts[claim][setting])
    for the robustness experiments among `exps` (report Experiments); {} if there are none."""
    found: dict[str, dict[str, object]] = {}
    for e in exps:
        parsed = parse_name(e.name)
        if parsed and parsed[0] in BASES:
            found.setdefault(parsed[0], {})[parsed[1]] = e
    order = [setting_key(s) for s in settings()]
    out = {}
    for base in BASES:
        if base not in found:
            continue
        keys = sorted(found[base], key=lambda k: order.index(k) if k in order else len(order))
        cols = [found[base][k] for k in keys]
        cl = claims.claims_for(base)
        verdicts = [[claims.evaluate(c, e.data) for e in cols] for c in cl]
        out[base] = ([_setting_of(e) for e in cols], cl, verdicts)
    return out


_COLOURS = {claims.HOLDS: "#4daf4a", claims.NOT_SIGNIFICANT: "#fee08b", claims.FAILS: "#e41a1c",
            claims.NO_DATA: "#d9d9d9"}
_MARK = {claims.HOLDS: "holds", claims.NOT_SIGNIFICANT: "n.s.", claims.FAILS: "fails", claims.NO_DATA: "n/a"}


def _short(text: str, n: int = 70) -> str:
    return text if len(text) <= n else text[:n - 3] + "..."


def map_figure(base: str, setting_list: list[dict], cl: list, verdicts: list[list]) -> bytes:
    """One experiment's map: rows its claims, columns the settings, each cell the verdict."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from orchestrator.report.figures import png as _png

    codes = [[VERDICTS.index(v.verdict) for v in row] for row in verdicts]
    fig = Figure(figsize=(2.2 + 1.15 * len(setting_list), 0.9 + 0.42 * len(cl)))
    ax = fig.subplots()
    ax.imshow(codes, cmap=ListedColormap([_COLOURS[v] for v in VERDICTS]), vmin=-0.5, vmax=len(VERDICTS) - 0.5,
              aspect="auto")
    for i, row in enumerate(verdicts):
        for j, v in enumerate(row):
            ax.text(j, i, _MARK[v.verdict], ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(setting_list)))
    ax.set_xticklabels([setting_label(s).replace(", ", "\n") for s in setting_list], fontsize=7)
    ax.set_yticks(range(len(cl)))
    ax.set_yticklabels([_short(c.text) for c in cl], fontsize=7)
    ax.set_xticks([x - 0.5 for x in range(1, len(setting_list))], minor=True)
    ax.set_yticks([y - 0.5 for y in range(1, len(cl))], minor=True)
    ax.grid(which="minor", color="white", lw=1.5)
    ax.tick_params(which="minor", length=0)
    ax.set_title(f"The paper's claims of Sec. {cl[0].section} ({base}) under each setting of the unknowns", fontsize=9)
    ax.legend(handles=[Patch(color=_COLOURS[v], label=SHOWN[v]) for v in VERDICTS], loc="upper center",
              ncol=4, fontsize=7, bbox_to_anchor=(0.5, -0.02 - 2.2 / (1 + len(cl))), frameon=False)
    return _png(fig)


def section(exps) -> list:
    """The report's 'Robustness' blocks ([] if the selection holds no robustness experiment)."""
    found = robustness_map(exps)
    if not found:
        return []
    doc: list = [("h", 2, "Robustness: the paper's claims under the numbers it leaves open"),
                 ("p", "Each experiment of Sec. 4.1 and 4.2 run once per setting of the unknowns (`gazelab sweep "
                       "robustness`, orchestrator/run/robustness.py): the camera (gazebot's acuity and odometry noise, or "
                       "the camera before their calibration, 1/0.6 = 1.67 times them, with an observation model "
                       "learnt for that camera; docs/choices.md, 'The camera's noise, calibrated'), the forgetting clock (timer: "
                       "unseen since last seen; frames: unseen since the first frame the landmark was absent from) and "
                       "the discount's time unit (Eq. 1's gamma^k per second, or per decision with its own Q-table); "
                       "docs/choices.md, 'Switches'. Each cell is the claim's verdict on that setting's trials alone: "
                       "holds, not significant, does not hold, or cannot be tested (a strategy or cell it needs has no "
                       "data, or a strategy places nothing at any value).")]
    for base, (setting_list, cl, verdicts) in found.items():
        doc.append(("h", 3, f"{base} (Sec. {cl[0].section})"))
        doc.append(("fig", f"fig-robustness-{base}.png", map_figure(base, setting_list, cl, verdicts),
                    f"{base}: each of the paper's claims (rows) under each setting of the unknowns (columns)."))
        rows = [["claim"] + [setting_label(s) for s in setting_list]]
        for c, row in zip(cl, verdicts):
            rows.append([_short(c.text, 90)] + [SHOWN[v.verdict] + (f" (p={claims.fmt_p(v.p)})" if v.p is not None else "")
                                                for v in row])
        doc.append(("table", rows))
        counts = {s: sum(1 for row in verdicts if row[j].verdict == claims.HOLDS) for j, s in enumerate(map(setting_key, setting_list))}
        doc.append(("p", "Claims that hold per setting: " + "; ".join(
            f"{setting_label(s)} {counts[setting_key(s)]} of {len(cl)}" for s in setting_list) + "."))
    return doc
