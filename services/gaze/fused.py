"""Fused look-ahead kernels (TrialConfig.lookahead_kernel = "fused"; off by default).

The look-ahead of Sec. 3.5.1 imagines O observations of each of L landmarks and updates a copy of
each cloud of J particles with each (Sec. 3.4.1's particle filter update). The numpy path
(`LookAhead.imagine` with `particle_filter.update_xy`, then `Imagined.mean`, `within`, `spread`)
runs each step over the whole (L, O, J) batch in turn; here one compiled pass per (landmark,
observation) row does all of them while the row's J particles sit in cache, building no
(L, O, J) temporaries but the posterior itself:

  1. log p(ω | g^j) up to its constant, the OM's Gaussian (`ObservationModel.log_likelihood`:
     -(e Σ⁻¹ e)/2, e = ω - μ_b - g^j); the constant -(log|Σ| + 2 log 2π)/2 cancels in the
     normalisation, as the maximum subtracted before exp does;
  2. the weights w_j ∝ exp(.) and, in the same pass, the weighted cloud's mean and unbiased
     covariance (`particle_filter.weighted_moments`, centred on the prior's mean);
  3. low-variance (systematic) resampling (Thrun et al. 2008, Table 4.4; `resample_counts`: the
     particle g^j is kept once for each position (k + u) / J in (cdf_{j-1}, cdf_j]) and, as each
     copy is written, Liu & West's (2001) kernel shrinkage a g_r + (1 - a) ḡ + N(0, h² V)
     (`particle_filter._shrink`) with Box-Muller normals (`particle_filter.normal_pair`);
  4. what the strategies then read of the row: the posterior's mean, its spread dist(G) (Eq. 3)
     and the share of it within the landmark's success radius of that mean (Eq. 2, 4).
The "weighted" imagined update (the Bayes posterior kept as the prior's particles with their
weights, not resampled) is fused the same way: steps 1, 2 and 4 with weighted sums.

Random numbers: the component's own numpy Generator draws them, in the same calls and the same
order as the numpy path (one uniform per row for the resampling, two float32 uniforms per
posterior particle for the normals), and the kernels transform them: one seeded generator per
component, the same seed gives the same output, and the same particles are drawn with the same
normals as on the numpy path. The arithmetic is float32 over the particles as there (the
moments' sums in float64); exp, log, sin and cos are polynomials within 1e-7 (`_exp_into`,
`_log_into`, `_cos_sin_2pi`), so that LLVM vectorises the loops (a libm call would keep them
scalar), and fastmath lets it reorder the sums. None of that reproduces numpy's SIMD functions
and pairwise sums bit for bit, so a trial's event log differs from the numpy path's: hence a
switch, off by default (docs/choices.md, docs/results.md). Single-threaded, as the numpy path.

numba is imported only here, and this module only when the switch is on (`LookAhead.__init__`).
The kernels have explicit signatures, so they are compiled when this module is first imported
(the gaze service's start, not its first decision) and cached on disk (`cache=True`: beside this
file, else numba's user-wide cache dir, or NUMBA_CACHE_DIR); where no cache dir is writable (a
read-only image) they compile in memory instead, each time a process imports them.
"""
from __future__ import annotations

import math
import warnings

import numba
import numpy as np

_F32_3 = numba.float32[:, :, ::1]          # C-contiguous: the loops over J run over contiguous memory
_F32_2 = numba.float32[:, ::1]
_F32_1 = numba.float32[::1]
_F32_4 = numba.float32[:, :, :, ::1]

RESAMPLED_SIG = numba.void(_F32_2, _F32_2, _F32_2, _F32_2, _F32_2, _F32_1, _F32_2, _F32_4, numba.float64,
                           _F32_3, _F32_3, _F32_3, _F32_2, _F32_2)
WEIGHTED_SIG = numba.void(_F32_2, _F32_2, _F32_2, _F32_2, _F32_2, _F32_1, _F32_3, _F32_3, _F32_2, _F32_2)


def _jit(sig):
    """njit with the signature, cached on disk where numba finds a writable cache dir; compiled in
    memory where it does not (numba refuses cache=True at decoration when no locator can write)."""
    def wrap(fn):
        try:
            return numba.njit(sig, cache=True, nogil=True, fastmath=True, error_model="numpy")(fn)
        except RuntimeError as e:                      # "cannot cache function ...: no locator available"
            warnings.warn(f"fused look-ahead kernels compile uncached: {e}", RuntimeWarning, stacklevel=2)
            return numba.njit(sig, cache=False, nogil=True, fastmath=True, error_model="numpy")(fn)
    return wrap


