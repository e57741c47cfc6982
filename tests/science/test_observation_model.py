"""services.perception.observation_model: the OM p(omega | g) of Sec. 3.4.1 and its noise factor (Sec. 4.2)."""
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from robots.description import load_robot
from services.perception.learn import learn_om
from services.perception.observation_model import (COORDS, DEFAULT_EDGES, ObservationModel, default_model,
                                                    fit, geometry)
from services.perception.triangulation import PerceptionParams

HEAD = np.array([0.0, 0.0, 0.45])
SMALL_EDGES = {"theta_g": np.array([100.0, 135.0, 170.0]), "phi_g": np.array([-80.0, 80.0]),
               "theta_o": np.array([-20.0, 20.0]), "phi_o": np.array([-30.0, 0.0, 30.0]),
               "radius_o": np.array([0.3, 1.0])}


def centres(edges):
    return [0.5 * (e[1:] + e[:-1]) for e in (edges[c] for c in COORDS)]


def synthetic(rng, edges, n_per_bin):
    """Samples from known per-bin Gaussians: (geometry, offsets, means, covs)."""
    grid = np.stack(np.meshgrid(*centres(edges), indexing="ij"), -1).reshape(-1, 5)
    nb = len(grid)
    means = rng.normal(0, 0.01, (nb, 2))
    A = rng.normal(0, 0.005, (nb, 2, 2))
    covs = A @ A.transpose(0, 2, 1) + 1e-5 * np.eye(2)
    geo = np.repeat(grid, n_per_bin, axis=0)
    z = rng.standard_normal((nb * n_per_bin, 2))
    L = np.repeat(np.linalg.cholesky(covs), n_per_bin, axis=0)
    off = np.repeat(means, n_per_bin, axis=0) + np.einsum("nij,nj->ni", L, z)
    return geo, off, means, covs


def random_model(rng, edges=SMALL_EDGES):
    geo, off, _, _ = synthetic(rng, edges, 50)
    return fit(geo, off, edges, {"test": True})


def test_default_edges_give_405_densities():
    geo, off, _, _ = synthetic(np.random.default_rng(0), DEFAULT_EDGES, 25)
    om = fit(geo, off)
    assert om.n_bins == 405 and om.shape == (3, 3, 3, 5, 3)
    assert om.mean.shape == (405, 2) and om.cov.shape == (405, 2, 2)


def test_fit_recovers_known_gaussians():
    rng = np.random.default_rng(1)
    n = 4000
    geo, off, means, covs = synthetic(rng, SMALL_EDGES, n)
    om = fit(geo, off, SMALL_EDGES)
    assert np.all(om.count == n)
    sd = np.sqrt(np.diagonal(covs, axis1=1, axis2=2))                   # (nb, 2)
    assert np.all(np.abs(om.mean - means) < 5 * sd / np.sqrt(n))
    # sample variance has relative sd sqrt(2/n) ~ 2.2 %
    assert np.allclose(np.diagonal(om.cov, axis1=1, axis2=2), np.diagonal(covs, axis1=1, axis2=2), rtol=0.12)
    corr = om.cov[:, 0, 1] / np.sqrt(om.cov[:, 0, 0] * om.cov[:, 1, 1])
    true_corr = covs[:, 0, 1] / np.sqrt(covs[:, 0, 0] * covs[:, 1, 1])
    assert np.allclose(corr, true_corr, atol=0.1)


def test_sparse_bins_borrow_from_nearest_filled_bin():
    rng = np.random.default_rng(2)
    geo, off, _, _ = synthetic(rng, SMALL_EDGES, 200)
    om_full = fit(geo, off, SMALL_EDGES)
    # empty the bin (theta_g 0, phi_o 0): its neighbour along phi_o is (theta_g 0, phi_o 1)
    b_empty = om_full.bins(np.array([120.0, 0, 0, -15, 0.5]))
    b_near = om_full.bins(np.array([120.0, 0, 0, 15, 0.5]))
    keep = om_full.bins(geo) != b_empty
    om = fit(geo[keep], off[keep], SMALL_EDGES, min_count=20)
    assert om.count[b_empty] == 0 and om.meta["borrowed_from"][b_empty] == b_near
    assert np.array_equal(om.mean[b_empty], om.mean[b_near]) and np.array_equal(om.cov[b_empty], om.cov[b_near])


def test_out_of_range_geometry_clips_to_edge_bins():
    om = random_model(np.random.default_rng(3))
    inside = om.bins(np.array([[101.0, 0, 0, -29, 0.31], [169.0, 0, 0, 29, 0.99]]))
    outside = om.bins(np.array([[10.0, -170, -80, -90, 0.01], [179.0, 170, 80, 90, 5.0]]))
    assert np.array_equal(inside, outside)


