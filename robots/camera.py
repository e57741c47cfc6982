"""The pan-tilt head's pinhole camera: pointing, projection and back-projection.

docs/architecture.md, 'Robots'.

Owns the one camera geometry that the simulator uses to make detections and perception uses
to back-project them (Sec. 3.4.1). Robot frame, metres, degrees. The optical centre is the
pan-tilt centre `head_pos`.

* pan is a rotation about +z (positive turns left, 0 looks along +x); tilt is the elevation
  of the optical axis (negative looks down). The optical axis is the head's forward direction
  after pan then tilt: forward = (cos t cos p, cos t sin p, sin t).
* image: u grows to the right, v grows downwards, principal point (W/2, H/2),
  fx = (W/2) / tan(hfov/2), fy = (H/2) / tan(vfov/2). Pixel centres are not offset by 0.5:
  u = W/2 is exactly the optical axis.
* signed image angles (`image_angles`): horizontal positive to the left and vertical positive
  up, the same senses as pan and tilt, so that turning the head by them centres the pixel
  (exactly for the horizontal angle at tilt 0).

Every function is vectorised: pan/tilt of shape (...) go with points or pixels of shape
(..., N, 3) / (..., N, 2); scalars work as (N, 3) / (N, 2).
"""
from __future__ import annotations

import numpy as np

from robots.description import Robot


def intrinsics(width: int, height: int, fov: tuple[float, float]) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels for an image of width x height and a (hfov, vfov) in degrees."""
    hfov, vfov = float(fov[0]), float(fov[1])
    if not (0 < hfov < 180 and 0 < vfov < 180):
        raise ValueError(f"fov must be two angles in (0, 180) degrees, got {fov!r}")
    fx = (width / 2) / np.tan(np.radians(hfov) / 2)
    fy = (height / 2) / np.tan(np.radians(vfov) / 2)
    return float(fx), float(fy), width / 2, height / 2


def camera_config(robot: Robot, fov: tuple[float, float] | None = None):
    """(head_pos, width, height, fov) of a robot's camera; `fov` overrides the robot's (a trial parameter)."""
    return (np.asarray(robot.head.position, float), robot.camera.width, robot.camera.height,
            tuple(robot.camera.fov if fov is None else fov))


def look_at(head_pos, target_xyz) -> tuple[np.ndarray | float, np.ndarray | float]:
    """(pan_deg, tilt_deg) that put target_xyz (..., 3) on the optical axis."""
    d = np.asarray(target_xyz, float) - np.asarray(head_pos, float)
    pan = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    tilt = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    if pan.ndim == 0:
        return float(pan), float(tilt)
    return pan, tilt


def camera_axes(pan_deg, tilt_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, down) unit vectors, each (..., 3), of the camera at pan/tilt (...)."""
    p = np.radians(np.asarray(pan_deg, float))
    t = np.radians(np.asarray(tilt_deg, float))
    cp, sp, ct, st = np.cos(p), np.sin(p), np.cos(t), np.sin(t)
    forward = np.stack([ct * cp, ct * sp, st], axis=-1)
    right = np.stack([sp, -cp, np.zeros_like(p)], axis=-1)
    down = np.cross(forward, right)
    return forward, right, down


def project(head_pos, pan_deg, tilt_deg, points, width: int, height: int,
            fov: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of points (..., N, 3) -> (uv (..., N, 2), visible (..., N) bool).

    visible: in front of the camera and 0 <= u < W, 0 <= v < H. Points behind the camera get
    uv = nan.
    """
    fx, fy, cx, cy = intrinsics(width, height, fov)
    f, r, d = (a[..., None, :] for a in camera_axes(pan_deg, tilt_deg))
    rel = np.asarray(points, float) - np.asarray(head_pos, float)
    zc = np.sum(rel * f, axis=-1)
    xc = np.sum(rel * r, axis=-1)
    yc = np.sum(rel * d, axis=-1)
    front = zc > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(front, cx + fx * xc / zc, np.nan)
        v = np.where(front, cy + fy * yc / zc, np.nan)
    uv = np.stack([u, v], axis=-1)
    visible = front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return uv, visible


def pixel_rays(head_pos, pan_deg, tilt_deg, uv, width: int, height: int,
               fov: tuple[float, float]) -> np.ndarray:
    """Unit ray directions (..., N, 3) in the robot frame through pixels uv (..., N, 2).

    `head_pos` is accepted for symmetry with `project` (a ray starts at the optical centre)."""
    fx, fy, cx, cy = intrinsics(width, height, fov)
    f, r, d = (a[..., None, :] for a in camera_axes(pan_deg, tilt_deg))
    uv = np.asarray(uv, float)
    a = ((uv[..., 0] - cx) / fx)[..., None]
    b = ((uv[..., 1] - cy) / fy)[..., None]
    ray = f + a * r + b * d
    return ray / np.linalg.norm(ray, axis=-1, keepdims=True)


def image_angles(uv, width: int, height: int, fov: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Signed (horizontal_deg, vertical_deg) of pixels uv (..., 2) from the optical axis.

    horizontal = atan(x_c / z_c) positive to the left, vertical = atan(y_c / z_c) positive up;
    a pixel is inside the image iff |horizontal| <= hfov/2 and |vertical| <= vfov/2."""
    fx, fy, cx, cy = intrinsics(width, height, fov)
    uv = np.asarray(uv, float)
    return (np.degrees(np.arctan(-(uv[..., 0] - cx) / fx)),
            np.degrees(np.arctan(-(uv[..., 1] - cy) / fy)))


def eccentricity_deg(uv, width: int, height: int, fov: tuple[float, float]) -> np.ndarray:
    """Angle (deg) between each pixel's ray and the optical axis, uv (..., 2) -> (...)."""
    fx, fy, cx, cy = intrinsics(width, height, fov)
    uv = np.asarray(uv, float)
    a = (uv[..., 0] - cx) / fx
    b = (uv[..., 1] - cy) / fy
    return np.degrees(np.arctan(np.hypot(a, b)))
