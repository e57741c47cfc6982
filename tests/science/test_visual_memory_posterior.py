"""The visual memory's beliefs against the exact posterior (Sec. 3.4.1; issue 17).

A landmark's belief is a particle filter over its table position g with the OM's likelihood
p(ω | g) = N(ω - g; μ_b, Σ_b) (scaled by the noise factor, Sec. 4.2). Two exact answers:
* the first look: under the uniform prior over the table the posterior is N(g; ω - μ_b, Σ_b)
  truncated to the table (its moments here by integration on a grid);
* n looks from one geometry (one bin) without forgetting: precision adds, the posterior is
  N(mean_k(ω_k) - μ_b, Σ_b / n) (the table's edges are many sd away).
The clouds are J = 300 particles, the trial's default, through `VisualMemory.observe` itself.

Tolerances, in units of the exact posterior's own sd σ (per axis) and stated with each test: a
cloud of J independent draws has a mean within σ/√J·z and a variance within √(2/J)·z of the
truth (z = 5 and 4 here); after n looks resampling's noise adds up to about sqrt((n + 1) / 2J) σ
on the mean, so the n-look bounds are wider. The filter before issue 17 (uniform particles
weighted by the first observation; N(0, h² Σ_b) added at every resample) misses both by far:
the first look's mean 2 cm off (5 σ), spreads of 0.6 σ after one look and 3 σ after 20."""
import numpy as np
import pytest

from robots.description import load_robot
from services.memory.visual_memory import VisualMemory
from services.perception.observation_model import default_model, geometry

J = 300
ROBOT = load_robot()
OM = default_model()
TABLE_X, TABLE_Y = ROBOT.table.x, ROBOT.table.y


def _memory(seed: int, noise: float = 1.0) -> VisualMemory:
    return VisualMemory(TABLE_X, TABLE_Y, J, OM, noise, forget_after_s=1e9, forget_sd_m=0.01,
                        rng=np.random.default_rng(seed))


def _look(xy, fixation=None):
    """The OM coordinates of a look at fixation (default: the landmark itself) and its bin."""
    z = ROBOT.landmark_height("object")
    g = np.array([*xy, z])
    f = g if fixation is None else np.array([*fixation, z])
    geo = geometry(np.asarray(ROBOT.head.position, float), f, g)
    return geo, int(OM.bins(geo))


def _observe(vm, t, omega, geo):
    vm.observe(t, [{"landmark": "obj-1", "kind": "object", "omega": list(map(float, omega)),
                    "geometry": list(map(float, geo))}])
    return vm.landmarks["obj-1"].particles


def _truncated_moments(centre, cov, n=801):
    """Mean and covariance of N(centre, cov) restricted to the table, by integration on a grid."""
    sd = np.sqrt(np.diag(cov))
    xs = np.linspace(max(TABLE_X[0], centre[0] - 8 * sd[0]), min(TABLE_X[1], centre[0] + 8 * sd[0]), n)
    ys = np.linspace(max(TABLE_Y[0], centre[1] - 8 * sd[1]), min(TABLE_Y[1], centre[1] + 8 * sd[1]), n)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = np.stack([gx - centre[0], gy - centre[1]], -1)
    p = np.exp(-0.5 * np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d))
    p /= p.sum()
    pts = np.stack([gx, gy], -1)
    m = np.einsum("ij,ijk->k", p, pts)
    c = pts - m
    return m, np.einsum("ij,ijk,ijl->kl", p, c, c)


# the table centre, an off-centre spot, and 2 mm from the near edge (x = 0.15 m) and a corner
POSITIONS = [(0.425, 0.10), (0.30, -0.22), (0.152, 0.05), (0.697, -0.447)]


@pytest.mark.parametrize("xy", POSITIONS)
@pytest.mark.parametrize("noise", [1.0, 2.0])
def test_the_first_look_is_the_exact_posterior(xy, noise):
    """After one look a new landmark's cloud has the mean and covariance of the observation's own
    density truncated to the table: mean within 5 σ/√J per axis, each sd within 25%
    (4 √(2/J) ≈ 0.33 on the variance), correlation within 0.25 of the exact one; no particle off
    the table."""
    geo, b = _look(xy)
    mu, cov = OM.density(b, noise)
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        omega = OM.sample(rng, np.asarray(xy), b, 1, noise)[0]
        cloud = _observe(_memory(seed, noise), 0.0, omega, geo)
        m, c = _truncated_moments(omega - mu, cov)
        sd = np.sqrt(np.diag(c))
        got = np.cov(cloud.T)
        assert np.all(np.abs(cloud.mean(0) - m) <= 5 * sd / np.sqrt(J)), (seed, cloud.mean(0), m, sd)
        assert np.all(np.abs(np.sqrt(np.diag(got)) / sd - 1) <= 0.25), (seed, np.sqrt(np.diag(got)), sd)
        assert abs(got[0, 1] / np.sqrt(got[0, 0] * got[1, 1]) - c[0, 1] / (sd[0] * sd[1])) <= 0.25
        assert np.all((cloud >= [TABLE_X[0], TABLE_Y[0]]) & (cloud <= [TABLE_X[1], TABLE_Y[1]]))


