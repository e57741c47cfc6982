"""Camera frames (issue 11, item 5): `--frames images` against `--frames detections`.

The fast tests need no renderer: the switch, the detector on drawn pictures, the image field's
validation and perception's handling of a picture it cannot decode. The tests marked `render`
need a Vulkan device (a GPU, or Mesa's lavapipe: `sudo deploy/install-lavapipe.sh`) and skip with
that message without one: SAPIEN renders the same world states that the detection frames
project, and the detector must find every landmark in view within 2 px of its projection.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
import cv2

from orchestrator import cli
from protocol.config import ConfigError, TrialConfig
from protocol.messages import InvalidMessage, make
from protocol.codec import validate
from robots.camera import look_at, project
from robots.description import load_robot
from services.perception import detect

ROBOT = load_robot()
HEAD = np.asarray(ROBOT.head.position, float)
W, H = ROBOT.camera.width, ROBOT.camera.height
FOVS = [(60.0, 40.0), (50.0, 35.0), (40.0, 30.0), (35.0, 25.0), (25.0, 20.0)]     # Sec. 4.3


def _vulkan_problem():
    from robots.sapien_sim.render import vulkan_problem
    return vulkan_problem()


needs_vulkan = pytest.mark.skipif("_vulkan_problem() is not None",
                                  reason="no Vulkan device for SAPIEN's renderer: run 'sudo deploy/install-lavapipe.sh'")


# ---- the switch -----------------------------------------------------------------------------

def test_frames_default_is_detections_and_images_is_accepted():
    assert TrialConfig().frames == "detections"
    assert TrialConfig(frames="images").frames == "images"
    assert TrialConfig.from_dict(TrialConfig(frames="images").to_dict()).frames == "images"


def test_a_bad_frames_value_is_refused():
    with pytest.raises(ConfigError, match="frames"):
        TrialConfig(frames="video")
    with pytest.raises(ConfigError, match="pick & place"):
        TrialConfig(task="johansson", frames="images")


def test_a_bad_frames_argument_exits_2_with_one_line(capsys):
    rc = cli.main(["trial", "--frames", "video", "--db", "/nonexistent/never.db"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "frames" in err


def test_the_imported_cv2_is_the_headless_build():
    """sapien asks for opencv-python, whose cv2/ would shadow opencv-python-headless's; the lock
    installs without dependencies (Makefile), so only the headless build is there."""
    import importlib.metadata as md
    from pathlib import Path
    with pytest.raises(md.PackageNotFoundError):
        md.distribution("opencv-python")
    dist = md.distribution("opencv-python-headless")
    assert Path(cv2.__file__).resolve() == Path(dist.locate_file("cv2/__init__.py")).resolve()
    assert re.search(r"GUI:\s+NONE", cv2.getBuildInformation())


# ---- the detector on drawn pictures -----------------------------------------------------------

def _hue_bgr(hue_deg: float, value: float = 1.0) -> tuple[int, int, int]:
    px = np.array([[[hue_deg / 2, 255, int(255 * value)]]], np.uint8)     # OpenCV's 8-bit hue is deg / 2
    b, g, r = cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def _picture(discs):
    """RGB picture, grey background, filled discs (hue_deg, centre_u, centre_v, radius, value)."""
    img = np.full((H, W, 3), 110, np.uint8)
    for hue, cu, cv_, r, val in discs:
        # cv2 draws at integer pixel centres; shift 4 gives sub-pixel centres in 1/16 px
        cv2.circle(img, (int(round((cu - 0.5) * 16)), int(round((cv_ - 0.5) * 16))), int(r * 16),
                   _hue_bgr(hue, val), -1, lineType=cv2.LINE_8, shift=4)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def test_masks_separate_hues_15_degrees_apart_whatever_the_shading():
    legend = [{"landmark": f"obj-{i}", "kind": "object", "hue": h} for i, h in enumerate((90.0, 105.0, 120.0))]
    rgb = _picture([(90.0, 100.3, 100.7, 20, 1.0), (105.0, 300.0, 200.0, 20, 0.35), (120.0, 500.0, 300.0, 20, 0.6)])
    found = detect.masks(rgb, legend)
    for (u, v), lid in zip([(100.3, 100.7), (300.0, 200.0), (500.0, 300.0)], ("obj-0", "obj-1", "obj-2")):
        m, x0, y0 = found[lid]
        mo = cv2.moments(m, binaryImage=True)
        assert mo["m00"] > 1000
        assert abs(x0 + mo["m10"] / mo["m00"] + 0.5 - u) < 0.2 and abs(y0 + mo["m01"] / mo["m00"] + 0.5 - v) < 0.2


def test_a_landmark_cut_by_the_border_or_absent_is_not_reported():
    legend = [{"landmark": "obj-1", "kind": "object", "hue": 60.0},
              {"landmark": "obj-2", "kind": "object", "hue": 200.0},
              {"landmark": "obj-3", "kind": "object", "hue": 300.0}]
    rgb = _picture([(60.0, 5.0, 240.0, 20, 1.0), (200.0, 320.0, 240.0, 20, 1.0)])     # obj-1 cut, obj-3 absent
    blobs = detect.detect(ROBOT, rgb, legend, 0.0, -40.0, (60.0, 40.0))
    assert [b.landmark for b in blobs] == ["obj-2"]


def test_a_colour_not_in_the_legend_is_ignored():
    rgb = _picture([(60.0, 320.0, 240.0, 20, 1.0)])
    assert detect.detect(ROBOT, rgb, [{"landmark": "obj-9", "kind": "object", "hue": 240.0}], 0.0, -40.0,
                         (60.0, 40.0)) == []


def test_the_perspective_correction_recovers_a_projected_centre():
    """For a body drawn as exactly its model's silhouette, the corrected centroid is its centre's image."""
    for kind, centre, fov in [("container", np.array([0.24, -0.33, ROBOT.landmark_height("container")]), (25.0, 20.0)),
                              ("object", np.array([0.40, 0.15, ROBOT.landmark_height("object")]), (60.0, 40.0))]:
        pan, tilt = look_at(HEAD, centre)
        poly = detect.silhouette(ROBOT, kind, centre, pan, tilt, fov)
        img = np.full((H, W, 3), 110, np.uint8)
        cv2.fillConvexPoly(img, np.round((poly - 0.5) * 256).astype(np.int32), _hue_bgr(180.0), lineType=cv2.LINE_8, shift=8)
        [b] = detect.detect(ROBOT, cv2.cvtColor(img, cv2.COLOR_BGR2RGB),
                            [{"landmark": "x", "kind": kind, "hue": 180.0}], pan, tilt, fov)
        uv, _ = project(HEAD, pan, tilt, centre[None], W, H, fov)
        assert np.hypot(b.u - uv[0, 0], b.v - uv[0, 1]) < 0.5
        if kind == "container":     # the raw centroid is biased: the correction does something
            assert np.hypot(b.raw_u - uv[0, 0], b.raw_v - uv[0, 1]) > 2.0


def test_png_round_trip_is_lossless_and_bad_data_is_an_image_error():
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    im = detect.encode(rgb)
    assert (detect.decode(im) == rgb).all()
    with pytest.raises(detect.ImageError):
        detect.decode({**im, "data": b"not a png"})
    with pytest.raises(detect.ImageError):
        detect.decode({**im, "width": W + 1})


# ---- the protocol and perception's edge -----------------------------------------------------

def _event(camera):
    return make("event", seq=0, t=0.0, kind="start", acting=[], arm_results=[], world=[], frame=True,
                commands={"left": -1, "right": -1}, camera=camera)


def _image_camera(data=None):
    im = detect.encode(_picture([(90.0, 320.0, 240.0, 20, 1.0)]))
    if data is not None:
        im["data"] = data
    return {"pan": 0.0, "tilt": -40.0, "fixation": [0.45, 0.0, 0.02], "fov": [60.0, 40.0], "image": im,
            "legend": [{"landmark": "obj-1", "kind": "object", "hue": 90.0}]}


def test_an_image_frame_validates_and_a_bad_image_field_is_refused():
    validate(_event(_image_camera()), "event")
    with pytest.raises(InvalidMessage, match="data"):
        validate(_event(_image_camera(data="text, not bytes")), "event")
    cam = _image_camera()
    cam["image"]["encoding"] = "jpeg"
    with pytest.raises(InvalidMessage, match="encoding"):
        validate(_event(cam), "event")


def test_perception_finds_a_drawn_landmark_and_counts_an_undecodable_picture():
    from services.perception.service import PerceptionService
    sent = []

    class Probe(PerceptionService):
        def send(self, key, typ, **fields):
            sent.append((typ, fields))

    p = Probe("t-frames", TrialConfig(frames="images"), bus=None, robot=ROBOT)
    cam = _image_camera()
    [(lid, kind, u, v)] = p.detections(cam)
    assert (lid, kind) == ("obj-1", "object") and abs(u - 320.0) < 3 and abs(v - 240.0) < 3
    assert p.detections({**cam, "image": {**cam["image"], "data": b"\x89PNG broken"}}) == []
    assert p.rejected == 1 and sent[-1][0] == "error" and "image frame" in sent[-1][1]["error"]
    assert p.detections({**cam, "legend": None}) == [] and p.rejected == 2 and "legend" in sent[-1][1]["error"]


# ---- rendered pictures against projected detections (needs Vulkan) ------------------------------

def _scenes():
    """World states: seeds x object counts, objects settled; in some a hand hovers over the table."""
    from robots.sapien_sim.world import World
    for seed in range(1, 6):
        rng = np.random.default_rng(100 + seed)
        world = World(ROBOT, 0.01, np.random.default_rng(seed))
        for _ in range(3 + seed % 5):
            world.spawn_object()
        world.advance(0.5)
        if seed % 2 == 0:                     # a hand on its way to an object: it may hide landmarks
            lid = world.objects()[0]
            arm = "left" if world.true_xy(lid)[1] >= 0 else "right"
            world.start_action(arm, "moveToObject", 2.0, world.true_xy(lid), lid)
            world.advance(world.time + float(rng.uniform(0.8, 1.6)))
        yield seed, rng, world


def _occluders(world):
    """(kind, centre) of every body the camera can see: landmarks, held objects, hands (as spheres)."""
    bodies = [(lid, kind, p) for lid, kind, p in world.landmarks()]
    held = {world.held(a) for a in ("left", "right")} - {None}
    bodies += [(oid, "object", p) for oid, (p, _) in world.object_poses().items() if oid in held]
    return bodies


def _hull_mask(poly, dilate=0):
    m = np.zeros((H + 2 * 64, W + 2 * 64), np.uint8)          # a margin: hulls may leave the image
    cv2.fillConvexPoly(m, np.round((poly + 64 - 0.5) * 16).astype(np.int32), 255, shift=4)
    if dilate:
        m = cv2.dilate(m, np.ones((2 * dilate + 1, 2 * dilate + 1), np.uint8))
    return m


def _hand_poly(p, pan, tilt, fov):
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    r = ROBOT.hand.radius
    pts = np.concatenate([p + r * np.c_[np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.full_like(a, np.sin(b))]
                          for b in np.linspace(-np.pi / 2, np.pi / 2, 9)])
    uv, _ = project(HEAD, pan, tilt, pts, W, H, fov)
    return cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(float) if np.isfinite(uv).all() else None


@pytest.mark.render
@needs_vulkan
def test_image_frames_find_every_landmark_in_view_within_2px_of_the_detection_frames():
    """For each scene, FoV and fixation: detection frames project the true centres (what the
    driver sends with --frames detections); image frames render the same world state and
    detect.detect segments it. "In view" for this test: the landmark's whole silhouette (its
    body's image, from the description's shape) lies inside the picture and overlaps no other
    body's silhouette (dilated 2 px), so none of it is hidden. Such a landmark must be found,
    within 2 px; every landmark found must be one whose silhouette reaches into the picture."""
    from robots.sapien_sim.render import Renderer
    renderer = Renderer(ROBOT)
    checked = {f: 0 for f in FOVS}
    partial = found_partial = 0
    worst = 0.0
    for seed, rng, world in _scenes():
        lms = world.landmarks()
        pts = np.array([p for _, _, p in lms])
        targets = [p for _, _, p in lms] + [np.array([rng.uniform(0.25, 0.6), rng.uniform(-0.35, 0.35), 0.02])
                                            for _ in range(2)]
        for fov in FOVS:
            for target in targets:
                pan, tilt = look_at(HEAD, target)
                rgb, legend = renderer.frame(world, pan, tilt, fov)
                assert [e["landmark"] for e in legend] == [lid for lid, _, _ in lms]
                blobs = {b.landmark: b for b in detect.detect(ROBOT, rgb, legend, pan, tilt, fov)}
                uv, vis = project(HEAD, pan, tilt, pts, W, H, fov)           # the detection frame
                hulls = {lid: detect.silhouette(ROBOT, kind, p, pan, tilt, fov) for lid, kind, p in _occluders(world)}
                for side in ("left", "right"):
                    hulls[f"hand-{side}"] = _hand_poly(world.hand_position(side), pan, tilt, fov)
                for i, (lid, kind, _) in enumerate(lms):
                    poly = hulls[lid]
                    inside = (poly is not None and poly[:, 0].min() > 1 and poly[:, 1].min() > 1
                              and poly[:, 0].max() < W - 1 and poly[:, 1].max() < H - 1)
                    if inside:
                        mine = _hull_mask(poly)
                        hidden = any(other is not None and (mine & _hull_mask(other, dilate=2)).any()
                                     for o, other in hulls.items() if o != lid)
                    if inside and not hidden:
                        assert vis[i], f"{lid}: whole silhouette in the picture, centre not (seed {seed}, fov {fov})"
                        assert lid in blobs, f"{lid} in view, not found (seed {seed}, fov {fov}, target {target})"
                        err = float(np.hypot(blobs[lid].u - uv[i, 0], blobs[lid].v - uv[i, 1]))
                        assert err <= 2.0, f"{lid}: {err:.2f} px from its projection (seed {seed}, fov {fov})"
                        worst = max(worst, err)
                        checked[fov] += 1
                    elif vis[i]:
                        partial += 1
                        found_partial += lid in blobs
                    if lid in blobs:
                        assert poly is not None and (_hull_mask(poly)[64:64 + H, 64:64 + W]).any(), \
                            f"{lid} found, yet its silhouette is outside the picture"
    print(f"\nlandmarks in view checked per FoV {checked}; worst error {worst:.2f} px; "
          f"{partial} cut or partly hidden with the centre in the picture, {found_partial} of them found")
    assert all(n >= 20 for n in checked.values()), checked


@pytest.mark.slow
@pytest.mark.render
@needs_vulkan
def test_a_trial_with_image_frames_runs_end_to_end():
    """Memory learns of landmarks only from perception, which only sees the pictures: arms that
    reach for named objects and a gaze that scores candidates show the pictures were understood.
    Over Zenoh (one process per service) the trial is the same."""
    from orchestrator.run.trial import run_local, run_zenoh
    cfg = TrialConfig(strategy="rug", seed=3, duration_s=30.0, frames="images")
    res = run_local(cfg)
    s = res.summary
    assert s["status"] == "completed", s
    assert s["rejected"] == {} or not any(s["rejected"].values()), s["rejected"]
    assert s["fixations"] >= 5
    reaches = [e for e in res.events if e["kind"] == "action" and e["data"]["action"] == "moveToObject"]
    assert reaches and all(e["data"]["landmark"].startswith("obj-") for e in reaches)
    decisions = [e for e in res.events if e["source"] == "gaze" and e["kind"] == "decision"]
    assert any(c is not None for d in decisions for c in d["data"]["arms"].values())
    # the pictures travel as PNG between processes: the same trial over Zenoh
    z = run_zenoh(cfg)
    assert z.summary["status"] == "completed", z.summary
    wall = ("trial_id", "wall_s")
    assert {k: v for k, v in z.summary.items() if k not in wall} == {k: v for k, v in res.summary.items() if k not in wall}
    assert [{**e, "data": {k: v for k, v in e["data"].items() if k not in wall}} for e in z.events] == \
        [{**e, "data": {k: v for k, v in e["data"].items() if k not in wall}} for e in res.events]
