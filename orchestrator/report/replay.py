"""Pictures of a stored trial (`gazelab replay`), as the paper's Fig. 1(c-f) draws one: the table from
above with each landmark's particle cloud, its 2-sigma ellipse and its true position (faint), the
field of view of the last fixation and the next one chosen (x), each arm's hand and its current
action; beside it the candidates' scores the gaze logged for its choice (each arm's best, Eq. 3, 5
or 7 by strategy), and below a time line of the fixations and the arms' actions.

`load` reads a trial from the store (its config, event log and snapshots); `draw` makes one
picture of a Scene (orchestrator/report/scene.py) and returns, with the figure, what it drew
where (`Drawn`: the coordinates given to matplotlib, in table x, y), which the tests compare with
the log; `write` makes a PNG of one moment or a GIF / MP4 of a span, one picture per fixation
(GIF through Pillow, MP4 through OpenCV's VideoWriter, MPEG-4 part 2).
"""
from __future__ import annotations

import io
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.report.figures import COLOURS
from orchestrator.report.scene import Scene, Timeline, ellipse, footprint
from orchestrator.results import snapshots as snap
from orchestrator.results.store import StoreError, reading, trial_events, trial_snapshots

FORMATS = (".png", ".gif", ".mp4")
SIGMA = 2.0                          # the ellipse: 2 sigma of the cloud's covariance
SCORE = {"unc": "uncertainty reduction (Eq. 3)", "ru": "expected value (Eq. 5)", "rug": "gain (Eq. 7)",
         "oracle": "gain (Eq. 7, true positions)"}
ACTION_COLOURS = {"moveToObject": "tab:blue", "moveToContainer": "tab:green", "moveToTable": "0.6",
                  "graspObject": "tab:orange", "releaseObject": "tab:purple", "noAction": "0.9",
                  "moveToBar": "tab:blue", "moveToTarget": "tab:green", "graspBar": "tab:orange",
                  "releaseBar": "tab:purple"}
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#ff7f0e",
           "#7f7f7f")
FPS = 4                              # pictures a second of a video (one per fixation)
WINDOW = 60.0                        # s of the time line a picture shows, around its moment


class ReplayError(StoreError):
    """The trial or the moment asked for cannot be drawn; one line, exit 2."""


@dataclass
class Trial:
    trial_id: str
    config: dict
    summary: dict
    events: list[dict]
    snapshots: list[tuple[float, list[dict]]]
    robot: object
    timeline: Timeline

    @property
    def end(self) -> float:
        return float(self.summary.get("sim_time_s") or self.timeline.end_t)


@dataclass
class Drawn:
    """What one picture drew, in table coordinates (x, y), m."""
    t: float
    fixation: tuple[float, float] | None = None          # the last fixation's target
    chosen: tuple[float, float] | None = None            # the X: the next fixation's target
    hands: dict[str, tuple[float, float]] = field(default_factory=dict)
    means: dict[str, tuple[float, float]] = field(default_factory=dict)
    particles: dict[str, np.ndarray] = field(default_factory=dict)
    truth: dict[str, tuple[float, float]] = field(default_factory=dict)
    bars: dict[str, tuple[str, float]] = field(default_factory=dict)   # arm -> (landmark, score)


def load(con, trial_id: str) -> Trial:
    """A stored trial with what its replay needs; ReplayError if it is not there or has no log."""
    from robots.description import robot_named
    from robots.tasks.registry import task_named

    row = con.execute("SELECT config, summary FROM trials WHERE trial_id=?", (trial_id,)).fetchone()
    if row is None:
        raise ReplayError(f"no trial {trial_id!r} in the store; `gazelab results list` lists the stored trials")
    config, summary = json.loads(row[0]), json.loads(row[1] or "{}")
    with reading(getattr(con, "path", "the store")):
        events = trial_events(con, trial_id)
        rows = trial_snapshots(con, trial_id)
    if not any(e["kind"] == "fixation" for e in events):
        raise ReplayError(f"trial {trial_id} has no fixation in its event log ({summary.get('status')}: "
                          f"{summary.get('error') or 'nothing logged'}); there is nothing to draw")
    robot = robot_named(config.get("robot", ""))
    task = task_named(config.get("task"))
    shots = [(t, snap.decode(blob)) for _, t, blob in rows]
    # a task whose objects appear (no fixed landmarks, Sec. 1.2) is played with the description's containers
    return Trial(trial_id, config, summary, events, shots, robot,
                 Timeline(events, shots, robot, task.arms, containers=not task.landmarks))


