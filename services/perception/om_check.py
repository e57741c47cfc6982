"""How well the observation model's bins describe perception's real error (Sec. 3.4.1).

Owns one check, `coverage`: fresh observations made the way perception makes them at run time
(exact detections from `robots.camera.project`, the noisy `triangulation.triangulate`), at
fixations and image positions drawn at random (not the learning grid of `learn.learning_grid`),
each scored by its bin's Gaussian: the squared Mahalanobis distance d2 of the offset
omega - true_xy from the bin's mean under its covariance. Were every bin's fit exact, d2 would be
chi-square with 2 degrees of freedom: 68.3% of offsets inside the 68.3% ellipse (d2 <= 2.296),
95% inside the 95% ellipse (d2 <= 5.991), mean d2 = 2. A bin pools geometries whose errors
differ, so its Gaussian is a mixture's moment fit: too wide in the core and too narrow in the
tails shows as more than 68.3% inside the inner ellipse and fewer than 95% inside the outer one.
docs/results.md, "Calibration".
"""
from __future__ import annotations

import numpy as np

from robots.camera import camera_axes, camera_config, look_at, project
from robots.description import Robot
from services.perception.learn import FOV_FILL, FIXATION_MARGIN
from services.perception.observation_model import ObservationModel
from services.perception.observation_model import geometry as om_geometry
from services.perception.triangulation import PerceptionParams, triangulate

D2_68, D2_95 = 2.2957, 5.9915        # chi-square (2 dof) quantiles 0.6827, 0.95


def coverage(robot: Robot, om: ObservationModel, params: PerceptionParams | None = None,
             n_fixations: int = 2000, per_fixation: int = 20, seed: int = 0) -> dict:
    """The check of the module docstring: {"n", "inside_68", "inside_95", "mean_d2",
    "bins_inside_95" (5th, 50th, 95th percentiles of the per-bin share inside the 95% ellipse, over
    bins with >= 100 offsets), "median_error_m"}; one frame (one odometry error) per fixation."""
    params = PerceptionParams.of(robot) if params is None else params     # the robot's own camera and head
    rng = np.random.default_rng(seed)
    head, width, height, fov = camera_config(robot, None)
    z = robot.landmark_height("object")
    (x0, x1), (y0, y1) = robot.table.x, robot.table.y
    m = FIXATION_MARGIN
    fix = np.stack([rng.uniform(x0 + m, x1 - m, n_fixations), rng.uniform(y0 + m, y1 - m, n_fixations),
                    np.full(n_fixations, z)], axis=-1)
    pan, tilt = look_at(head, fix)
    ok = ((pan >= robot.head.pan_limits[0]) & (pan <= robot.head.pan_limits[1])
          & (tilt >= robot.head.tilt_limits[0]) & (tilt <= robot.head.tilt_limits[1]))
    fix, pan, tilt = fix[ok], pan[ok], tilt[ok]
    G, K = len(fix), int(per_fixation)
    h = np.tan(np.radians(rng.uniform(-1, 1, (G, K)) * fov[0] / 2 * FOV_FILL))
    v = np.tan(np.radians(rng.uniform(-1, 1, (G, K)) * fov[1] / 2 * FOV_FILL))
    f, r, d = (q[:, None, :] for q in camera_axes(pan, tilt))
    ray = f - h[..., None] * r - v[..., None] * d
    t = (z - head[2]) / ray[..., 2]
    obj = head + t[..., None] * ray                                                 # (G, K, 3)
    uv, visible = project(head, pan, tilt, obj, width, height, fov)
    valid = visible & (t > 0) & (obj[..., 0] >= x0) & (obj[..., 0] <= x1) & (obj[..., 1] >= y0) & (obj[..., 1] <= y1)
    g_idx, k_idx = np.nonzero(valid)
    xyz, good = triangulate(head, pan, tilt, g_idx, uv[g_idx, k_idx], np.full(len(g_idx), z),
                            np.full(len(g_idx), np.nan), params, rng, width, height, fov)
    geom = om_geometry(head, fix[g_idx][good], xyz[good])
    off = xyz[good, :2] - obj[g_idx, k_idx][good, :2]
    bins = om.bins(geom)
    mean, cov = om.density(bins, params.noise_factor)
    e = off - mean
    d2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov), e)
    ub, inv, cnt = np.unique(bins, return_inverse=True, return_counts=True)
    per_bin = np.bincount(inv, weights=(d2 <= D2_95).astype(float)) / cnt
    big = cnt >= 100
    return {"n": int(len(d2)), "inside_68": float(np.mean(d2 <= D2_68)), "inside_95": float(np.mean(d2 <= D2_95)),
            "mean_d2": float(d2.mean()),
            "bins_inside_95": [float(q) for q in np.quantile(per_bin[big], [0.05, 0.5, 0.95])] if big.any() else None,
            "median_error_m": float(np.median(np.linalg.norm(off, axis=1)))}


def main() -> None:
    import argparse
    import json

    from robots.description import robot_named
    from services.perception.observation_model import default_model

    ap = argparse.ArgumentParser(description="The shipped OM's bins against fresh observations (module docstring).")
    ap.add_argument("--noise", type=float, default=1.0, help="the noise factor (Sec. 4.2)")
    ap.add_argument("--fixations", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    out = coverage(robot_named(""), default_model(), PerceptionParams.of(robot_named(""), noise_factor=a.noise), a.fixations, seed=a.seed)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