_LOG2E = np.float32(1.4426950408889634)
_LN2 = np.float32(0.6931471805599453)
_LN2_HI = np.float32(0.693359375)            # Cody & Waite's split of ln 2: k ln2_hi is exact
_LN2_LO = np.float32(-2.12194440e-4)
_SQRT2 = np.float32(1.4142135623730951)


@numba.njit(inline="always", fastmath=True)
def _exp_into(v, out, bits):
    """out = exp(v) for v (J,) <= 0, vectorised: exp(v) = 2^k e^g, k = round(v log2 e), g = v - k ln 2
    (Cody & Waite), e^g by its Taylor polynomial to g^7 (|g| <= ln2 / 2: within 1e-8), 2^k made
    as a float's bits in `bits` (int32, J). Below -87 (exp < 1.6e-38) a weight is taken at exp(-87)."""
    fb = bits.view(np.float32)
    for j in range(v.shape[0]):
        x = max(v[j], np.float32(-87.0))
        k = np.float32(math.floor(x * _LOG2E + np.float32(0.5)))
        g = (x - k * _LN2_HI) - k * _LN2_LO
        out[j] = np.float32(1.0) + g * (np.float32(1.0) + g * (np.float32(1 / 2) + g * (np.float32(1 / 6) + g * (
            np.float32(1 / 24) + g * (np.float32(1 / 120) + g * (np.float32(1 / 720) + g * np.float32(1 / 5040)))))))
        bits[j] = (np.int32(k) + np.int32(127)) << np.int32(23)
    for j in range(v.shape[0]):
        out[j] *= fb[j]


@numba.njit(inline="always", fastmath=True)
def _log_into(v, out, bits):
    """out = log(v) for normal floats v (J,) > 0, vectorised: v = 2^e m with m in [√½, √2) read from
    v's bits, log m = 2 atanh(s), s = (m - 1)/(m + 1), by its series to s^9 (|s| <= 0.172: within 1e-8)."""
    vb = v.view(np.int32)
    mf = bits.view(np.float32)
    for j in range(v.shape[0]):
        b = vb[j]
        out[j] = np.float32((b >> np.int32(23)) - np.int32(127))
        bits[j] = (b & np.int32(0x007FFFFF)) | np.int32(0x3F800000)
    for j in range(v.shape[0]):
        m = mf[j]
        big = m > _SQRT2
        m = m * np.float32(0.5) if big else m
        e = out[j] + (np.float32(1.0) if big else np.float32(0.0))
        t = (m - np.float32(1.0)) / (m + np.float32(1.0))
        t2 = t * t
        out[j] = e * _LN2 + np.float32(2.0) * t * (np.float32(1.0) + t2 * (np.float32(1 / 3) + t2 * (
            np.float32(1 / 5) + t2 * (np.float32(1 / 7) + t2 * np.float32(1 / 9)))))


@numba.njit(inline="always", fastmath=True)
def _cos_sin_2pi(u):
    """(cos 2πu, sin 2πu) for u in [0, 1): quarter-turn reduction, 2πu = k π/2 + t with |t| <= π/4,
    and the Taylor polynomials of sin t (to t⁹) and cos t (to t⁸), within 1e-7: no libm call, so
    the loop that calls it is vectorised (the normals' cost in `normal_pair` is its sin and cos)."""
    v = np.float32(4.0) * u
    k = np.float32(math.floor(v + np.float32(0.5)))                    # 0..4, 4 the same as 0
    t = (v - k) * np.float32(math.pi / 2)
    t2 = t * t
    s = t * (np.float32(1.0) + t2 * (np.float32(-1 / 6) + t2 * (np.float32(1 / 120) + t2 * (
        np.float32(-1 / 5040) + t2 * np.float32(1 / 362880)))))
    c = np.float32(1.0) + t2 * (np.float32(-0.5) + t2 * (np.float32(1 / 24) + t2 * (
        np.float32(-1 / 720) + t2 * np.float32(1 / 40320))))
    odd = (k == np.float32(1.0)) | (k == np.float32(3.0))
    sn = c if odd else s
    cs = s if odd else c
    sn = -sn if ((k == np.float32(2.0)) | (k == np.float32(3.0))) else sn
    cs = -cs if ((k == np.float32(1.0)) | (k == np.float32(2.0))) else cs
    return cs, sn


@numba.njit(inline="always", fastmath=True)
def _weights_into(w, c0, c1, xl, yl, i00, i01, i10, i11, bits):
    """A row's unnormalised weights into w (J,): exp(q_j - max q), q_j = -(e_j' Σ⁻¹ e_j) / 2 the OM's
    log-likelihood up to its constant, e_j = (c0, c1) - (x_j, y_j) and c = ω - μ_b (Sec. 3.4.1)."""
    J = w.shape[0]
    for j in range(J):
        e0 = c0 - xl[j]
        e1 = c1 - yl[j]
        w[j] = np.float32(-0.5) * (e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1))
    qmax = w[0]
    for j in range(J):
        qmax = max(qmax, w[j])
    for j in range(J):
        w[j] -= qmax
    _exp_into(w, w, bits)