def test_log_likelihood_equals_scipy():
    rng = np.random.default_rng(4)
    om = random_model(rng)
    L, P = 3, 7
    omega = rng.uniform(0.2, 0.6, (L, 2))
    particles = omega[:, None, :] + rng.normal(0, 0.01, (L, P, 2))
    bins = rng.integers(0, om.n_bins, L)
    for f in (1.0, 2.5):
        ll = om.log_likelihood(omega, particles, bins, noise_factor=f)
        assert ll.shape == (L, P)
        mean, cov = om.density(bins, f)
        for i in range(L):
            ref = multivariate_normal(mean[i], cov[i]).logpdf(omega[i] - particles[i])
            assert np.allclose(ll[i], ref)


def test_noise_factor_scales_density():
    om = random_model(np.random.default_rng(5))
    b = np.arange(om.n_bins)
    m1, c1 = om.density(b)
    m2, c2 = om.density(b, noise_factor=2.0)
    assert np.allclose(c2, 4.0 * c1) and np.allclose(m2, 2.0 * m1)


def test_sample_follows_the_density():
    rng = np.random.default_rng(6)
    om = random_model(rng)
    true_xy = np.array([[0.4, 0.1], [0.5, -0.2]])
    bins = np.array([1, 3])
    s = om.sample(np.random.default_rng(7), true_xy, bins, 20000, noise_factor=1.5)
    assert s.shape == (2, 20000, 2)
    mean, cov = om.density(bins, 1.5)
    for i in range(2):
        off = s[i] - true_xy[i]
        assert np.allclose(off.mean(0), mean[i], atol=4 * np.sqrt(cov[i].diagonal().max() / 20000))
        assert np.allclose(np.cov(off.T), cov[i], rtol=0.1, atol=1e-7)
    again = om.sample(np.random.default_rng(7), true_xy, bins, 20000, noise_factor=1.5)
    assert np.array_equal(s, again)


def test_save_load_round_trip(tmp_path):
    om = random_model(np.random.default_rng(8))
    path = tmp_path / "om.npz"
    om.save(path)
    back = ObservationModel.load(path)
    assert back.meta == om.meta
    for c in COORDS:
        assert np.array_equal(back.edges[c], om.edges[c])
    for a in ("mean", "cov", "count"):
        assert np.array_equal(getattr(back, a), getattr(om, a))


def test_load_refuses_missing_or_foreign_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="learn om"):
        ObservationModel.load(tmp_path / "nope.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not an OM"):
        ObservationModel.load(tmp_path / "other.npz")


def test_geometry_at_table_centre():
    g = geometry(HEAD, np.array([0.45, 0.0, 0.0]), np.array([[0.45, 0.0, 0.0], [0.45, 0.1, 0.0]]))
    assert g[0] == pytest.approx([135.0, 0.0, 0.0, 0.0, np.hypot(0.45, 0.45)])
    assert g[1, 3] > 0                                  # to the left: positive horizontal eccentricity


def test_shipped_model_loads_and_centre_is_tighter_than_periphery():
    om = default_model()
    assert om.n_bins == 405 and om.meta["range_mode"] == "support_plane"
    assert om.meta["robot"]["name"] == "gazebot"
    fix = np.array([0.45, 0.0, 0.02])
    objs = np.array([[0.45, 0.0, 0.02], [0.45, 0.30, 0.02], [0.45, -0.30, 0.02]])
    b = om.bins(geometry(np.array(load_robot().head.position), fix, objs))
    _, cov = om.density(b)
    gen_var = np.linalg.det(cov)
    assert gen_var[0] * 10 < gen_var[1] and gen_var[0] * 10 < gen_var[2]
    assert np.sqrt(cov[0].diagonal().max()) < 0.01            # central sd below 1 cm


def test_learn_is_deterministic_and_uses_range_mode():
    robot = load_robot()
    a = learn_om(robot, samples_per_point=2, seed=3)
    b = learn_om(robot, samples_per_point=2, seed=3)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)
    calls = []
    c = learn_om(robot, PerceptionParams(range_mode="belief"), samples_per_point=2, seed=3,
                 progress=lambda done, total: calls.append((done, total)))
    assert c.meta["range_mode"] == "belief" and not np.array_equal(a.mean, c.mean)
    assert calls[-1][0] == calls[-1][1]


def test_the_shipped_bins_cover_fresh_observations_at_their_stated_rate():
    """services/perception/om_check.py: fresh observations off the learning grid fall inside their
    bin's 95% ellipse about 95% of the time; an OM whose covariances are 4x too large is caught."""
    from robots.description import robot_named
    from services.perception.om_check import coverage
    from services.perception.observation_model import ObservationModel, default_model

    om, robot = default_model(), robot_named("")
    c = coverage(robot, om, n_fixations=1000, seed=1)
    assert c["n"] > 10000
    assert 0.93 <= c["inside_95"] <= 0.97
    assert 0.68 <= c["inside_68"] <= 0.78          # a bin's moment fit of a mixture: a little wide in the core
    wide = ObservationModel(om.edges, om.mean, om.cov * 4.0, om.count, om.meta)
    w = coverage(robot, wide, n_fixations=1000, seed=1)
    assert w["inside_95"] > 0.99 and w["mean_d2"] < 0.6
