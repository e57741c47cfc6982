"""The simulated camera's pictures: SAPIEN's rasteriser on the CPU (docs/architecture.md, 'Frames').

Owns the visual twin of a `World`: a render-only SAPIEN scene (no physics system) with the
table, the two containers, the objects and the hands as coloured shapes, lit by white light,
and the head's camera. Before each picture the twin copies the physical world's poses, so the
physics scene is never touched: a trial's physics is the same with image frames as with
detection frames.

The camera is the pinhole of robots/camera.py: optical centre at the head position, pointed by
pan then tilt, intrinsics fx = (W/2)/tan(hfov/2), fy = (H/2)/tan(vfov/2), principal point
(W/2, H/2) in camera.py's continuous pixel coordinates (pixel i spans [i, i + 1)).

Every landmark wears a distinctive colour of its own, its *hue*: a palette of HUES evenly spaced
hues at full saturation; the table (grey), the hands (light grey) and the background (black) have
none. An object keeps its hue for as long as it is in the world; a hue is given again only after
its object is gone (placed or fallen); each new object takes the free hue SLOT_ORDER puts first,
far from the hues taken before it. The frame's legend says which landmark wears which hue, as
a fiducial-marker dictionary would: the pixels alone say where (services/perception/detect.py).

SAPIEN renders with Vulkan; on a machine with no GPU it needs Mesa's lavapipe (a Vulkan software
rasteriser, deploy/install-lavapipe.sh). `vulkan_problem()` says whether it is there.
"""
from __future__ import annotations

import functools
import warnings

import numpy as np

from robots.description import Robot

warnings.filterwarnings("ignore", message="Failed to find system libvulkan")
import sapien  # noqa: E402

HUES = 24                       # palette size: hues 0, 15, 30, ... 345 degrees
CONTAINER_HUES = (0, 12)        # the containers' palette slots (red and cyan); objects take the others
# the order objects take the free slots in: each next hue far from those taken before it
SLOT_ORDER = (6, 18, 3, 15, 9, 21, 1, 13, 7, 19, 4, 16, 10, 22, 2, 14, 8, 20, 5, 17, 11, 23)
SHADER = "minimal"              # SAPIEN's lightest rasterising pipeline: colour, no shadows or post-processing
TABLE_GREY = 0.45
HAND_GREY = 0.8
AMBIENT = 0.45                  # white ambient light, plus one white directional light from above
SUN = 0.6
GAMMA = 2.2                     # SAPIEN's picture encoding (measured: out = in^(1/2.2))


def hue_rgb(slot: int) -> tuple[float, float, float]:
    """RGB in [0, 1] of palette slot `slot`: hue slot * 360/HUES degrees, full saturation and value."""
    h = (slot % HUES) * 6.0 / HUES          # sextant 0..6
    x = 1 - abs(h % 2 - 1)
    return [(1, x, 0), (x, 1, 0), (0, 1, x), (0, x, 1), (x, 0, 1), (1, 0, x)][int(h) % 6]


def slot_hue_deg(slot: int) -> float:
    return (slot % HUES) * 360.0 / HUES


_DEVICE = None     # the probe's render system, kept for the process: while one lives, SAPIEN keeps its
                   # Vulkan device and compiled pipelines, so a trial's renderer after the first starts at once


@functools.lru_cache(maxsize=1)
def vulkan_problem() -> str | None:
    """None if SAPIEN can make a render device here, else one line saying what is missing and
    how to get it. (Probes once per process: SAPIEN keeps its Vulkan instance.)"""
    global _DEVICE
    try:
        _DEVICE = sapien.render.RenderSystem()
    except Exception as e:  # noqa: BLE001 - whatever SAPIEN raises, the answer is 'no device'
        return (f"SAPIEN found no Vulkan device ({str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}): "
                "image frames need a GPU or Mesa's lavapipe; install it with "
                "'sudo deploy/install-lavapipe.sh' (Debian 12: Mesa 25 from bookworm-backports)")
    return None


def _material(rgb) -> sapien.render.RenderMaterial:
    """A matte material that renders as `rgb` (in [0, 1]) under white light of intensity 1.

    SAPIEN's colour picture is gamma-encoded, out = lit^(1/GAMMA) per channel: the base colour is
    rgb^GAMMA, so that a surface lit by k renders as k^(1/GAMMA) * rgb, whose hue is rgb's for every k."""
    m = sapien.render.RenderMaterial()
    m.base_color = [float(rgb[0]) ** GAMMA, float(rgb[1]) ** GAMMA, float(rgb[2]) ** GAMMA, 1.0]
    m.roughness = 1.0
    m.specular = 0.0
    m.metallic = 0.0
    return m