@_jit(RESAMPLED_SIG)
def _resampled(x, y, cx, cy, inv, r2, u_res, u_norm, h2, out_x, out_y, stats_mean, within, spread):
    """The resampled imagined update of every row, with its mean, within and spread (module doc).

    x, y (L, J) the priors; cx, cy (L, O) each observation less its bin's mean offset (ω - μ_b);
    inv (L, 4) the bin's Σ⁻¹ (00, 01, 10, 11); r2 (L,) the squared success radius; u_res (L, O) the
    resampling uniforms; u_norm (2, L, O, J) the normals' uniforms; h2 Silverman's h².
    Out: out_x, out_y (L, O, J) the posteriors; stats_mean (L, O, 2); within, spread (L, O)."""
    L, J = x.shape
    O = cx.shape[1]
    a = np.float32(math.sqrt(1.0 - h2))
    one_a = np.float32(1.0) - a
    w = np.empty(J, np.float32)
    xc = np.empty(J, np.float32)
    yc = np.empty(J, np.float32)
    ax = np.empty(J, np.float32)
    ay = np.empty(J, np.float32)
    idx = np.empty(J, np.uint64)
    mark = np.empty(J + 1, np.int64)
    rad = np.empty(J, np.float32)
    gx = np.empty(J, np.float32)
    gy = np.empty(J, np.float32)
    bits = np.empty(J, np.int32)
    for l in range(L):
        sx = 0.0
        sy = 0.0
        xl = x[l]
        yl = y[l]
        for j in range(J):
            sx += xl[j]
            sy += yl[j]
        x0 = np.float32(sx / J)
        y0 = np.float32(sy / J)
        for j in range(J):
            xc[j] = xl[j] - x0
            yc[j] = yl[j] - y0
            ax[j] = a * xl[j]
            ay[j] = a * yl[j]
        i00, i01, i10, i11 = inv[l, 0], inv[l, 1], inv[l, 2], inv[l, 3]
        for o in range(O):
            # 1: the weights, exp of the log-likelihood less its row maximum
            _weights_into(w, cx[l, o], cy[l, o], xl, yl, i00, i01, i10, i11, bits)
            # 2: the weighted cloud's moments
            s = 0.0
            s2 = 0.0
            mx = 0.0
            my = 0.0
            mxx = 0.0
            mxy = 0.0
            myy = 0.0
            for j in range(J):
                wj = w[j]
                s += wj
                s2 += wj * wj
                wx = wj * xc[j]
                wy = wj * yc[j]
                mx += wx
                my += wy
                mxx += wx * xc[j]
                mxy += wx * yc[j]
                myy += wy * yc[j]
            mx /= s
            my /= s
            c = 1.0 / max(1.0 - s2 / (s * s), 1e-6)
            vxx = max(mxx / s - mx * mx, 0.0) * c
            vyy = max(myy / s - my * my, 0.0) * c
            vxy = (mxy / s - mx * my) * c
            l00 = np.float32(math.sqrt(h2 * vxx))
            l10 = np.float32(h2 * vxy / l00) if l00 > 0 else np.float32(0.0)
            l11 = np.float32(math.sqrt(max(h2 * vyy - l10 * l10, 0.0)))
            bx = one_a * np.float32(x0 + mx)
            by = one_a * np.float32(y0 + my)
            # 3: systematic resampling: idx[p], the particle position p draws, is the number of
            # particles whose last position (upto_j = floor(J cdf_j - u) + 1) is <= p, counted
            # without a branch (a mark at each upto_j, summed)
            scale = J / s
            shift = 1.0 - u_res[l, o]
            for p in range(J + 1):
                mark[p] = 0
            cum = 0.0
            for j in range(J - 1):
                cum += w[j]
                mark[min(int(cum * scale + shift), J)] += 1
            acc = 0
            for p in range(J):
                acc += mark[p]
                idx[p] = acc
            # ... and its copy shrunk (Liu & West) with a Box-Muller pair
            u0 = u_norm[0, l, o]
            u1 = u_norm[1, l, o]
            for p in range(J):
                rad[p] = np.float32(1.0) - u0[p]
            _log_into(rad, rad, bits)
            for p in range(J):
                rad[p] = math.sqrt(np.float32(-2.0) * rad[p])
            for p in range(J):                        # the gather apart: the loop below is vectorised
                gx[p] = ax[idx[p]]
                gy[p] = ay[idx[p]]
            ox = out_x[l, o]
            oy = out_y[l, o]
            px = np.float32(0.0)
            py = np.float32(0.0)
            for p in range(J):                        # vectorised
                cs, sn = _cos_sin_2pi(u1[p])
                z0 = rad[p] * cs
                z1 = rad[p] * sn
                vx = gx[p] + (l00 * z0 + bx)
                vy = gy[p] + ((l11 * z1 + l10 * z0) + by)
                ox[p] = vx
                oy[p] = vy
                px += vx
                py += vy
            # 4: mean, spread and success probability of the posterior
            mxp = px / np.float32(J)
            myp = py / np.float32(J)
            stats_mean[l, o, 0] = mxp
            stats_mean[l, o, 1] = myp
            inside = np.float32(0.0)
            dsum = np.float32(0.0)
            rr = r2[l]
            for p in range(J):
                dx = ox[p] - mxp
                dy = oy[p] - myp
                d2 = dx * dx + dy * dy
                inside += np.float32(1.0) if d2 <= rr else np.float32(0.0)
                dsum += math.sqrt(d2)
            within[l, o] = inside / np.float32(J)
            spread[l, o] = dsum / np.float32(J)


