"""The fused look-ahead kernels (services/gaze/fused.py, lookahead_kernel = "fused"): the same
imagined posteriors as the numpy path (Sec. 3.5.1: the OM's likelihood, systematic resampling,
Liu & West's shrinkage), from the same random numbers, to float32 rounding; in distribution the
Bayes posterior's mean and covariance; the same seed, the same output; a whole trial with them."""
from pathlib import Path

import numpy as np
import pytest

from orchestrator.run.trial import run_local
from orchestrator.results.store import config_hash
from protocol.config import ConfigError, TrialConfig
from robots.description import load_robot
from services.gaze import fused
from services.gaze.models import Imagined, LookAhead
from services.gaze.registry import make_strategy
from services.gaze.strategies import GazeInput
from services.memory import particle_filter as pf
from services.perception.observation_model import default_model
from tests.helpers import comparable_result

OM = default_model()
BIN = 121                                  # a filled bin of the shipped OM (any bin serves)


def case(L=6, O=40, J=300, seed=0):
    """Priors x, y (L, J) of 0.3-2 cm clouds, observations' centres ω - μ_b (L, O, 2), Σ⁻¹ (L, 2, 2), radii (L,)."""
    rng = np.random.default_rng(seed)
    sd = rng.uniform(0.003, 0.02, L)
    xy = rng.uniform(0.3, 0.6, (L, 2))
    x = (xy[:, :1] + sd[:, None] * rng.standard_normal((L, J))).astype(np.float32)
    y = (xy[:, 1:] + sd[:, None] * rng.standard_normal((L, J))).astype(np.float32)
    omega = xy[:, None] + rng.normal(0, 0.01, (L, O, 2))
    bins = np.full(L, BIN)
    offset, _ = OM.density(bins)
    return x, y, omega, omega - offset[:, None], OM.precision(bins), np.full(L, 0.01), bins


def numpy_path(seed, x, y, omega, bins, radius):
    """The numpy path of `LookAhead.imagine` on the same inputs: log-likelihood, `update_xy`, `Imagined`."""
    L, O = omega.shape[:2]
    loglik = OM.log_likelihood(omega, np.stack([x, y], -1)[:, None], np.repeat(bins[:, None], O, 1))
    px, py = pf.update_xy(np.random.default_rng(seed), x[:, None], y[:, None], loglik, "shrink")
    post = Imagined(px, py)
    return px, py, post, pf.normalised_weights(loglik)


def test_fused_posteriors_are_the_numpy_paths_to_float32_rounding():
    """The same uniforms (drawn in the same order), so the same particles are drawn and shrunk with
    the same normals: every posterior particle, mean, spread and success probability agrees with
    the numpy path's to well below a micrometre, but for the odd draw at a cdf boundary."""
    x, y, omega, centre, inv, radius, bins = case()
    px, py, post, _ = numpy_path(7, x, y, omega, bins, radius)
    fx, fy, mean, within, spread = fused.resampled(np.random.default_rng(7), x, y, centre, inv, radius,
                                                   pf.kernel_scale(x.shape[1]))
    row_err = np.maximum(np.abs(fx - px).max(-1), np.abs(fy - py).max(-1))          # (L, O)
    assert np.mean(row_err < 1e-6) > 0.97, np.sort(row_err.ravel())[-10:]
    same = row_err < 1e-6
    assert np.abs(mean - post.mean())[same].max() < 1e-6
    assert np.abs(spread - post.spread())[same].max() < 1e-6
    # a share of particles within 1 cm: a count out of J, so equal but for a particle on the edge
    assert np.abs(within - post.within_mean(radius[:, None]))[same].max() <= 1.0 / x.shape[1] + 1e-7


def test_resampling_keeps_each_particle_floor_or_ceil_of_J_w_times():
    """With h² = 0 the shrinkage is the identity (a = 1, no noise), so the posterior is the drawn
    particles themselves: their counts (Thrun et al. 2008, Table 4.4) sum to J and each is
    floor(J w_j) or ceil(J w_j) of its normalised weight."""
    x, y, omega, centre, inv, radius, bins = case(L=3, O=30, J=200, seed=3)
    fx, _, _, _, _ = fused.resampled(np.random.default_rng(1), x, y, centre, inv, radius, 0.0)
    w = numpy_path(1, x, y, omega, bins, radius)[3].astype(np.float64)
    J = x.shape[1]
    for l in range(3):
        index = {v: j for j, v in enumerate(x[l].tolist())}
        assert len(index) == J                                   # distinct particles: a copy names its source
        for o in range(30):
            counts = np.bincount([index[v] for v in fx[l, o].tolist()], minlength=J)
            assert counts.sum() == J
            jw = J * w[l, o]
            assert np.all((counts >= np.floor(jw - 1e-4)) & (counts <= np.ceil(jw + 1e-4))), (l, o)