def _p_within(cov, r, rng=np.random.default_rng(7), n=400_000):
    """P(|g - mean| <= r) under N(mean, cov): Eq. (2)'s success probability of the exact posterior."""
    d = rng.multivariate_normal(np.zeros(2), cov, n)
    return float(np.mean(np.sum(d * d, axis=1) <= r * r))


SEEDS = range(20)


@pytest.mark.parametrize("xy", [(0.425, 0.10), (0.35, -0.15)])
def test_looks_add_up_to_the_exact_gaussian_posterior(xy):
    """n = 1..20 looks at a static landmark without forgetting, J = 300: for every n,
    * per seed: the cloud's mean within 0.8 σ_n of the exact posterior mean, each axis's sd
      within [0.6, 1.5] σ_n (the cloud's own variance drifts: it is kept, not re-estimated);
    * over 20 seeds: the RMS mean error at most 0.3 σ_n (resampling's noise, ≈ sqrt((n+1)/2J) σ_n
      = 0.19 σ_n at n = 20), the mean sd ratio within 7% of 1, and Eq. (2)'s P(within 0.5 cm of
      the cloud's mean) within 0.03 of the exact posterior's.
    σ_n = sqrt(diag(Σ_b) / n): precision adds."""
    from services.arm.qmdp import success_probability
    _, b = _look(xy)
    cov = OM.density(b)[1]
    err, ratio, p = [], [], []
    for seed in SEEDS:
        geo, _ = _look(xy)
        rng = np.random.default_rng(500 + seed)
        vm = _memory(seed)
        omegas, e, r, ps = [], [], [], []
        for n in range(1, 21):
            omegas.append(OM.sample(rng, np.asarray(xy), b, 1)[0])
            cloud = _observe(vm, float(n), omegas[-1], geo)
            sd_n = np.sqrt(np.diag(cov) / n)
            e.append((cloud.mean(0) - (np.mean(omegas, axis=0) - OM.mean[b])) / sd_n)
            r.append(cloud.std(0) / sd_n)
            ps.append(success_probability(cloud, cloud.mean(0), 0.005))
        err.append(e), ratio.append(r), p.append(ps)
    err, ratio, p = np.array(err), np.array(ratio), np.array(p)          # (seeds, n, 2), (seeds, n)
    assert np.abs(err).max() <= 0.8, np.abs(err).max(axis=(0, 2))
    assert ratio.min() >= 0.6 and ratio.max() <= 1.5, (ratio.min(axis=(0, 2)), ratio.max(axis=(0, 2)))
    assert np.all(np.sqrt((err ** 2).mean(axis=(0, 2))) <= 0.3), np.sqrt((err ** 2).mean(axis=(0, 2)))
    assert np.all(np.abs(ratio.mean(axis=(0, 2)) - 1) <= 0.07), ratio.mean(axis=(0, 2))
    exact = np.array([_p_within(cov / n, 0.005) for n in range(1, 21)])
    assert np.all(np.abs(p.mean(axis=0) - exact) <= 0.03), (p.mean(axis=0), exact)


def test_a_look_from_another_bin_moves_the_belief_by_its_own_precision():
    """Two looks from different geometries (the centre of view, then 20 cm to the side, a wider
    bin): the posterior is the precision-weighted product of the two Gaussians, in mean and
    covariance, over 20 seeds (RMS mean error ≤ 0.3 σ, mean sd ratio within 7% of 1)."""
    xy = np.array([0.40, 0.05])
    looks = [_look(xy), _look(xy, fixation=(0.40, 0.25))]
    assert looks[0][1] != looks[1][1]
    dens = [OM.density(b) for _, b in looks]
    err, ratio = [], []
    for seed in SEEDS:
        rng = np.random.default_rng(900 + seed)
        vm = _memory(seed)
        info, moment = np.zeros((2, 2)), np.zeros(2)
        for k, ((geo, b), (mu, cov)) in enumerate(zip(looks, dens)):
            omega = OM.sample(rng, xy, b, 1)[0]
            cloud = _observe(vm, float(k), omega, geo)
            info += np.linalg.inv(cov)
            moment += np.linalg.inv(cov) @ (omega - mu)
        P = np.linalg.inv(info)
        sd = np.sqrt(np.diag(P))
        err.append((cloud.mean(0) - P @ moment) / sd)
        ratio.append(cloud.std(0) / sd)
    err, ratio = np.array(err), np.array(ratio)
    assert np.sqrt((err ** 2).mean()) <= 0.3, err
    assert np.all(np.abs(ratio.mean(axis=0) - 1) <= 0.07), ratio.mean(axis=0)