@_jit(WEIGHTED_SIG)
def _weighted(x, y, cx, cy, inv, r2, weights, stats_mean, within, spread):
    """The weighted imagined update of every row: normalised weights (L, O, J) of the prior's
    particles, the weighted mean (L, O, 2), within and spread (L, O); arguments as `_resampled`."""
    L, J = x.shape
    O = cx.shape[1]
    bits = np.empty(J, np.int32)
    for l in range(L):
        xl = x[l]
        yl = y[l]
        i00, i01, i10, i11 = inv[l, 0], inv[l, 1], inv[l, 2], inv[l, 3]
        rr = r2[l]
        for o in range(O):
            wr = weights[l, o]
            _weights_into(wr, cx[l, o], cy[l, o], xl, yl, i00, i01, i10, i11, bits)
            s = 0.0
            for j in range(J):
                s += wr[j]
            inv_s = np.float32(1.0 / s)
            mx = 0.0
            my = 0.0
            for j in range(J):
                wj = wr[j] * inv_s
                wr[j] = wj
                mx += wj * xl[j]
                my += wj * yl[j]
            mxf = np.float32(mx)
            myf = np.float32(my)
            stats_mean[l, o, 0] = mxf
            stats_mean[l, o, 1] = myf
            inside = 0.0
            dsum = 0.0
            for j in range(J):
                dx = xl[j] - mxf
                dy = yl[j] - myf
                d2 = dx * dx + dy * dy
                wj = wr[j]
                inside += wj if d2 <= rr else np.float32(0.0)
                dsum += wj * math.sqrt(d2)
            within[l, o] = inside
            spread[l, o] = dsum


def _f32(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.float32)


def resampled(rng: np.random.Generator, x, y, centre, inv, radius, h2: float):
    """`_resampled` on numpy arrays, its uniforms drawn from `rng` as the numpy path draws them
    (`particle_filter.resample_counts`, then `normal_pair`). x, y (L, J); centre (L, O, 2) = ω - μ_b;
    inv (L, 2, 2); radius (L,) m. -> (out_x, out_y (L, O, J), mean (L, O, 2), within, spread (L, O))."""
    x, y = _f32(x), _f32(y)
    L, J = x.shape
    O = centre.shape[1]
    u_res = rng.random((L * O, 1)).astype(np.float32).reshape(L, O)
    u_norm = rng.random((2, L, O, J), dtype=np.float32)
    out_x, out_y = np.empty((L, O, J), np.float32), np.empty((L, O, J), np.float32)
    mean, within, spread = np.empty((L, O, 2), np.float32), np.empty((L, O), np.float32), np.empty((L, O), np.float32)
    r = np.asarray(radius, dtype=np.float64)
    _resampled(x, y, _f32(centre[..., 0]), _f32(centre[..., 1]), _f32(np.reshape(inv, (L, 4))), _f32(r * r),
               u_res, u_norm, float(h2), out_x, out_y, mean, within, spread)
    return out_x, out_y, mean, within, spread


def weighted(x, y, centre, inv, radius):
    """`_weighted` on numpy arrays (no random numbers). -> (weights (L, O, J), mean (L, O, 2), within, spread (L, O))."""
    x, y = _f32(x), _f32(y)
    L, J = x.shape
    O = centre.shape[1]
    weights = np.empty((L, O, J), np.float32)
    mean, within, spread = np.empty((L, O, 2), np.float32), np.empty((L, O), np.float32), np.empty((L, O), np.float32)
    r = np.asarray(radius, dtype=np.float64)
    _weighted(x, y, _f32(centre[..., 0]), _f32(centre[..., 1]), _f32(np.reshape(inv, (L, 4))), _f32(r * r),
              weights, mean, within, spread)
    return weights, mean, within, spread
