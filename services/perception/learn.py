"""Offline learning of the observation model (Sec. 3.4.1): grid, triangulate, bin, fit.

Owns the OM's data-generation procedure: the fixation point moves over a grid on the table
and, for each fixation, an object is put at every node of a grid of image angles (the FoV)
that lands on the table; exact detections come from `robots.camera.project` and go through
the same noisy triangulation as perception at run time (`triangulation.triangulate`), and the
offsets omega - true_xy, keyed by their OM coordinates, are fitted by `observation_model.fit`.
In range_mode "belief" the range is the fixation point's distance radius_g, the paper's
"triangulating, using the distance at which the fixation point is located".
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from robots.camera import camera_axes, camera_config, look_at, project
from robots.description import Robot, load_robot
from services.perception.observation_model import DEFAULT_EDGES, ObservationModel, fit
from services.perception.observation_model import geometry as om_geometry, shipped_path
from services.perception.triangulation import PerceptionParams, triangulate

OM_VERSION = 1
FIXATION_STEP = 0.05        # m, spacing of the fixation grid over the table
FIXATION_MARGIN = 0.05      # m, the fixation grid keeps this far inside the table edge
ANGLE_GRID = (13, 9)        # object positions per fixation: horizontal x vertical image angles
FOV_FILL = 0.95             # the angle grid spans this fraction of the half-FoV


def learning_grid(robot: Robot, fov: tuple[float, float] | None = None):
    """(fixations (G, 3), objects (G, K, 3), on_table (G, K)) of the learning procedure.

    Fixations sit at object-centre height over the table; objects at the nodes of a
    ANGLE_GRID of image angles around each fixation, on the table plane at object height."""
    head, width, height, fov = camera_config(robot, fov)
    z = robot.landmark_height("object")
    (x0, x1), (y0, y1) = robot.table.x, robot.table.y
    m = FIXATION_MARGIN
    xs = np.arange(x0 + m, x1 - m + 1e-9, FIXATION_STEP)
    ys = np.arange(y0 + m, y1 - m + 1e-9, FIXATION_STEP)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    fix = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=-1)            # (G, 3)
    pan, tilt = look_at(head, fix)
    keep = ((pan >= robot.head.pan_limits[0]) & (pan <= robot.head.pan_limits[1])
            & (tilt >= robot.head.tilt_limits[0]) & (tilt <= robot.head.tilt_limits[1]))
    fix, pan, tilt = fix[keep], pan[keep], tilt[keep]
    h = np.radians(np.linspace(-1, 1, ANGLE_GRID[0]) * fov[0] / 2 * FOV_FILL)
    v = np.radians(np.linspace(-1, 1, ANGLE_GRID[1]) * fov[1] / 2 * FOV_FILL)
    H, V = np.meshgrid(h, v, indexing="ij")
    a, b = np.tan(H).ravel(), np.tan(V).ravel()                                     # (K,)
    f, r, d = (q[:, None, :] for q in camera_axes(pan, tilt))                       # (G, 1, 3)
    ray = f - a[None, :, None] * r - b[None, :, None] * d                           # left/up positive
    t = (z - head[2]) / ray[..., 2]
    obj = head + t[..., None] * ray                                                 # (G, K, 3)
    on_table = ((t > 0) & (obj[..., 0] >= x0) & (obj[..., 0] <= x1)
                & (obj[..., 1] >= y0) & (obj[..., 1] <= y1))
    return fix, obj, on_table


def learn_om(robot: Robot, params: PerceptionParams | None = None, samples_per_point: int = 100,
             seed: int = 0, progress: Callable[[int, int], None] | None = None,
             fov: tuple[float, float] | None = None, edges: dict[str, np.ndarray] | None = None,
             chunk: int = 8) -> ObservationModel:
    """Learn the OM (Sec. 3.4.1) with `params`' noise and range mode; deterministic in seed.

    Each (fixation, repeat) is one frame: one odometry error shared by the frame's objects.
    params None: the robot's own triangulation (`PerceptionParams.of`). progress(done, total) is
    called after each chunk of fixations."""
    t0 = time.perf_counter()
    params = PerceptionParams.of(robot) if params is None else params
    rng = np.random.default_rng(seed)
    head, width, height, fov = camera_config(robot, fov)
    fix, obj, on_table = learning_grid(robot, fov)
    pan, tilt = look_at(head, fix)
    uv, visible = project(head, pan, tilt, obj, width, height, fov)                # exact detections
    valid = on_table & visible
    radius_g = np.linalg.norm(fix - head, axis=-1)                                  # (G,)
    z = robot.landmark_height("object")
    G, S = len(fix), int(samples_per_point)
    geoms, offs = [], []
    for c0 in range(0, G, chunk):
        gi = np.arange(c0, min(c0 + chunk, G))
        fg, kg = np.nonzero(valid[gi])                  # detections of this chunk's fixations
        fg = gi[fg]
        M = len(fg)
        frame_pan = np.repeat(pan[gi], S)               # frames = (fixation, repeat)
        frame_tilt = np.repeat(tilt[gi], S)
        local = np.searchsorted(gi, fg)
        frame = (local[None, :] * S + np.arange(S)[:, None]).ravel()  # (S*M,) repeat-major
        det_uv = np.tile(uv[fg, kg], (S, 1))
        truth = np.tile(obj[fg, kg], (S, 1))
        rg = (np.tile(radius_g[fg], S) if params.range_mode == "belief" else np.full(S * M, np.nan))
        xyz, ok = triangulate(head, frame_pan, frame_tilt, frame, det_uv, np.full(S * M, z), rg,
                              params, rng, width, height, fov)
        fixs = np.tile(fix[fg], (S, 1))
        geoms.append(om_geometry(head, fixs[ok], xyz[ok]))
        offs.append(xyz[ok, :2] - truth[ok, :2])
        if progress is not None:
            progress(int(gi[-1]) + 1, G)
    geometry = np.concatenate(geoms)
    offsets = np.concatenate(offs)
    meta = {
        "version": OM_VERSION,
        "made_by": "services.perception.learn.learn_om",
        "grid": {"fixation_step_m": FIXATION_STEP, "fixation_margin_m": FIXATION_MARGIN,
                 "n_fixations": int(G), "angle_grid": list(ANGLE_GRID), "fov_fill": FOV_FILL,
                 "fov": list(fov), "n_object_positions": int(valid.sum())},
        "samples_per_point": S, "seed": int(seed),
        "robot": {"name": robot.name, "version": robot.version}, "robot_sha256": robot.sha256,
        "range_mode": params.range_mode, "params": params.as_dict(),
    }
    om = fit(geometry, offsets, edges or DEFAULT_EDGES, meta)
    om.meta["learn_seconds"] = round(time.perf_counter() - t0, 2)
    return om


def main() -> None:
    """Regenerate the shipped OMs (both range modes) with the defaults."""
    for mode in ("support_plane", "belief"):
        robot = load_robot()
        om = learn_om(robot, PerceptionParams.of(robot, range_mode=mode))
        path = shipped_path(mode)
        path.parent.mkdir(parents=True, exist_ok=True)
        om.save(path)
        print(f"wrote {path}: {om.meta['n_samples']} samples, {om.meta['n_filled']} filled bins, "
              f"{om.meta['learn_seconds']} s")


if __name__ == "__main__":
    main()