def camera_quaternion(pan_deg: float, tilt_deg: float) -> np.ndarray:
    """wxyz quaternion of a SAPIEN camera (x forward, y left, z up) turned by pan about +z, then
    tilted up by tilt: its x axis is camera.py's forward (cos t cos p, cos t sin p, sin t)."""
    p, t = np.radians(pan_deg) / 2, np.radians(-tilt_deg) / 2
    qz = np.array([np.cos(p), 0.0, 0.0, np.sin(p)])
    qy = np.array([np.cos(t), 0.0, np.sin(t), 0.0])
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qy
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class Renderer:
    """The visual twin of one trial's world and its camera (see the module docstring)."""

    def __init__(self, robot: Robot):
        problem = vulkan_problem()
        if problem:
            raise RuntimeError(problem)
        self.robot = robot
        self.width, self.height = robot.camera.width, robot.camera.height
        sapien.render.set_camera_shader_dir(SHADER)
        self.scene = sapien.Scene([sapien.render.RenderSystem()])
        self.scene.set_ambient_light([AMBIENT] * 3)
        self.scene.add_directional_light([0.3, 0.2, -1.0], [SUN] * 3, shadow=False)
        t = robot.table
        self._static(sapien.render.RenderShapeBox([(t.x[1] - t.x[0]) / 2, (t.y[1] - t.y[0]) / 2, t.thickness / 2],
                                                  _material([TABLE_GREY] * 3)),
                     [(t.x[0] + t.x[1]) / 2, (t.y[0] + t.y[1]) / 2, -t.thickness / 2])
        self.slots: dict[str, int] = {}        # landmark -> palette slot
        (sx, sy, sz), w = robot.containers.size, robot.containers.wall
        for side, slot in zip(("left", "right"), CONTAINER_HUES):
            cid = robot.arms[side].container
            cx, cy = getattr(robot.containers, side)
            m = _material(hue_rgb(slot))
            parts = [([0, 0, w / 2], [sx / 2, sy / 2, w / 2])]
            for s in (-1, 1):
                parts.append(([s * (sx - w) / 2, 0, sz / 2], [w / 2, sy / 2, sz / 2]))
                parts.append(([0, s * (sy - w) / 2, sz / 2], [sx / 2 - w, w / 2, sz / 2]))
            body = sapien.render.RenderBodyComponent()
            for (px, py, pz), half in parts:
                shape = sapien.render.RenderShapeBox(half, m)
                shape.local_pose = sapien.Pose([px, py, pz])
                body.attach(shape)
            self._entity(body, [cx, cy, 0.0])
            self.slots[cid] = slot
        self.hands = {side: self._entity(self._body(sapien.render.RenderShapeSphere(robot.hand.radius,
                                                                                   _material([HAND_GREY] * 3))),
                                         list(robot.arms[side].home))
                      for side in ("left", "right")}
        self.objects: dict[str, sapien.Entity] = {}
        cam = sapien.Entity()
        self.camera = sapien.render.RenderCameraComponent(self.width, self.height)
        self.camera.near, self.camera.far = 0.01, 10.0
        cam.add_component(self.camera)
        self.scene.add_entity(cam)
        self._cam_entity = cam
        self._fov = None

    # ---- building ---------------------------------------------------------------------------
    @staticmethod
    def _body(shape) -> sapien.render.RenderBodyComponent:
        body = sapien.render.RenderBodyComponent()
        body.attach(shape)
        return body

    def _entity(self, body, p, q=(1.0, 0.0, 0.0, 0.0)) -> sapien.Entity:
        e = sapien.Entity()
        e.add_component(body)
        e.pose = sapien.Pose(list(p), list(q))
        self.scene.add_entity(e)
        return e

    def _static(self, shape, p) -> sapien.Entity:
        return self._entity(self._body(shape), p)

    def _object(self, oid: str) -> sapien.Entity:
        used = set(self.slots.values())
        free = [s for s in SLOT_ORDER if s not in used]
        if not free:
            raise RuntimeError(f"more than {HUES} landmarks in the world: the camera's palette has no hue left for {oid}")
        self.slots[oid] = free[0]
        o = self.robot.objects
        shape = sapien.render.RenderShapeCylinder(o.diameter / 2, o.length / 2, _material(hue_rgb(free[0])))
        shape.local_pose = sapien.Pose([0, 0, 0], [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])   # SAPIEN's axis x -> z
        return self._entity(self._body(shape), [0, 0, 0])

    # ---- pictures ---------------------------------------------------------------------------
    def sync(self, world) -> None:
        """Copy the poses of the world's objects (held ones too: the camera sees them) and hands."""
        poses = world.object_poses()
        for oid in [i for i in self.objects if i not in poses]:
            self.scene.remove_entity(self.objects.pop(oid))
            del self.slots[oid]
        for oid, (p, q) in poses.items():
            e = self.objects.get(oid)
            if e is None:
                e = self.objects[oid] = self._object(oid)
            e.pose = sapien.Pose(list(map(float, p)), list(map(float, q)))
        for side, e in self.hands.items():
            e.pose = sapien.Pose([float(v) for v in world.hand_position(side)])

    def picture(self, pan_deg: float, tilt_deg: float, fov: tuple[float, float]) -> np.ndarray:
        """(H, W, 3) uint8 RGB of the twin as the camera sees it at pan/tilt with field of view `fov`."""
        fov = (float(fov[0]), float(fov[1]))
        if fov != self._fov:
            fx = (self.width / 2) / np.tan(np.radians(fov[0]) / 2)
            fy = (self.height / 2) / np.tan(np.radians(fov[1]) / 2)
            self.camera.set_focal_lengths(fx, fy)
            self.camera.set_principal_point(self.width / 2, self.height / 2)
            self._fov = fov
        self._cam_entity.pose = sapien.Pose([float(v) for v in self.robot.head.position],
                                            camera_quaternion(pan_deg, tilt_deg))
        self.scene.update_render()
        self.camera.take_picture()
        rgba = self.camera.get_picture("Color")
        return np.clip(np.rint(rgba[..., :3] * 255.0), 0, 255).astype(np.uint8)

    def frame(self, world, pan_deg: float, tilt_deg: float, fov) -> tuple[np.ndarray, list[dict]]:
        """The picture of the world now and its legend: [{landmark, kind, hue}] of every landmark
        (object not held, container) the world has, hue in degrees."""
        self.sync(world)
        img = self.picture(pan_deg, tilt_deg, fov)
        legend = [{"landmark": lid, "kind": kind, "hue": slot_hue_deg(self.slots[lid])}
                  for lid, kind, _ in world.landmarks()]
        return img, legend
