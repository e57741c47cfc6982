"""Noisy monocular triangulation of detected landmarks (Sec. 3.4.1, "visual analysis").

Owns perception as a pure function: detections (exact pixel centroids from the simulator's
detector, Sec. 2.1) plus the head's reported odometry -> observations omega on the table plane.

Noise model (the paper's two sources, Sec. 3.4.1):
* odometry: one error per frame on the reported head angles, pan and tilt each
  ~ N(0, odometry_sd_deg * noise_factor);
* acuity: per detection an angular error on its pixel ray, two orthogonal angles each
  ~ N(0, acuity_sd_deg(eccentricity)), flat in the centre of view (0-10 deg) and growing
  smoothly towards the periphery.
Range along the noisy ray: "support_plane" (default) intersects the plane of the landmark's
believed height (it rests on the table); "belief" uses the eye-to-belief-mean distance, the
paper's "estimated using the current knowledge about the landmark's location" (a new
landmark falls back to the support plane).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable

import numpy as np

from robots.camera import camera_config, eccentricity_deg, pixel_rays
from robots.description import Robot
from services.perception.observation_model import geometry as om_geometry

RANGE_MODES = ("support_plane", "belief")


@dataclass(frozen=True)
class PerceptionParams:
    """Noise of the triangulation (degrees); noise_factor scales every sd (Sec. 4.2). The sds are
    the robot description's [perception] (`of`); the defaults here are gazebot's, for tests."""
    odometry_sd_deg: float = 0.2
    acuity_sd_deg: float = 0.15
    acuity_knee_deg: float = 10.0
    noise_factor: float = 1.0
    range_mode: str = "support_plane"

    def __post_init__(self):
        if self.range_mode not in RANGE_MODES:
            raise ValueError(f"range_mode must be one of {RANGE_MODES}, got {self.range_mode!r}")
        for name in ("odometry_sd_deg", "acuity_sd_deg", "noise_factor"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.acuity_knee_deg <= 0:
            raise ValueError(f"acuity_knee_deg must be > 0, got {self.acuity_knee_deg}")

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def of(cls, robot: Robot, noise_factor: float = 1.0, range_mode: str = "support_plane") -> "PerceptionParams":
        """The triangulation of this robot's camera and head (robots/*.toml, [perception])."""
        p = robot.perception
        return cls(odometry_sd_deg=p.odometry_sd_deg, acuity_sd_deg=p.acuity_sd_deg,
                   acuity_knee_deg=p.acuity_knee_deg, noise_factor=noise_factor, range_mode=range_mode)


@dataclass(frozen=True, eq=False)
class Observation:
    """One landmark's observation: omega = estimated (x, y) on the table, m; geometry = the
    OM coordinates (theta_g, phi_g, theta_o, phi_o, radius_o) from the fixation point and the
    estimated 3D location; new = the landmark had no belief."""
    landmark: str
    kind: str
    omega: np.ndarray
    geometry: np.ndarray
    new: bool


def acuity_sd_deg(ecc_deg, params: PerceptionParams) -> np.ndarray:
    """Angular sd (deg) of a detection's ray at eccentricity ecc_deg:
    acuity_sd * sqrt(1 + (ecc / knee)^4) * noise_factor (x1.08 at 5 deg, x1.41 at 10, x4.1 at 20)."""
    e = np.asarray(ecc_deg, float) / params.acuity_knee_deg
    return params.acuity_sd_deg * np.sqrt(1.0 + e ** 4) * params.noise_factor