def test_fused_posterior_has_the_bayes_posteriors_mean_and_covariance():
    """In distribution, over many independent rows (the same observation, fresh uniforms): the
    resampled and shrunk cloud keeps the weighted cloud's mean and covariance (Liu & West 2001:
    a² V + h² V = V), within Monte-Carlo error; the numpy path's does the same."""
    x, y, omega, centre, inv, radius, bins = case(L=1, O=1, J=300, seed=5)
    O = 4000
    centre = np.repeat(centre, O, axis=1)
    fx, fy, _, _, _ = fused.resampled(np.random.default_rng(11), x, y, centre, inv, radius, pf.kernel_scale(300))
    w = numpy_path(0, x, y, omega, bins, radius)[3][0, 0].astype(np.float64)
    xb, yb = np.sum(w * x[0]), np.sum(w * y[0])
    c = 1 / (1 - np.sum(w * w))
    vxx = np.sum(w * (x[0] - xb) ** 2) * c
    vyy = np.sum(w * (y[0] - yb) ** 2) * c
    vxy = np.sum(w * (x[0] - xb) * (y[0] - yb)) * c
    mx, my = fx[0].mean(-1).astype(np.float64), fy[0].mean(-1).astype(np.float64)      # (O,) row means
    assert abs(mx.mean() - xb) < 4 * mx.std() / np.sqrt(O) + 1e-7
    assert abs(my.mean() - yb) < 4 * my.std() / np.sqrt(O) + 1e-7
    rows_cxx = np.mean([np.cov(fx[0, o], fy[0, o])[0, 0] for o in range(0, O, 10)])
    rows_cyy = np.mean([np.cov(fx[0, o], fy[0, o])[1, 1] for o in range(0, O, 10)])
    rows_cxy = np.mean([np.cov(fx[0, o], fy[0, o])[0, 1] for o in range(0, O, 10)])
    assert rows_cxx == pytest.approx(vxx, rel=0.05) and rows_cyy == pytest.approx(vyy, rel=0.05)
    assert abs(rows_cxy - vxy) < 0.05 * np.sqrt(vxx * vyy)


def test_fused_weighted_update_is_the_numpy_weighted_posterior():
    x, y, omega, centre, inv, radius, bins = case(seed=2)
    _, _, _, w = numpy_path(0, x, y, omega, bins, radius)
    post = Imagined(x[:, None], y[:, None], w)
    fw, mean, within, spread = fused.weighted(x, y, centre, inv, radius)
    assert np.abs(fw - w).max() < 1e-6
    assert np.abs(mean - post.mean()).max() < 1e-6
    assert np.abs(spread - post.spread()).max() < 1e-6
    assert np.abs(within - post.within_mean(radius[:, None])).max() < 1e-5


def test_the_same_seed_gives_the_same_fused_output():
    x, y, omega, centre, inv, radius, bins = case(seed=4)
    a = fused.resampled(np.random.default_rng(3), x, y, centre, inv, radius, 0.15)
    b = fused.resampled(np.random.default_rng(3), x, y, centre, inv, radius, 0.15)
    c = fused.resampled(np.random.default_rng(4), x, y, centre, inv, radius, 0.15)
    assert all(np.array_equal(u, v) for u, v in zip(a, b))
    assert not np.array_equal(a[0], c[0])


def gaze_input(J=300):
    rng = np.random.default_rng(8)
    lms = {"obj-1": (0.45, 0.15) + rng.normal(0, 0.01, (J, 2)), "obj-2": (0.5, -0.2) + rng.normal(0, 0.004, (J, 2)),
           "container-left": (0.24, 0.33) + rng.normal(0, 0.01, (J, 2))}
    kinds = {"obj-1": "object", "obj-2": "object", "container-left": "container"}
    hand = lms["obj-1"].mean(0).tolist()
    arms = {"left": {"arm": "left", "action": "moveToObject", "landmark": "obj-1", "target": hand,
                     "state": {"armPosition": "onTable", "handStatus": "empty", "tableStatus": "objectsOnTable"},
                     "values": {}, "hand_target": hand, "at_object": "obj-1", "held": None},
            "right": {"arm": "right", "action": "noAction", "landmark": None, "target": None,
                      "state": {"armPosition": "onTable", "handStatus": "empty", "tableStatus": "objectsOnTable"},
                      "values": {}, "hand_target": None, "at_object": None, "held": None}}
    return GazeInput(lms, kinds, arms, 10.0, {k: 9.0 for k in lms})


