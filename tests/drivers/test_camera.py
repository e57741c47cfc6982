"""robots.camera: pointing, projection and back-projection of the pan-tilt pinhole camera."""
import numpy as np
import pytest

from robots.camera import (camera_axes, eccentricity_deg, image_angles, intrinsics, look_at,
                           pixel_rays, project)

HEAD = np.array([0.0, 0.0, 0.45])
W, H = 640, 480


def test_look_at_conventions():
    assert look_at(HEAD, HEAD + [1, 0, 0]) == pytest.approx((0.0, 0.0))
    assert look_at(HEAD, HEAD + [0, 1, 0]) == pytest.approx((90.0, 0.0))     # left is positive pan
    pan, tilt = look_at(HEAD, [0.45, 0.0, 0.0])
    assert pan == pytest.approx(0.0) and tilt == pytest.approx(-45.0)        # down is negative tilt


def test_look_at_is_vectorised():
    pts = np.array([[0.45, 0.2, 0.02], [0.3, -0.3, 0.0]])
    pan, tilt = look_at(HEAD, pts)
    assert pan.shape == (2,) and pan[0] > 0 > pan[1] and np.all(tilt < 0)


@pytest.mark.parametrize("fov", [(60.0, 40.0), (25.0, 20.0)])
def test_look_at_centres_point_at_principal_point(fov):
    target = np.array([[0.52, -0.21, 0.02]])
    pan, tilt = look_at(HEAD, target[0])
    uv, vis = project(HEAD, pan, tilt, target, W, H, fov)
    assert vis[0] and uv[0] == pytest.approx([W / 2, H / 2], abs=1e-9)


def test_image_axes_u_right_v_down():
    # looking along +x, a point to the robot's left (+y) is on the image's left (u < W/2),
    # a point above is on the top (v < H/2)
    uv, vis = project(HEAD, 0.0, 0.0, HEAD + np.array([[1, 0.1, 0], [1, 0, 0.1]]), W, H, (60, 40))
    assert uv[0, 0] < W / 2 and uv[0, 1] == pytest.approx(H / 2)
    assert uv[1, 1] < H / 2 and uv[1, 0] == pytest.approx(W / 2)
    horiz, vert = image_angles(uv, W, H, (60, 40))
    assert horiz[0] == pytest.approx(np.degrees(np.arctan(0.1))) and vert[1] == pytest.approx(np.degrees(np.arctan(0.1)))


def test_focal_lengths_from_fov():
    fx, fy, cx, cy = intrinsics(W, H, (60.0, 40.0))
    assert fx == pytest.approx(320 / np.tan(np.radians(30))) and fy == pytest.approx(240 / np.tan(np.radians(20)))
    assert (cx, cy) == (320, 240)
    # the image edge is at half the FoV
    assert image_angles(np.array([0.0, 0.0]), W, H, (60, 40)) == pytest.approx((30.0, 20.0))


def test_project_then_back_project_recovers_directions():
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(0.2, 0.7, 200), rng.uniform(-0.4, 0.4, 200), rng.uniform(0, 0.05, 200)])
    pan, tilt = look_at(HEAD, [0.45, 0.05, 0.02])
    uv, vis = project(HEAD, pan, tilt, pts, W, H, (60, 40))
    assert vis.sum() > 50
    rays = pixel_rays(HEAD, pan, tilt, uv[vis], W, H, (60, 40))
    true = pts[vis] - HEAD
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    assert np.allclose(rays, true, atol=1e-12)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)


def test_points_outside_fov_or_behind_are_not_visible():
    pan, tilt = 0.0, 0.0
    pts = HEAD + np.array([[1, np.tan(np.radians(31)), 0],      # just outside 60 deg horizontally
                           [1, np.tan(np.radians(29)), 0],      # just inside
                           [1, 0, -np.tan(np.radians(21))],     # just below 40 deg vertically
                           [-1, 0, 0]])                         # behind
    _, vis = project(HEAD, pan, tilt, pts, W, H, (60, 40))
    assert vis.tolist() == [False, True, False, False]
    _, vis_narrow = project(HEAD, pan, tilt, pts, W, H, (25, 20))
    assert not vis_narrow[1]


def test_eccentricity_is_angle_to_optical_axis():
    pan, tilt = 20.0, -40.0
    f, _, _ = camera_axes(pan, tilt)
    pts = np.array([[0.5, 0.3, 0.0], [0.4, 0.1, 0.02]])
    uv, vis = project(HEAD, pan, tilt, pts, W, H, (60, 40))
    d = pts - HEAD
    expect = np.degrees(np.arccos(d @ f / np.linalg.norm(d, axis=1)))
    assert np.allclose(eccentricity_deg(uv, W, H, (60, 40)), expect)
    assert eccentricity_deg(np.array([W / 2, H / 2]), W, H, (60, 40)) == pytest.approx(0.0)


def test_project_batches_over_frames():
    pans, tilts = np.array([0.0, 30.0]), np.array([-45.0, -30.0])
    pts = np.broadcast_to(np.array([[0.45, 0.0, 0.0]]), (2, 1, 3))
    uv, vis = project(HEAD, pans, tilts, pts, W, H, (60, 40))
    single, _ = project(HEAD, 30.0, -30.0, pts[1], W, H, (60, 40))
    assert uv.shape == (2, 1, 2) and np.allclose(uv[1], single) and uv[0, 0] == pytest.approx([320, 240])


def test_bad_fov_is_refused():
    with pytest.raises(ValueError, match="fov"):
        intrinsics(W, H, (0.0, 40.0))