def _colours(trial: Trial) -> dict[str, str]:
    """A colour per landmark, in the order they first appear (spawned, seen, in a cloud)."""
    order: list[str] = []
    for e in trial.events:
        d = e["data"]
        for lid in ([d.get("landmark")] if e["kind"] in ("spawned", "fixation") else []) + list(d.get("seen", []) if e["kind"] == "fixation" else []):
            if lid and lid not in order:
                order.append(lid)
    for _, lms in trial.snapshots:
        for lm in lms:
            if lm["id"] not in order:
                order.append(lm["id"])
    return {lid: PALETTE[i % len(PALETTE)] for i, lid in enumerate(order)}


def _short(lid: str | None) -> str:
    if lid is None:
        return "-"
    return lid.replace("container-", "c-").replace("obj-", "o")


def draw(trial: Trial, scene: Scene, size=(11.0, 8.0), dpi=100):
    """One picture of `scene`: (matplotlib Figure, Drawn). Its time line shows WINDOW s around it."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse, Polygon, Rectangle

    colours = _colours(trial)
    cfg, robot = trial.config, trial.robot
    drawn = Drawn(scene.t)
    fig = Figure(figsize=size, dpi=dpi)
    gs = fig.add_gridspec(2, 2, height_ratios=(3.2, 1.0), width_ratios=(3.0, 1.2), hspace=0.28, wspace=0.22,
                          left=0.06, right=0.98, top=0.88, bottom=0.07)
    ax = fig.add_subplot(gs[0, 0])
    bars = fig.add_subplot(gs[0, 1])
    line = fig.add_subplot(gs[1, :])
    fig.suptitle(f"trial {trial.trial_id}: {cfg.get('task')}, strategy {cfg.get('strategy')}, seed {cfg.get('seed')}, "
                 f"threshold {cfg.get('threshold_cm'):g} cm, noise {cfg.get('noise'):g}, "
                 f"FoV {'x'.join(f'{v:g}' for v in cfg.get('fov', []))}  -  t = {scene.t:.2f} s", fontsize=10)

    # the table from above: the robot at the bottom, its left (+y) on the left of the picture
    tb = robot.table
    table = Rectangle((tb.y[0], tb.x[0]), tb.y[1] - tb.y[0], tb.x[1] - tb.x[0], fc="0.95", ec="0.7", zorder=0)
    ax.add_patch(table)
    sx, sy = robot.containers.size[:2]
    if trial.timeline.containers:
        for xy in (robot.containers.left, robot.containers.right):
            ax.add_patch(Rectangle((xy[1] - sy / 2, xy[0] - sx / 2), sy, sx, fc="none", ec="0.55", lw=1.0, zorder=1))
    ax.plot([robot.head.position[1]], [robot.head.position[0]], marker="^", ms=10, color="0.3", zorder=3)
    for lid, (x, y) in scene.truth.items():
        ax.plot([y], [x], marker="o", ms=9, mfc="none", mec=colours.get(lid, "0.5"), alpha=0.35, mew=1.5, zorder=2)
        drawn.truth[lid] = (x, y)
    for lm in scene.clouds:
        c = colours.get(lm["id"], "0.4")
        p = lm["particles"]
        ax.scatter(p[:, 1], p[:, 0], s=4, color=c, alpha=0.55, lw=0, zorder=3)
        # the ellipse in the picture's axes (y, x): the covariance with its axes swapped
        cov = np.asarray(lm["cov"])[::-1, ::-1]
        w, h, ang = ellipse(cov, SIGMA)
        mx, my = float(lm["mean"][0]), float(lm["mean"][1])
        ax.add_patch(Ellipse((my, mx), w, h, angle=ang, fc=c, alpha=0.15, ec=c, lw=1.2, zorder=3))
        ax.plot([my], [mx], marker="+", ms=7, color=c, zorder=4)
        ax.annotate(_short(lm["id"]), (my, mx), xytext=(4, 4), textcoords="offset points", fontsize=7, color=c)
        drawn.means[lm["id"]] = (mx, my)
        drawn.particles[lm["id"]] = p
    if scene.fixation is not None:
        fx = scene.fixation["data"]["target"]
        poly = footprint(robot, fx, cfg.get("fov", robot.camera.fov))
        view = Polygon(poly[:, ::-1], closed=True, fc="#fff3b0", alpha=0.6, ec="0.25", ls="--", lw=1.0, zorder=1)
        ax.add_patch(view)
        view.set_clip_path(table)              # the part of the table in view
        ax.plot([fx[1]], [fx[0]], marker="o", ms=4, color="0.25", zorder=5)
        drawn.fixation = (float(fx[0]), float(fx[1]))
    if scene.chosen is not None:
        cx = scene.chosen["data"]["target"]
        ax.plot([cx[1]], [cx[0]], marker="x", ms=13, color="k", mew=2.5, zorder=6)
        drawn.chosen = (float(cx[0]), float(cx[1]))
    arm_colour = {"left": "tab:cyan", "right": "tab:pink"}
    for name, s in scene.arms.items():
        hx, hy = s.hand
        ax.plot([hy], [hx], marker="o", ms=12, color=arm_colour.get(name, "0.5"), mec="k", zorder=7)
        ax.annotate(name[0].upper(), (hy, hx), ha="center", va="center", fontsize=7, zorder=8)
        if s.target is not None and (s.left(scene.t) or 0) > 0:
            ax.plot([hy, s.target[1]], [hx, s.target[0]], color=arm_colour.get(name, "0.5"), ls=":", lw=1.2, zorder=6)
        drawn.hands[name] = (hx, hy)
    ys = [tb.y[0] - 0.03, tb.y[1] + 0.03]
    ax.set_xlim(ys[1], ys[0])                  # +y (the robot's left) on the left
    ax.set_ylim(min(-0.02, tb.x[0] - 0.05), tb.x[1] + 0.03)
    ax.set_aspect("equal")
    ax.set_xlabel("y (m), the robot's left to the left")
    ax.set_ylabel("x (m), away from the robot")
    status = []
    for name, s in scene.arms.items():
        if s.action is None:
            status.append(f"{name}: -")
        else:
            left = s.left(scene.t)
            status.append(f"{name}: {s.action}{' ' + _short(s.landmark) if s.landmark else ''}"
                          + (f" ({left:.1f} s left)" if left else " (ended, waits)")
                          + (f", holds {_short(s.held)}" if s.held else ""))
    ax.set_title("; ".join(status), fontsize=8)
    cloud_note = ("clouds: none stored for this trial" if not trial.snapshots else
                  f"clouds after the look at {scene.clouds_t:.2f} s" if scene.clouds_t is not None else "clouds: none yet")
    fix = scene.fixation["data"] if scene.fixation else None
    ax.text(0.01, 0.99, f"{cloud_note}: 2-sigma ellipses, + mean; o true position (faint)\n"
                        + (f"shaded: the table in view at the look at {scene.fixation['t']:.2f} s"
                           + (f" ({_short(fix['landmark'])})" if fix and fix["landmark"] else "")
                           + "; x: the next fixation chosen" if scene.fixation else ""),
            transform=ax.transAxes, fontsize=7, color="0.25", va="top")

    # the candidates' scores the gaze logged for this choice
    strategy = cfg.get("strategy")
    d = scene.decision
    if d is not None and d.get("arms"):
        names, vals, cols, edges = [], [], [], []
        for arm in ("left", "right"):
            cand = d["arms"].get(arm)
            if cand is None:
                continue
            names.append(f"{arm}\n{_short(cand['landmark'])}")
            vals.append(float(cand["score"]))
            cols.append(colours.get(cand["landmark"], "0.5"))
            edges.append(2.5 if d.get("allocated") == arm else 0.5)
            drawn.bars[arm] = (cand["landmark"], float(cand["score"]))
        bars.bar(range(len(vals)), vals, color=cols, edgecolor="k", linewidth=edges)
        bars.set_xticks(range(len(vals)), names, fontsize=8)
        bars.axhline(0, color="0.5", lw=0.8)
        bars.set_title(f"{SCORE.get(strategy, 'score')} of each arm's\nbest candidate (thick edge: the arm the "
                       f"gaze went to{', a search' if d.get('search') else ''})", fontsize=8)
    else:
        bars.set_axis_off()
        bars.text(0.5, 0.5, f"{strategy}: weighs no candidates\n(no decision logged)", ha="center", va="center",
                  fontsize=9, transform=bars.transAxes)

    # the time line: fixations (coloured by the landmark looked at) and each arm's actions
    lo, hi = max(0.0, scene.t - WINDOW / 2), min(trial.end, scene.t + WINDOW / 2)
    rows = ["gaze", *scene.arms]
    fixes = trial.timeline.fixations
    for k, f in enumerate(fixes):
        t1 = fixes[k + 1]["t"] if k + 1 < len(fixes) else trial.end
        if t1 < lo or f["t"] > hi:
            continue
        lid = fixes[k + 1]["data"]["landmark"] if k + 1 < len(fixes) else None
        line.barh(0, max(t1 - f["t"], 1e-3), left=f["t"], height=0.6, color=colours.get(lid, "0.85"),
                  edgecolor="white", linewidth=0.3)
        if lid and lo <= f["t"] and t1 <= hi:
            line.text((f["t"] + t1) / 2, 0, _short(lid), ha="center", va="center", fontsize=6, color="white")
    for e in trial.events:
        if e["t"] > hi or e["t"] + (e["data"].get("duration") or 0.0) < lo:
            continue
        if e["kind"] == "action" and e["source"] in scene.arms:
            r = rows.index(e["source"])
            line.barh(r, max(e["data"]["duration"], 1e-3), left=e["t"], height=0.6,
                      color=ACTION_COLOURS.get(e["data"]["action"], "0.5"), edgecolor="white", linewidth=0.3)
        elif e["kind"] == "outcome" and e["source"] in scene.arms and e["data"]["outcome"] == "failure":
            line.plot([e["t"]], [rows.index(e["source"])], marker="x", color="red", ms=5)
        elif e["kind"] == "placed":
            line.plot([e["t"]], [-0.55], marker="v", color="k", ms=4)
    line.axvline(scene.t, color="k", lw=1.2)
    line.set_yticks(range(len(rows)), rows, fontsize=8)
    line.set_ylim(len(rows) - 0.4, -0.9)
    line.set_xlim(lo, hi)
    line.set_xlabel("sim time (s): gaze coloured by the landmark looked at; arms by action "
                    "(blue reach, orange grasp, green to container, purple release, grey to table); x failed, v placed",
                    fontsize=7.5)
    return fig, drawn


def rgb(fig) -> np.ndarray:
    """The figure as an H x W x 3 uint8 array (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def png(fig) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def default_at(trial: Trial) -> float:
    """A picture's default moment: the last fixation that ended at or before the middle of the trial."""
    ts = trial.timeline.frame_times(0.0, trial.end / 2) or trial.timeline.frame_times()
    return ts[-1]


def check_time(trial: Trial, t: float, what: str):
    if not (0.0 <= t <= trial.end):
        raise ReplayError(f"{what} {t:g} is outside the trial's sim time [0, {trial.end:g}] s")


def write(trial: Trial, out: Path, at: float | None = None, span: tuple[float, float] | None = None,
          progress: bool = True) -> dict:
    """Write a PNG of one moment (`at`) or a GIF / MP4 of a span (one picture per fixation within it).
    Returns what was written: {path, frames, times}."""
    ext = out.suffix.lower()
    if ext == ".png":
        t = default_at(trial) if at is None else at
        fig, drawn = draw(trial, trial.timeline.at(t))
        out.write_bytes(png(fig))
        return {"path": str(out), "frames": 1, "times": [t], "drawn": drawn}
    lo, hi = span if span is not None else (0.0, trial.end)
    times = trial.timeline.frame_times(lo, hi)
    if not times:
        raise ReplayError(f"no fixation ended within [{lo:g}, {hi:g}] s; widen --from/--to")
    frames = []
    for i, t in enumerate(times):
        fig, _ = draw(trial, trial.timeline.at(t), size=(11.0, 8.0), dpi=80)
        frames.append(rgb(fig))
        if progress:
            print(f"\rgazelab replay: picture {i + 1}/{len(times)} (t = {t:.1f} s)", end="", file=sys.stderr)
    if progress:
        print(file=sys.stderr)
    if ext == ".gif":
        from PIL import Image
        imgs = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT) for f in frames]
        imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=int(1000 / FPS), loop=0, optimize=True)
    else:
        import cv2
        h, w = frames[0].shape[:2]
        vw = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
        if not vw.isOpened():
            raise ReplayError(f"--out {out}: OpenCV cannot write MP4 here (no FFmpeg backend); write a .gif instead")
        for f in frames:
            vw.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        vw.release()
    return {"path": str(out), "frames": len(frames), "times": times}