def triangulate(head_pos, pan_deg, tilt_deg, frame, uv, plane_z, range_m, params: PerceptionParams,
                rng: np.random.Generator, width: int, height: int,
                fov: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The batch core of `perceive`: M detections in F frames -> (xyz (M, 3), ok (M,)).

    pan_deg, tilt_deg (F,) reported head angles; frame (M,) each detection's frame; uv (M, 2)
    pixel centroids; plane_z (M,) support-plane height; range_m (M,) eye-to-landmark range,
    nan = use the support plane. Draws rng.standard_normal((F, 2)) (odometry) then
    rng.standard_normal((M, 2)) (acuity). ok is False where the ray misses the plane."""
    pan = np.asarray(pan_deg, float).reshape(-1)
    tilt = np.asarray(tilt_deg, float).reshape(-1)
    frame = np.asarray(frame, int)
    uv = np.asarray(uv, float).reshape(-1, 2)
    f = params.noise_factor
    odo = rng.standard_normal((len(pan), 2)) * (params.odometry_sd_deg * f)        # (F, 2)
    jit = rng.standard_normal((len(uv), 2))                                         # (M, 2)
    ray = pixel_rays(head_pos, (pan + odo[:, 0])[frame], (tilt + odo[:, 1])[frame],
                     uv[:, None, :], width, height, fov)[:, 0, :]                   # (M, 3)
    # two orthogonal angular errors about the ray: e1 horizontal, e2 = ray x e1
    sd = np.radians(acuity_sd_deg(eccentricity_deg(uv, width, height, fov), params))
    e1 = np.cross(np.array([0.0, 0.0, 1.0]), ray)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(ray, e1)
    ang = jit * sd[:, None]
    ray = ray + np.tan(ang[:, :1]) * e1 + np.tan(ang[:, 1:]) * e2
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    head = np.asarray(head_pos, float)
    rng_m = np.asarray(range_m, float).reshape(-1)
    plane = np.isnan(rng_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = (np.asarray(plane_z, float) - head[2]) / ray[:, 2]
    t = np.where(plane, t_plane, rng_m)
    ok = np.isfinite(t) & (t > 0)
    xyz = head + np.where(ok, t, np.nan)[:, None] * ray
    return xyz, ok


def perceive(robot: Robot, params: PerceptionParams, pan_deg: float, tilt_deg: float, fixation_xyz,
             detections: Iterable[tuple[str, str, float, float]], belief_means: dict[str, tuple[float, float]],
             rng: np.random.Generator, fov: tuple[float, float] | None = None,
             known: set[str] | None = None) -> list[Observation]:
    """Observations of one camera frame (Sec. 3.4.1).

    detections: (landmark_id, kind, u, v) exact pixel centroids; pan/tilt: the head's reported
    odometry (deg); fixation_xyz: the commanded fixation point (for the OM coordinates);
    belief_means: landmark_id -> current belief mean (x, y) (read by range_mode "belief" only);
    known: the landmarks observed before (default: those with a belief), the others are new; fov
    defaults to the robot's. A detection whose noisy ray misses its support plane is dropped."""
    dets = list(detections)
    head, width, height, fov = camera_config(robot, fov)
    if not dets:
        rng.standard_normal((1, 2))            # keep the stream aligned: one odometry draw per frame
        return []
    ids = [d[0] for d in dets]
    kinds = [d[1] for d in dets]
    uv = np.array([[d[2], d[3]] for d in dets], float)
    plane_z = np.array([robot.landmark_height(k) for k in kinds])
    range_m = np.full(len(dets), np.nan)
    if params.range_mode == "belief":
        for i, (lid, z) in enumerate(zip(ids, plane_z)):
            if lid in belief_means:
                x, y = belief_means[lid]
                range_m[i] = np.linalg.norm(np.array([x, y, z]) - head)
    xyz, ok = triangulate(head, [pan_deg], [tilt_deg], np.zeros(len(dets), int), uv, plane_z, range_m,
                          params, rng, width, height, fov)
    g = om_geometry(head, np.asarray(fixation_xyz, float), xyz)
    known = belief_means.keys() if known is None else known
    return [Observation(lid, kind, xyz[i, :2].copy(), g[i].copy(), lid not in known)
            for i, (lid, kind) in enumerate(zip(ids, kinds)) if ok[i]]
