"""services.perception.triangulation: noisy monocular triangulation (Sec. 3.4.1)."""
import numpy as np
import pytest

from robots.camera import camera_config, look_at, project
from robots.description import load_robot
from services.perception.triangulation import PerceptionParams, acuity_sd_deg, perceive

ROBOT = load_robot()
HEAD, W, H, FOV = camera_config(ROBOT)
Z_OBJ = ROBOT.landmark_height("object")
Z_CON = ROBOT.landmark_height("container")


def frame(fixation, truths, fov=FOV):
    """(pan, tilt, detections) of the simulator's exact detector looking at fixation."""
    pan, tilt = look_at(HEAD, fixation)
    pts = np.array([t[2] for t in truths])
    uv, vis = project(HEAD, pan, tilt, pts, W, H, fov)
    assert vis.all()
    return pan, tilt, [(lid, kind, *uv[i]) for i, (lid, kind, _) in enumerate(truths)]


TRUTHS = [("obj-1", "object", np.array([0.45, 0.02, Z_OBJ])),
          ("obj-2", "object", np.array([0.55, 0.20, Z_OBJ])),
          ("container-right", "container", np.array([0.30, -0.15, Z_CON]))]
FIX = np.array([0.45, 0.0, Z_OBJ])


@pytest.mark.parametrize("mode", ["support_plane", "belief"])
@pytest.mark.parametrize("known", [False, True])
def test_zero_noise_returns_true_xy(mode, known):
    pan, tilt, dets = frame(FIX, TRUTHS)
    beliefs = {lid: tuple(p[:2]) for lid, _, p in TRUTHS} if known else {}
    obs = perceive(ROBOT, PerceptionParams(noise_factor=0.0, range_mode=mode), pan, tilt, FIX, dets,
                   beliefs, np.random.default_rng(0))
    assert [o.landmark for o in obs] == [t[0] for t in TRUTHS]
    for o, (_, kind, p) in zip(obs, TRUTHS):
        assert o.kind == kind and o.new is (not known)
        assert o.omega.shape == (2,) and o.geometry.shape == (5,)
        assert o.omega == pytest.approx(p[:2], abs=1e-9)


def test_belief_range_repeats_the_belief_range_error():
    # belief 3 cm beyond the truth: "belief" range keeps part of that error, the support plane none
    t = TRUTHS[0][2]
    away = (t - HEAD)[:2] / np.linalg.norm((t - HEAD)[:2])
    belief = {"obj-1": tuple(t[:2] + 0.03 * away)}
    pan, tilt, dets = frame(np.array([*belief["obj-1"], Z_OBJ]), TRUTHS[:1])
    errs = {}
    for mode in ("belief", "support_plane"):
        o = perceive(ROBOT, PerceptionParams(noise_factor=0.0, range_mode=mode), pan, tilt, FIX, dets,
                     belief, np.random.default_rng(0))[0]
        errs[mode] = float(np.dot(o.omega - t[:2], away))
    assert errs["belief"] > 0.01 and abs(errs["support_plane"]) < 1e-9


def test_acuity_flat_in_centre_and_falls_off():
    p = PerceptionParams()
    sd = acuity_sd_deg(np.array([0.0, 5.0, 10.0, 20.0, 30.0]), p)
    assert np.all(np.diff(sd) > 0)
    assert sd[1] / sd[0] < 1.1 and sd[4] / sd[0] > 5
    assert acuity_sd_deg(10.0, PerceptionParams(noise_factor=2.0)) == pytest.approx(2 * sd[2])


def spread(offset_xy, n=400, seed=1, odometry=0.2):
    """RMS error (m) of n observations of an object at fixation + offset_xy."""
    t = np.array([FIX[0] + offset_xy[0], FIX[1] + offset_xy[1], Z_OBJ])
    pan, tilt, dets = frame(FIX, [("obj-1", "object", t)])
    p = PerceptionParams(odometry_sd_deg=odometry)
    rng = np.random.default_rng(seed)
    om = np.array([perceive(ROBOT, p, pan, tilt, FIX, dets, {}, rng)[0].omega for _ in range(n)])
    return float(np.sqrt(np.mean(np.sum((om - t[:2]) ** 2, axis=1))))


def test_noise_grows_with_eccentricity():
    central, mid, peripheral = spread((0, 0)), spread((0, 0.15)), spread((0, 0.3))
    assert central < mid < peripheral
    assert peripheral > 2 * central
    # the acuity alone (no odometry error) also grows
    assert spread((0, 0), odometry=0.0) < spread((0, 0.3), odometry=0.0) / 3


def test_same_seed_same_observations():
    pan, tilt, dets = frame(FIX, TRUTHS)
    run = lambda seed: perceive(ROBOT, PerceptionParams(), pan, tilt, FIX, dets, {}, np.random.default_rng(seed))
    a, b, c = run(7), run(7), run(8)
    assert all(np.array_equal(x.omega, y.omega) and np.array_equal(x.geometry, y.geometry) for x, y in zip(a, b))
    assert not np.array_equal(a[0].omega, c[0].omega)


def test_no_detections_no_observations():
    pan, tilt = look_at(HEAD, FIX)
    assert perceive(ROBOT, PerceptionParams(), pan, tilt, FIX, [], {}, np.random.default_rng(0)) == []


def test_geometry_of_observation_at_fixation():
    pan, tilt, dets = frame(FIX, TRUTHS[:1])
    o = perceive(ROBOT, PerceptionParams(noise_factor=0.0), pan, tilt, FIX, dets, {}, np.random.default_rng(0))[0]
    theta_g, phi_g, theta_o, phi_o, radius_o = o.geometry
    assert 125 < theta_g < 140 and phi_g == pytest.approx(0.0)
    assert abs(theta_o) < 1 and 0 < phi_o < 3          # obj-1 is 2 cm to the left of the fixation
    assert radius_o == pytest.approx(np.linalg.norm(TRUTHS[0][2] - HEAD))


def test_bad_range_mode_is_refused():
    with pytest.raises(ValueError, match="range_mode"):
        PerceptionParams(range_mode="stereo")
