"""The particle filter against the exact Gaussian posterior in a linear-Gaussian case (Sec. 3.4.1)."""
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from services.memory import particle_filter as pf


def _linear_gaussian(seed: int, J: int):
    """A Gaussian prior cloud, one observation ω = g + v, v ~ N(mu, S), and the exact posterior."""
    rng = np.random.default_rng(seed)
    m0, P0 = np.array([0.40, 0.10]), np.array([[4e-4, 1e-4], [1e-4, 2e-4]])        # prior (m, m^2)
    mu, S = np.array([0.002, -0.001]), np.array([[1e-4, -2e-5], [-2e-5, 5e-5]])       # OM offset density
    omega = np.array([0.415, 0.095])
    particles = rng.multivariate_normal(m0, P0, J)
    loglik = multivariate_normal(mu, S).logpdf(omega - particles)                      # log p(ω|g)
    P = np.linalg.inv(np.linalg.inv(P0) + np.linalg.inv(S))
    m = P @ (np.linalg.inv(P0) @ m0 + np.linalg.inv(S) @ (omega - mu))
    return rng, particles, loglik, S, m, P, P0


def test_update_matches_exact_gaussian_posterior():
    """The default kernel (Liu & West's shrinkage) keeps the weighted cloud's mean and covariance:
    the resampled, regularised cloud is the exact posterior N(m, P), nothing added."""
    rng, particles, loglik, _, m, P, P0 = _linear_gaussian(0, 40_000)
    post = pf.update(rng, particles, loglik)
    assert np.allclose(post.mean(0), m, atol=4 * np.sqrt(np.diag(P).max() / 2000))
    assert np.allclose(np.cov(post.T), P, rtol=0.08, atol=2e-7)
    # and the posterior is tighter than the prior: the observation was informative
    assert np.trace(np.cov(post.T)) < 0.5 * np.trace(P0)


@pytest.mark.parametrize("kernel", ["h2", "full"])
def test_the_additive_kernels_widen_the_posterior_by_their_share_of_the_om(kernel):
    rng, particles, loglik, S, m, P, _ = _linear_gaussian(0, 40_000)
    post = pf.update(rng, particles, loglik, kernel, S)
    assert np.allclose(post.mean(0), m, atol=4 * np.sqrt(np.diag(P).max() / 2000))
    assert np.allclose(np.cov(post.T), P + pf.jitter_scale(kernel, 40_000) * S, rtol=0.08, atol=2e-7)
    with pytest.raises(ValueError, match="om_cov"):
        pf.update(rng, particles, loglik, kernel)
    with pytest.raises(ValueError, match="unknown resampling kernel"):
        pf.jitter_scale("no-such-kernel", 300)


def test_update_is_batched_over_leading_axes():
    rng = np.random.default_rng(1)
    parts = rng.normal(size=(3, 4, 200, 2))
    ll = -np.sum((parts - 0.5) ** 2, axis=-1) * 50
    out = pf.update(rng, parts, ll)
    assert out.shape == parts.shape
    # every row resampled from its own particles only, towards (0.5, 0.5)
    assert np.all(np.linalg.norm(out.mean(-2) - 0.5, axis=-1) < np.linalg.norm(parts.mean(-2) - 0.5, axis=-1))


def test_resampling_draws_only_existing_particles_in_proportion_to_weight():
    rng = np.random.default_rng(2)
    parts = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    w = np.array([0.7, 0.0, 0.3])
    out = pf.resample(rng, np.repeat(parts[None], 4000, 0).reshape(4000, 3, 2), np.tile(w, (4000, 1)))
    vals = out[..., 0].ravel()
    assert not np.any(vals == 1.0)
    assert abs(np.mean(vals == 0.0) - 0.7) < 0.02


def test_weights_survive_underflow():
    w = pf.normalised_weights(np.array([-1e6, -1e6 - 1, -2e6]))
    assert np.isfinite(w).all() and abs(w.sum() - 1) < 1e-12 and w[0] > w[1] > w[2]


def test_diffusion_adds_forgetting_noise_of_the_given_sd():
    rng = np.random.default_rng(3)
    parts = np.zeros((100_000, 2))
    out = pf.diffuse(rng, parts, 0.01)
    assert abs(out.std() - 0.01) < 2e-4


def test_spread_is_mean_distance_to_mean():
    parts = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    assert pf.spread(parts) == 1.0
    assert np.allclose(pf.mean(parts), 0)


def test_one_prior_broadcasts_over_many_imagined_observations():
    """The gaze models pass one cloud per landmark (L, 1, J, 2) with weights (L, O, J): the same
    draws as with the cloud copied O times, and each row resamples its own landmark's cloud."""
    rng = np.random.default_rng(3)
    clouds = rng.normal(size=(3, 50, 2)) + np.arange(3)[:, None, None] * 100.0    # landmarks far apart
    w = rng.random((3, 4, 50))
    w /= w.sum(-1, keepdims=True)
    a = pf.resample(np.random.default_rng(9), clouds[:, None], w)
    b = pf.resample(np.random.default_rng(9), np.repeat(clouds[:, None], 4, axis=1), w)
    assert a.shape == (3, 4, 50, 2)
    assert np.array_equal(a, b)
    for landmark in range(3):
        assert np.isin(a[landmark].reshape(-1, 2)[:, 0], clouds[landmark, :, 0]).all()