@pytest.mark.parametrize("update", ["resampled", "weighted"])
@pytest.mark.parametrize("strategy", ["unc", "ru", "rug"])
def test_each_model_decides_alike_with_either_kernel(strategy, update):
    """Unc, RU, RUG on the same beliefs and seed: the same fixation and nearly the same score."""
    robot, out = load_robot(), {}
    for kernel in ("numpy", "fused"):
        cfg = TrialConfig(strategy=strategy, imagined_update=update, lookahead_kernel=kernel)
        s = make_strategy(strategy, cfg.rng("gaze"), robot=robot, config=cfg)
        assert isinstance(s, LookAhead) and (s.fused is not None) == (kernel == "fused")
        out[kernel] = s.choose(gaze_input())
    assert (out["fused"].landmark, out["fused"].arm) == (out["numpy"].landmark, out["numpy"].arm)
    assert out["fused"].score == pytest.approx(out["numpy"].score, rel=1e-3, abs=1e-5)


def test_a_trial_with_the_fused_kernels_runs_and_is_deterministic():
    cfg = TrialConfig(strategy="rug", driver="kinematic", duration_s=60, lookahead_kernel="fused")
    a, b = run_local(cfg), run_local(cfg)
    assert a.summary["status"] == "completed" and a.summary["fixations"] > 5
    assert comparable_result(a) == comparable_result(b)
    start = next(e for e in a.events if e["kind"] == "start")
    assert start["data"]["config"]["lookahead_kernel"] == "fused"


def test_the_kernel_switch_is_validated_and_left_out_at_its_default():
    with pytest.raises(ConfigError, match="lookahead_kernel must be one of numpy, fused"):
        TrialConfig(lookahead_kernel="cuda")
    with pytest.raises(ConfigError, match="implements jitter shrink only"):
        TrialConfig(lookahead_kernel="fused", jitter="h2")
    TrialConfig(lookahead_kernel="fused", jitter="h2", imagined_update="weighted")   # no jitter in it
    # at its default the field is not in the config's dict: the start event and the config hash
    # of every default trial stay as they were before the field (reference logs, --resume)
    d = TrialConfig(seed=3).to_dict()
    assert "lookahead_kernel" not in d and TrialConfig.from_dict(d) == TrialConfig(seed=3)
    assert config_hash(TrialConfig(seed=3, lookahead_kernel="fused").to_dict()) != config_hash(d)
    assert TrialConfig.from_dict(TrialConfig(lookahead_kernel="fused").to_dict()).lookahead_kernel == "fused"


def test_kernels_compile_uncached_where_numba_cannot_cache():
    """A function numba cannot cache (here: no source file, as in a package dir it cannot write
    with no user cache dir) still compiles, with a warning, instead of failing the import."""
    ns = {}
    exec("def f(a):\n    return a[0] + 1.0\n", ns)
    with pytest.warns(RuntimeWarning, match="uncached"):
        f = fused._jit(fused.numba.float64(fused.numba.float64[::1]))(ns["f"])
    assert f(np.array([2.0])) == 3.0


def test_a_default_gaze_never_imports_numba():
    """numba is imported only with lookahead_kernel = "fused": a default look-ahead decision in a
    fresh interpreter leaves it out of sys.modules, a fused one brings it in."""
    import subprocess
    import sys
    code = ("import sys, numpy as np; from protocol.config import TrialConfig; "
            "from robots.description import load_robot; from services.gaze.registry import make_strategy; "
            "sys.path.insert(0, 'benchmarks'); from gaze import beliefs; "
            "cfg = TrialConfig(strategy='rug', lookahead_kernel=sys.argv[1]); "
            "make_strategy('rug', cfg.rng('gaze'), robot=load_robot(), config=cfg).choose(beliefs(8, 300, np.random.default_rng(2))); "
            "print('numba' in sys.modules)")
    root = str(Path(__file__).resolve().parents[2])
    out = {k: subprocess.run([sys.executable, "-c", code, k], capture_output=True, text=True, cwd=root,
                             check=True).stdout.strip() for k in ("numpy", "fused")}
    assert out == {"numpy": "False", "fused": "True"}
