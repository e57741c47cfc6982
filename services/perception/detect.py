"""Landmark detection in a camera image: colour segmentation to one pixel centroid per landmark.

docs/architecture.md, 'Frames'. Pure: numpy + OpenCV, no I/O. It turns an image frame into the
same detections (landmark, kind, u, v) that a detection frame carries, which perception then
back-projects and triangulates as before (Sec. 3.4.1, services/perception/triangulation.py).

1. Segment. Every landmark wears a hue of its own; the frame's legend says which (the role a
   fiducial dictionary plays for markers). A pixel belongs to a landmark when its hue is within
   HUE_TOL degrees of the landmark's and it is saturated (S > MIN_SAT) and not dark (V > MIN_VAL):
   the grey table, the grey hands and the black background have no hue. An opening (3 x 3)
   removes the thin seams where two colours blend at an occluding edge.
2. Centroid. The mask's centroid from its image moments, in robots/camera.py's pixel coordinates
   (pixel i spans [i, i + 1), so its centre is i + 0.5).
3. Perspective. The centroid of a silhouette is not the image of the body's centre: the near
   half of the body looks larger, which moves the centroid towards it (about 2 px for a
   container at 60 x 40 degrees, 4-5 px at 25 x 20). The body's shape is known (the robot
   description: a cylinder of the objects' size standing on the table, an axis-aligned box of the
   containers' size), so the bias at the estimated position is predicted and removed: back-project
   the centroid onto the plane of the landmark's centre (its height above the table), project the
   body placed there, take the difference between its silhouette's centroid and its centre's
   image, and subtract it (twice: the second pass uses the corrected position).

A landmark is reported only if its mask has at least MIN_PIXELS pixels and does not touch the
image border: a silhouette cut by the border has a centroid pulled inwards, and a real detector
would not trust it either. A landmark hidden in part behind another body is reported with the
centroid of what is visible of it (biased towards the visible part).
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from protocol.image import ImageError, decode, encode  # noqa: F401 - the frame's image, as perception reads it
from robots.camera import pixel_rays, project
from robots.description import Robot

HUE_TOL = 5.0          # degrees; the palette's hues are 15 degrees apart (robots/sapien_sim/render.py)
MIN_SAT = 0.5
MIN_VAL = 0.1
MIN_PIXELS = 12
RING = 48              # points on each rim of the cylinder model


class Blob(NamedTuple):
    landmark: str
    kind: str
    u: float            # perspective-corrected centroid, camera.py pixel coordinates
    v: float
    pixels: int
    raw_u: float        # the mask's own centroid
    raw_v: float


def masks(rgb: np.ndarray, legend: list[dict]) -> dict[str, tuple[np.ndarray, int, int]]:
    """landmark -> (uint8 mask of its bounding box, 255 where a pixel wears its hue, after the
    opening; the box's top-left x, y in the image). Landmarks with too few pixels are left out."""
    hsv = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV)      # H in [0, 360)
    ys, xs = np.nonzero((hsv[..., 1] > MIN_SAT) & (hsv[..., 2] > MIN_VAL))     # the coloured pixels
    hue = hsv[ys, xs, 0]
    kernel = np.ones((3, 3), np.uint8)
    out = {}
    for entry in legend:
        sel = np.abs((hue - float(entry["hue"]) + 180.0) % 360.0 - 180.0) < HUE_TOL
        if np.count_nonzero(sel) < MIN_PIXELS:
            continue
        y, x = ys[sel], xs[sel]
        x0, y0 = max(int(x.min()) - 1, 0), max(int(y.min()) - 1, 0)
        m = np.zeros((int(y.max()) + 2 - y0, int(x.max()) + 2 - x0), np.uint8)
        m[y - y0, x - x0] = 255
        out[entry["landmark"]] = (cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel), x0, y0)
    return out


def body_points(robot: Robot, kind: str, centre: np.ndarray) -> np.ndarray:
    """(N, 3) points whose convex hull is the landmark's body with its centre at `centre`."""
    if kind == "object":
        o = robot.objects
        a = 2 * np.pi * np.arange(RING) / RING
        ring = np.c_[np.cos(a), np.sin(a)] * (o.diameter / 2)
        half = o.length / 2
        pts = np.concatenate([np.c_[ring, np.full(RING, -half)], np.c_[ring, np.full(RING, half)]])
    else:
        sx, sy, sz = robot.containers.size
        pts = np.array([[x, y, z] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2) for z in (-sz / 2, sz / 2)])
    return pts + np.asarray(centre, float)


def silhouette(robot: Robot, kind: str, centre, pan, tilt, fov) -> np.ndarray | None:
    """(K, 2) convex polygon, camera.py pixels: the image of the body at `centre`; None if any of
    it is behind the camera."""
    cam = robot.camera
    uv, _ = project(np.asarray(robot.head.position), pan, tilt, body_points(robot, kind, centre),
                    cam.width, cam.height, fov)
    if not np.all(np.isfinite(uv)):
        return None
    return cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(float)


def _polygon_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)


def perspective_bias(robot: Robot, kind: str, uv, pan, tilt, fov) -> np.ndarray:
    """(du, dv): silhouette centroid minus the centre's image, for the body whose centre lies on
    the ray through `uv` at the landmark's height above the table; zeros if it cannot be placed."""
    cam = robot.camera
    head = np.asarray(robot.head.position, float)
    ray = pixel_rays(head, pan, tilt, np.asarray(uv, float)[None], cam.width, cam.height, fov)[0]
    z = robot.landmark_height(kind)
    if ray[2] >= -1e-9:
        return np.zeros(2)
    centre = head + ray * (z - head[2]) / ray[2]
    poly = silhouette(robot, kind, centre, pan, tilt, fov)
    if poly is None or len(poly) < 3:
        return np.zeros(2)
    c_uv, _ = project(head, pan, tilt, centre[None], cam.width, cam.height, fov)
    return _polygon_centroid(poly) - c_uv[0]


def detect(robot: Robot, rgb: np.ndarray, legend: list[dict], pan: float, tilt: float,
           fov: tuple[float, float]) -> list[Blob]:
    """The landmarks found in the picture, in legend order (see the module docstring)."""
    height, width = rgb.shape[:2]
    out = []
    found = masks(rgb, legend)
    for entry in legend:
        lid = entry["landmark"]
        if lid not in found:
            continue
        m, x0, y0 = found[lid]
        mo = cv2.moments(m, binaryImage=True)
        n = int(mo["m00"])
        if n < MIN_PIXELS:
            continue
        ys, xs = np.nonzero(m)
        if x0 + xs.min() == 0 or y0 + ys.min() == 0 or x0 + xs.max() == width - 1 or y0 + ys.max() == height - 1:
            continue                                    # cut by the image border
        raw = np.array([x0 + mo["m10"] / mo["m00"] + 0.5, y0 + mo["m01"] / mo["m00"] + 0.5])
        uv = raw.copy()
        for _ in range(2):
            uv = raw - perspective_bias(robot, entry["kind"], uv, pan, tilt, fov)
        out.append(Blob(lid, entry["kind"], float(uv[0]), float(uv[1]), n, float(raw[0]), float(raw[1])))
    return out
