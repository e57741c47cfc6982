"""Particle filters over a landmark's table position (Sec. 3.2, 3.4.1; Thrun et al. 2008).

The functions work on batches so that the same code serves the visual memory (one real
observation per landmark) and the gaze models (many imagined observations per landmark):
particles have shape (..., J, 2) with J particles of (x, y) in metres.

* `first_look`: a new landmark's cloud, drawn from its first observation's own density: under the
  uniform prior over the table of Sec. 3.4.1 the posterior is p(g | ω) ∝ p(ω | g), the OM's
  Gaussian about ω less the bin's mean offset, truncated to the table.
* `update`: weight(g^j) = p(ω | g^j), draw J particles with replacement with probability
  proportional to weight (low-variance resampling), then regularise ("some noise is added",
  Sec. 3.4.1) by Liu & West's (2001) kernel shrinkage, which keeps the cloud's mean and
  covariance, so that looks add up (`KERNELS`).
* `diffuse`: forgetting, N(0, sd) added to every particle (Sec. 3.4.1, unseen for 1.5 s).
* `spread`: dist(G), the average Euclidean distance of the particles to their mean (Sec. 3.5.1).
"""
from __future__ import annotations

import numpy as np


# The regularisation of the resample step (TrialConfig.jitter, docs/choices.md "Switches"):
#   "shrink"  Liu & West (2001), "Combined parameter and state estimation in simulation-based
#             filtering", Sec. 3.3: x' = a x_r + (1 - a) x̄ + N(0, h² V), x̄ and V the weighted
#             cloud's mean and covariance, a = sqrt(1 - h²): the kernel separates repeated
#             particles and keeps the cloud's mean and covariance (a² V + h² V = V), so a static
#             landmark seen n times converges to the exact posterior (precision adds);
#   "h2"      N(0, h² Σ_OM) added: the OM's shape at Silverman's width (before issue 17);
#   "full"    N(0, Σ_OM) added: Sec. 3.4.1's "noise ... according to the OM" read literally.
# The last two widen the cloud by a fixed amount per look, so looks cannot add up (issue 17).
KERNELS = ("shrink", "h2", "full")


def kernel_scale(n_particles: int, dim: int = 2) -> float:
    """Silverman's bandwidth factor h^2 of the resampling kernel, h = (4 / (J (d + 2)))^(1 / (d + 4))
    (Musso, Oudjane & Le Gland 2001; Liu & West 2001 take h² the same way). J = 300, d = 2: h² = 0.15.
    """
    h = (4.0 / (n_particles * (dim + 2))) ** (1.0 / (dim + 4))
    return h * h


def normal_pair(rng: np.random.Generator, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """Two independent N(0, 1) arrays of `shape`, stacked (2, *shape), by the Box-Muller transform
    (Box & Muller 1958) of one pair of uniforms each: z0 = r cos(2πu2), z1 = r sin(2πu2),
    r = sqrt(-2 ln(1 - u1)).

    The jitter needs exactly two normals per particle (x and y); numpy's ziggurat draws a float32
    normal in 8 ns on this project's machine, the transform of two float32 uniforms in 3 ns
    (160 000 normals: 1.33 vs 0.50 ms, the largest single cost of a gaze decision). In float32 the
    tails are cut at 5.8 sd (u1 resolves 2^-24), which a jitter never reaches in practice.
    `tests/science/test_particle_filter.py` checks moments, independence and a KS test."""
    u = rng.random((2, *shape), dtype=dtype)
    # in place on u (the same ufuncs on the same values as r = sqrt(-2 log1p(-u1)), a = 2π u2,
    # stack([r cos a, r sin a]): the same bits, two fewer arrays of the batch's size)
    r, a = u[0], u[1]
    np.negative(r, out=r)
    np.log1p(r, out=r)
    np.multiply(r, -2.0, out=r)
    np.sqrt(r, out=r)
    np.multiply(a, dtype(2.0 * np.pi) if dtype == np.float32 else 2.0 * np.pi, out=a)
    c = np.cos(a)
    np.sin(a, out=a)
    a *= r
    r *= c
    return u


def jitter_scale(rule: str, n_particles: int) -> float:
    """The factor on the OM covariance of the additive kernels: "h2", h^2 (`kernel_scale`);
    "full", the whole OM covariance (Sec. 3.4.1 read literally). "shrink" adds none of the OM's."""
    if rule not in KERNELS:
        raise ValueError(f"unknown resampling kernel {rule!r}; choose one of {', '.join(KERNELS)}")
    return {"shrink": 0.0, "h2": kernel_scale(n_particles), "full": 1.0}[rule]


def uniform(rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float], n: int) -> np.ndarray:
    """Particles spread uniformly over the table: the prior of a new landmark (Sec. 3.4.1). -> (n, 2)"""
    return np.column_stack([rng.uniform(x[0], x[1], n), rng.uniform(y[0], y[1], n)])