def test_low_variance_resampling_keeps_each_particle_floor_or_ceil_of_j_times_its_weight():
    rng = np.random.default_rng(3)
    J = 500
    parts = np.column_stack([np.arange(J, dtype=float), np.zeros(J)])
    w = rng.random((6, J)) ** 4
    w /= w.sum(-1, keepdims=True)
    out = pf.resample(rng, parts[None], w)                                       # one prior, six weightings
    for r in range(6):
        counts = np.bincount(out[r, :, 0].astype(int), minlength=J)
        assert counts.sum() == J
        assert np.all(counts >= np.floor(J * w[r]) - 1e-9) and np.all(counts <= np.ceil(J * w[r]) + 1e-9)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_jitter_normals_are_standard_normal_and_independent(dtype):
    from scipy import stats
    z = pf.normal_pair(np.random.default_rng(4), (200_000,), dtype)
    assert z.shape == (2, 200_000) and z.dtype == dtype
    for k in (0, 1):
        assert abs(z[k].mean()) < 0.01 and abs(z[k].std() - 1) < 0.01
        assert stats.kstest(z[k].astype(float), "norm").pvalue > 0.01
    assert abs(np.corrcoef(z)[0, 1]) < 0.01
    assert abs(np.mean(z[0] ** 2 * z[1] ** 2) - 1) < 0.03          # independent, not merely uncorrelated


@pytest.mark.parametrize("kernel", pf.KERNELS)
def test_the_gaze_layout_is_the_memory_update(kernel):
    """The look-ahead's batch (one prior per landmark (L, 1, J), O likelihoods (L, O, J), float32)
    gives what memory's update gives each (landmark, observation) row with the prior copied: the
    models imagine memory's own update (services/gaze/models.py)."""
    rng = np.random.default_rng(5)
    L, O, J = 3, 4, 300
    x = (rng.normal(0.4, 0.01, (L, 1, J))).astype(np.float32)
    y = (rng.normal(0.1, 0.01, (L, 1, J))).astype(np.float32)
    ll = (-((x - 0.405) ** 2 + (y - 0.1) ** 2) / 2e-5 + rng.normal(0, 0.1, (L, O, J))).astype(np.float32)
    cov = np.tile(np.diag([1.6e-5, 6e-6]), (L, 1, 1, 1))
    a = pf.update_xy(np.random.default_rng(9), x, y, ll, kernel, cov)
    b = pf.update_xy(np.random.default_rng(9), np.repeat(x, O, 1), np.repeat(y, O, 1), ll, kernel, cov)
    assert a[0].shape == (L, O, J) and a[0].dtype == np.float32
    assert np.allclose(a[0], b[0], atol=1e-7) and np.allclose(a[1], b[1], atol=1e-7)
    if kernel == "shrink":      # each row keeps its weighted cloud's mean
        w = pf.normalised_weights(ll.astype(float))
        assert np.allclose(a[0].mean(-1), np.sum(w * x, -1), atol=3e-4)


def test_the_in_place_kernels_give_the_bits_of_their_plain_formulas():
    # normal_pair, resample_counts and the OM's log-likelihood work in place to spare the gaze's
    # batch its temporaries (issue 21); they must give exactly what the plain formulas give
    from services.perception.observation_model import DEFAULT_PATH, ObservationModel
    shape = (8, 20, 500)
    for dtype in (np.float32, np.float64):
        u = np.random.default_rng(5).random((2, *shape), dtype=dtype)
        r = np.sqrt(-2.0 * np.log1p(-u[0]))
        a = dtype(2.0 * np.pi) * u[1] if dtype == np.float32 else 2.0 * np.pi * u[1]
        plain = np.stack([r * np.cos(a), r * np.sin(a)])
        assert pf.normal_pair(np.random.default_rng(5), shape, dtype).tobytes() == plain.tobytes()
    w = np.random.default_rng(6).random((160, 500)).astype(np.float32) ** 8
    rng = np.random.default_rng(7)
    j = w.shape[-1]
    cdf = np.cumsum(w, axis=1, dtype=w.dtype)
    cdf *= j / cdf[:, -1:]
    cdf += 1 - rng.random((len(w), 1)).astype(w.dtype)
    cdf[:, -1] = j
    plain = np.diff(np.minimum(cdf.astype(np.int32), j), axis=1, prepend=0)
    assert np.array_equal(pf.resample_counts(np.random.default_rng(7), w), plain)
    om = ObservationModel.load(DEFAULT_PATH)
    g = np.random.default_rng(8)
    omega, parts = g.normal(0.4, 0.1, (8, 20, 2)), g.normal(0.4, 0.1, (8, 1, 500, 2)).astype(np.float32)
    bins = g.integers(om.n_bins, size=(8, 20))
    for f in (1.0, 2.5):
        centre = (omega - om.mean[bins] * f).astype(np.float32)
        e0, e1 = centre[..., 0, None] - parts[..., 0], centre[..., 1, None] - parts[..., 1]
        inv = (om._inv[bins] / (f * f)).astype(np.float32)
        i00, i01, i10, i11 = (inv[..., i, k, None] for i, k in ((0, 0), (0, 1), (1, 0), (1, 1)))
        m = e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1)
        logdet = (om._logdet[bins] + 4.0 * np.log(f))[..., None].astype(np.float32)
        plain = -0.5 * m - 0.5 * logdet - np.float32(np.log(2 * np.pi))
        assert om.log_likelihood(omega, parts, bins, f).tobytes() == plain.tobytes()