FIRST_LOOK_ROUNDS = 30      # redraws of the particles that fell off the table before clipping


def first_look(rng: np.random.Generator, centre: np.ndarray, cov: np.ndarray, x: tuple[float, float],
               y: tuple[float, float], n: int) -> np.ndarray:
    """A new landmark's cloud after its first observation: the exact posterior, drawn (Sec. 3.4.1).

    Sec. 3.4.1 starts a new landmark uniform over the table and updates it with the observation.
    Uniform prior times p(ω | g) = N(ω - g; μ_b, Σ_b) is N(g; ω - μ_b, Σ_b) truncated to the table,
    so the cloud is drawn from it: weighting J uniform particles instead (one per 16 cm² at J = 300)
    collapses the cloud onto the one or two nearest the observation, about 2 cm from it, with a
    spread that claims certainty it does not have (issue 17). Truncation by rejection: particles
    off the table are redrawn, up to FIRST_LOOK_ROUNDS times; the few left (an observation far
    off the table) are clipped onto its edge.

    centre (..., 2) = ω - μ_b (the OM's mean offset, times the noise factor), cov (..., 2, 2) the
    bin's covariance (times its square) -> (..., n, 2)."""
    centre = np.asarray(centre, dtype=float)
    chol = np.linalg.cholesky(np.asarray(cov, dtype=float))[..., None, :, :]       # (..., 1, 2, 2)
    shape = centre.shape[:-1] + (n, 2)

    def draw(k: int) -> np.ndarray:
        z = rng.standard_normal(shape)
        return centre[..., None, :] + np.einsum("...ij,...j->...i", chol, z)

    out = draw(0)
    lo, hi = np.array([x[0], y[0]]), np.array([x[1], y[1]])
    for k in range(FIRST_LOOK_ROUNDS):
        off = np.any((out < lo) | (out > hi), axis=-1)                              # (..., n)
        if not off.any():
            break
        out = np.where(off[..., None], draw(k + 1), out)
    return np.clip(out, lo, hi)


def normalised_weights(log_weights: np.ndarray) -> np.ndarray:
    """Weights ∝ exp(log p(ω|g)), normalised over the last axis, robust to underflow. (..., J)"""
    lw = log_weights - np.max(log_weights, axis=-1, keepdims=True)        # float32 stays float32
    w = np.exp(lw)
    return w / np.sum(w, axis=-1, keepdims=True)


def resample(rng: np.random.Generator, particles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Low-variance (systematic) resampling with replacement, batched over leading axes.

    Sec. 3.4.1: "a new particle set is formed by drawing particles with replacement from the old
    set with probability proportional to their weight". Each row draws J sorted positions
    (j + u) / J, j = 0..J-1, from one uniform u (Thrun et al. 2008, Table 4.4): every particle is
    drawn with probability proportional to its weight, as a multinomial draw would, and kept
    floor(J w) or ceil(J w) times, so resampling adds as little noise as it can. Each particle's
    count follows from the cdf directly, so no search is needed (about 3.5x faster than
    multinomial draws with a search, for the gaze's 8 x 20 x 500 batch).

    particles (..., J, 2), weights (..., J) summing to 1 -> (..., J, 2). The particles' leading
    axes may be 1 where the weights' are not (one prior, many imagined observations): they
    broadcast, so the prior is never copied per observation.
    """
    return _repeat_drawn(particles, resample_counts(rng, weights), weights.shape)


def resample_counts(rng: np.random.Generator, weights: np.ndarray) -> np.ndarray:
    """How many times `resample` draws each particle: (rows, J) counts, each row summing to J,
    rows = the weights' leading size. The weights need only be proportional to the probabilities
    (>= 0, some > 0 in each row). Particle g^j is drawn once for each position (k + u) / J in
    (cdf_{j-1}, cdf_j], so the counts follow from the cdf directly, without a search."""
    j = weights.shape[-1]
    w = weights.reshape(-1, j)
    rows = w.shape[0]
    cdf = np.cumsum(w, axis=1, dtype=w.dtype)
    cdf *= j / cdf[:, -1:]                      # J x cdf; float32 for the gaze
    cdf += 1 - rng.random((rows, 1)).astype(w.dtype)                        # J cdf - u + 1 > 0
    cdf[:, -1] = j
    upto = cdf.astype(np.int32)
    np.minimum(upto, j, out=upto)
    # positions <= cdf_j: floor(J cdf - u) + 1; the counts are its differences (np.diff, prepend 0)
    counts = np.empty_like(upto)
    counts[:, 0] = upto[:, 0]
    np.subtract(upto[:, 1:], upto[:, :-1], out=counts[:, 1:])
    return counts


def _repeat_drawn(v: np.ndarray, counts: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Each row's values (the last axis of `shape`; v broadcast to it, with any trailing axes of
    its own) repeated as often as `resample_counts` drew them, in order: the resampled rows."""
    tail = v.shape[len(shape):]
    rows = np.broadcast_to(v, (*shape, *tail)).reshape(-1, *tail)
    return np.repeat(rows, counts.ravel(), axis=0).reshape(*shape, *tail)


def update(rng: np.random.Generator, particles: np.ndarray, log_likelihood: np.ndarray,
           kernel: str = "shrink", om_cov: np.ndarray | None = None) -> np.ndarray:
    """One observation update (Sec. 3.4.1): weight by p(ω|g^j), resample, regularise (`KERNELS`).

    particles (..., J, 2); log_likelihood (..., J) = log p(ω | g^j); om_cov (..., 2, 2) the
    observation's OM covariance, which only the additive kernels "h2" and "full" use.
    The particles' leading axes may be 1 where the likelihood's are not (they broadcast).
    """
    x, y = update_xy(rng, particles[..., 0], particles[..., 1], log_likelihood, kernel, om_cov)
    return np.stack([x, y], axis=-1)


def update_xy(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, log_likelihood: np.ndarray,
              kernel: str = "shrink", om_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`update` on the particles' coordinates held apart, x and y (..., J): the layout the gaze's
    look-ahead keeps its (landmarks, observations, J) batch in, where every step then runs over
    contiguous memory. Returns the posterior's (x, y), of the likelihood's shape.

    "shrink" (Liu & West 2001): with the normalised weights w, x̄ = Σ w x and V = Σ w (x - x̄)(x - x̄)ᵀ
    / (1 - Σ w²) of the weighted cloud (the Bayes posterior the resampled cloud is to represent;
    the divisor makes V unbiased for the few effective particles a wide prior leaves), each
    resampled particle becomes a x_r + (1 - a) x̄ + N(0, h² V), a = sqrt(1 - h²), h² =
    `kernel_scale(J)`: mean x̄ and covariance a² V + h² V = V are kept, repeated particles are
    separated. "h2" / "full": x_r + N(0, h² Σ_OM) / N(0, Σ_OM)."""
    w = log_likelihood - np.max(log_likelihood, axis=-1, keepdims=True)
    np.exp(w, out=w)                                                              # ∝ p(ω|g^j), not normalised
    shape = w.shape
    counts = resample_counts(rng, w)
    j = shape[-1]
    if kernel == "shrink":                  # a x_r: the prior scaled before it is repeated (fewer values)
        h2 = kernel_scale(j)
        a = x.dtype.type(np.sqrt(1.0 - h2))
        xr, yr = _repeat_drawn(a * x, counts, shape), _repeat_drawn(a * y, counts, shape)
        z = normal_pair(rng, shape, xr.dtype.type)                                # float32 for the gaze
        return _shrink(x, y, w, xr, yr, z, h2)
    xr, yr = _repeat_drawn(x, counts, shape), _repeat_drawn(y, counts, shape)
    dt = xr.dtype.type
    z = normal_pair(rng, shape, dt)
    if om_cov is None:
        raise ValueError(f"the {kernel!r} kernel adds the OM's noise: pass om_cov")
    cov = np.asarray(om_cov) * jitter_scale(kernel, j)
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(2)).astype(dt)                 # (..., 2, 2) lower
    l00, l10, l11 = (chol[..., i, k][..., None] for i, k in ((0, 0), (1, 0), (1, 1)))
    return xr + l00 * z[0], yr + l10 * z[0] + l11 * z[1]


def weighted_moments(x: np.ndarray, y: np.ndarray, w: np.ndarray):
    """The weighted cloud's mean (x̄, ȳ) and unbiased covariance (vxx, vxy, vyy), each (..., 1), for weights
    w (..., J) ∝ the probabilities and particles x, y broadcast to w's shape. One batched matrix
    product of w with the prior's features (1, x, y, x², xy, y²), centred on the prior's own mean
    so that float32 keeps a tight posterior's variance; the prior's leading axes may be 1 where
    the weights' are not, and the features are then computed once per prior."""
    dt = w.dtype
    x0, y0 = x.mean(axis=-1, keepdims=True), y.mean(axis=-1, keepdims=True)
    xc, yc = (x - x0).astype(dt, copy=False), (y - y0).astype(dt, copy=False)
    f = np.stack([np.ones_like(xc), xc, yc, xc * xc, xc * yc, yc * yc], axis=-1)   # (..., J, 6)
    m = np.matmul(w[..., None, :], f)[..., 0, :]                                     # (..., 6)
    s = m[..., :1]
    m = m[..., 1:] / s
    mx, my = m[..., 0:1], m[..., 1:2]
    # the unbiased (reliability-weights) covariance: Σw (x - x̄)² / (1 - Σw²), w normalised
    c = 1 / np.maximum(1 - np.sum(w * w, axis=-1, keepdims=True) / (s * s), 1e-6)
    vxx = np.maximum(m[..., 2:3] - mx * mx, 0) * c
    vyy = np.maximum(m[..., 4:5] - my * my, 0) * c
    return x0 + mx, y0 + my, vxx, (m[..., 3:4] - mx * my) * c, vyy


def _shrink(x, y, w, axr, ayr, z, h2: float):
    """Liu & West's kernel shrinkage: a x_r + (1 - a) x̄ + N(0, h² V), given the resampled particles
    already scaled by a (axr, ayr (..., J)) and normals z (2, ..., J); in place on axr, ayr, z."""
    dt = axr.dtype.type
    xb, yb, vxx, vxy, vyy = (v.astype(dt, copy=False) for v in weighted_moments(x, y, w))
    a = dt(np.sqrt(1.0 - h2))
    l00 = np.sqrt(dt(h2) * vxx)                                                      # chol(h² V), 2 x 2 by hand
    l10 = np.where(l00 > 0, dt(h2) * vxy / np.where(l00 > 0, l00, 1), 0).astype(dt, copy=False)
    l11 = np.sqrt(np.maximum(dt(h2) * vyy - l10 * l10, 0))
    z0, z1 = z[0], z[1]
    z1 *= l11
    z1 += l10 * z0
    z1 += (1 - a) * yb
    ayr += z1
    z0 *= l00
    z0 += (1 - a) * xb
    axr += z0
    return axr, ayr


def diffuse(rng: np.random.Generator, particles: np.ndarray, sd: float) -> np.ndarray:
    """Forgetting (Sec. 3.4.1): add N(0, sd) per axis to every particle."""
    return particles + rng.normal(0.0, sd, particles.shape)


def mean(particles: np.ndarray) -> np.ndarray:
    """mean(G): the centre of the particle cloud. (..., J, 2) -> (..., 2)"""
    return particles.mean(axis=-2)


def spread(particles: np.ndarray) -> np.ndarray:
    """dist(G) of Sec. 3.5.1: average Euclidean distance to mean(G). (..., J, 2) -> (...)"""
    return np.linalg.norm(particles - mean(particles)[..., None, :], axis=-1).mean(axis=-1)
