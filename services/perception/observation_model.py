"""The observation model OM (Sec. 3.4.1, 4.2): p(omega | g) as binned bivariate Gaussians.

Owns the OM coordinates `geometry`, the binning, the fitted densities of the triangulation
offset omega - true_xy, and their use by the visual memory: `log_likelihood` is the particle
weight p(omega | g^j) of Sec. 3.4.1, `sample` draws the imagined observations of Sec. 3.5, and
`density(..., noise_factor)` is the scaled OM of Sec. 4.2 (mean * f, cov * f^2).

OM coordinates (degrees, metres; robot frame):
  theta_g, phi_g  spherical polar angle (from +z) and azimuth of the fixation point seen from
                  the head (looking at the table centre: theta_g ~ 134 deg here, phi_g = 0);
  theta_o, phi_o  the object's signed vertical (positive up) and horizontal (positive left)
                  angular eccentricity from the line of sight to the fixation point, in the
                  camera frame that `robots.camera.look_at(fixation)` gives (phi_o = 0: looking
                  straight at it), so |phi_o| <= hfov/2, |theta_o| <= vfov/2 inside the image;
  radius_o        eye-to-object distance.
The paper's radius_g is not a coordinate: the OM is "generalised" over it (Sec. 3.4.1).
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.camera import camera_axes, look_at

FORMAT_VERSION = 1
COORDS = ("theta_g", "phi_g", "theta_o", "phi_o", "radius_o")
DATA_DIR = Path(__file__).parent / "data"
DEFAULT_PATH = DATA_DIR / "om-v1.npz"

# 3 x 3 x 3 x 5 x 3 = 405 densities (Sec. 3.4.1). Outer edges document the covered range;
# values outside it fall in the edge bins. Chosen for gazebot (head 0.45 m above the table,
# table x 0.15-0.70, |y| <= 0.45) and FoVs up to 60 x 40: the table centre is the middle
# theta_g / phi_g bin, the central phi_o bin is |phi_o| < 6 deg (the flat part of the acuity).
DEFAULT_EDGES: dict[str, np.ndarray] = {
    "theta_g": np.array([110.0, 126.0, 140.0, 165.0]),
    "phi_g": np.array([-75.0, -20.0, 20.0, 75.0]),
    "theta_o": np.array([-20.0, -7.0, 7.0, 20.0]),
    "phi_o": np.array([-30.0, -18.0, -6.0, 6.0, 18.0, 30.0]),
    "radius_o": np.array([0.40, 0.56, 0.70, 1.00]),
}
MIN_COUNT = 20          # a bin with fewer samples borrows the fit of the nearest filled bin
COV_FLOOR = 1e-8        # m^2 added to each variance so every covariance is positive definite


def geometry(head_pos, fixation_xyz, object_xyz) -> np.ndarray:
    """OM coordinates (..., 5) = (theta_g, phi_g, theta_o, phi_o, radius_o); inputs (..., 3)."""
    head = np.asarray(head_pos, float)
    g = np.asarray(fixation_xyz, float) - head
    o = np.asarray(object_xyz, float) - head
    g, o = np.broadcast_arrays(g, o)
    theta_g = np.degrees(np.arctan2(np.hypot(g[..., 0], g[..., 1]), g[..., 2]))
    phi_g = np.degrees(np.arctan2(g[..., 1], g[..., 0]))
    pan, tilt = look_at(np.zeros(3), g)
    f, r, d = camera_axes(pan, tilt)
    zc = np.sum(o * f, axis=-1)
    phi_o = np.degrees(np.arctan2(-np.sum(o * r, axis=-1), zc))
    theta_o = np.degrees(np.arctan2(-np.sum(o * d, axis=-1), zc))
    radius_o = np.linalg.norm(o, axis=-1)
    return np.stack([theta_g, phi_g, theta_o, phi_o, radius_o], axis=-1)


@dataclass(frozen=True, eq=False)
class ObservationModel:
    """Binned bivariate Gaussians of the offset omega - true_xy (Sec. 3.4.1).

    edges: coordinate name -> bin edges (n+1,); mean (n_bins, 2) m; cov (n_bins, 2, 2) m^2;
    count (n_bins,) samples that fell in each bin (a bin below MIN_COUNT uses the fit of
    meta["borrowed_from"][bin]); meta: version, provenance, robot, range_mode, params.
    Bins are flattened in C order over COORDS.
    """
    edges: dict[str, np.ndarray]
    mean: np.ndarray
    cov: np.ndarray
    count: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        shape = tuple(len(self.edges[c]) - 1 for c in COORDS)
        n = int(np.prod(shape))
        if self.mean.shape != (n, 2) or self.cov.shape != (n, 2, 2) or self.count.shape != (n,):
            raise ValueError(f"OM arrays do not match {n} bins: mean {self.mean.shape}, "
                             f"cov {self.cov.shape}, count {self.count.shape}")
        # cached for the hot path (unit noise factor; scaled on use)
        a, b, c = self.cov[:, 0, 0], self.cov[:, 0, 1], self.cov[:, 1, 1]
        det = a * c - b * b
        if np.any(det <= 0):
            raise ValueError("OM covariances must be positive definite")
        inv = np.stack([np.stack([c, -b], -1), np.stack([-b, a], -1)], -2) / det[:, None, None]
        object.__setattr__(self, "_shape", shape)
        object.__setattr__(self, "_inv", inv)
        object.__setattr__(self, "_logdet", np.log(det))
        object.__setattr__(self, "_chol", np.linalg.cholesky(self.cov))

    @property
    def shape(self) -> tuple[int, ...]:
        """Bins per coordinate, in COORDS order."""
        return self._shape

    @property
    def n_bins(self) -> int:
        return len(self.count)

    def bins(self, geometry: np.ndarray) -> np.ndarray:
        """Flat bin index (...) of OM coordinates (..., 5); outside values clip to edge bins."""
        g = np.asarray(geometry, float)
        idx = [np.searchsorted(self.edges[c][1:-1], g[..., k], side="right") for k, c in enumerate(COORDS)]
        return np.ravel_multi_index(idx, self._shape)

    def density(self, bins, noise_factor: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(mean (..., 2), cov (..., 2, 2)) of bins (...), scaled by the noise factor (Sec. 4.2)."""
        b = np.asarray(bins)
        f = float(noise_factor)
        return self.mean[b] * f, self.cov[b] * f * f

    def precision(self, bins, noise_factor: float = 1.0) -> np.ndarray:
        """Σ_b⁻¹ (..., 2, 2) of bins (...), of the OM scaled by the noise factor (Sec. 4.2): the
        inverse `log_likelihood` weighs with (services/gaze/fused.py's kernels take it whole)."""
        f = float(noise_factor)
        return self._inv[np.asarray(bins)] / (f * f)

    def log_likelihood(self, omega, particles, bins, noise_factor: float = 1.0) -> np.ndarray:
        """log p(omega | g^j) = log N(omega - g^j; mean_b, cov_b) (Sec. 3.4.1), -> (..., P).

        omega (..., 2) one observation per leading index, particles (..., P, 2), bins (...)."""
        f = float(noise_factor)
        if f <= 0:
            raise ValueError(f"noise_factor must be > 0, got {noise_factor}")
        b = np.asarray(bins)
        particles = np.asarray(particles)
        dt = np.float32 if particles.dtype == np.float32 else np.float64    # the gaze's batch stays float32
        particles = particles.astype(dt, copy=False)
        # the observation's offset from each particle, less the bin's mean offset: (..., P, 2)
        centre = (np.asarray(omega, float) - self.mean[b] * f).astype(dt)
        e0 = centre[..., 0, None] - particles[..., 0]
        e1 = centre[..., 1, None] - particles[..., 1]
        inv = (self._inv[b] / (f * f)).astype(dt)                           # (..., 2, 2)
        i00, i01, i10, i11 = (inv[..., i, j, None] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
        logdet = (self._logdet[b] + 4.0 * np.log(f))[..., None].astype(dt)
        # m = e0 (i00 e0 + i01 e1) + e1 (i10 e0 + i11 e1), then -m/2 - logdet/2 - log 2π: the same
        # operations in the same order, in place over two arrays of the batch's size
        m = i00 * e0
        t = i01 * e1
        m += t
        m *= e0
        np.multiply(i10, e0, out=t)
        np.multiply(i11, e1, out=e0)
        t += e0
        t *= e1
        m += t
        m *= -0.5
        m -= 0.5 * logdet
        m -= dt(np.log(2 * np.pi))
        return m

    def sample(self, rng: np.random.Generator, true_xy, bins, n: int, noise_factor: float = 1.0) -> np.ndarray:
        """Imagined observations (..., n, 2) of landmarks at true_xy (..., 2) seen in bins (...)."""
        f = float(noise_factor)
        b = np.asarray(bins)
        xy = np.asarray(true_xy, float)
        z = rng.standard_normal(xy.shape[:-1] + (n, 2))
        L = self._chol[b][..., None, :, :] * f                             # (..., 1, 2, 2)
        noise = np.einsum("...ij,...j->...i", L, z)
        return xy[..., None, :] + (self.mean[b] * f)[..., None, :] + noise

    def save(self, path: str | Path) -> None:
        """Write the OM as .npz (format version and meta JSON inside)."""
        arrays = {f"edges_{c}": np.asarray(self.edges[c], float) for c in COORDS}
        np.savez_compressed(Path(path), format_version=np.array(FORMAT_VERSION), mean=self.mean,
                            cov=self.cov, count=self.count, meta=np.array(json.dumps(self.meta)),
                            **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "ObservationModel":
        """Read an OM written by `save`; a wrong format version or missing array is an error."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                version = int(z["format_version"])
                if version != FORMAT_VERSION:
                    raise ValueError(f"{path}: OM format version {version}, this code reads {FORMAT_VERSION}")
                return cls(edges={c: z[f"edges_{c}"] for c in COORDS}, mean=z["mean"], cov=z["cov"],
                           count=z["count"], meta=json.loads(str(z["meta"])))
        except FileNotFoundError:
            raise FileNotFoundError(f"observation model {path} does not exist; "
                                    "make it with `gazelab learn om`") from None
        except KeyError as e:
            raise ValueError(f"{path} is not an OM file (missing {e})") from None

    @classmethod
    def fit(cls, geometry: np.ndarray, offsets: np.ndarray, edges: dict[str, np.ndarray] | None = None,
            meta: dict | None = None, min_count: int = MIN_COUNT) -> "ObservationModel":
        """Bin samples by their OM coordinates and fit each bin's Gaussian; see `fit`."""
        return fit(geometry, offsets, edges, meta, min_count)


def fit(geometry: np.ndarray, offsets: np.ndarray, edges: dict[str, np.ndarray] | None = None,
        meta: dict | None = None, min_count: int = MIN_COUNT) -> ObservationModel:
    """Fit the OM: bin samples (geometry (N, 5), offsets omega - true_xy (N, 2)) and fit each
    bin's mean and covariance (maximum likelihood, + COV_FLOOR on the diagonal).

    A bin with fewer than min_count samples takes the fit of the nearest bin that has enough
    (Euclidean distance in bin-index space, ties to the lowest flat index); meta["borrowed_from"]
    lists, per bin, the bin whose fit it uses (itself if filled)."""
    edges = {c: np.asarray((edges or DEFAULT_EDGES)[c], float) for c in COORDS}
    geometry = np.asarray(geometry, float)
    offsets = np.asarray(offsets, float)
    if geometry.ndim != 2 or geometry.shape[1] != 5 or offsets.shape != (len(geometry), 2):
        raise ValueError(f"fit needs geometry (N, 5) and offsets (N, 2), got {geometry.shape}, {offsets.shape}")
    shape = tuple(len(edges[c]) - 1 for c in COORDS)
    n = int(np.prod(shape))
    idx = [np.searchsorted(edges[c][1:-1], geometry[:, k], side="right") for k, c in enumerate(COORDS)]
    b = np.ravel_multi_index(idx, shape)
    count = np.bincount(b, minlength=n)
    s = np.zeros((n, 2))
    np.add.at(s, b, offsets)
    ss = np.zeros((n, 2, 2))
    np.add.at(ss, b, offsets[:, :, None] * offsets[:, None, :])
    filled = count >= max(int(min_count), 2)
    if not filled.any():
        raise ValueError(f"no OM bin has {min_count} samples; give fit more data")
    mean = np.zeros((n, 2))
    cov = np.zeros((n, 2, 2))
    c = count[filled][:, None]
    mean[filled] = s[filled] / c
    cov[filled] = ss[filled] / c[:, :, None] - mean[filled][:, :, None] * mean[filled][:, None, :]
    cov[filled] += COV_FLOOR * np.eye(2)
    # borrow for the sparse bins
    grid = np.stack(np.unravel_index(np.arange(n), shape), axis=-1).astype(float)  # (n, 5)
    src = np.flatnonzero(filled)
    d2 = np.sum((grid[:, None, :] - grid[None, src, :]) ** 2, axis=-1)             # (n, n_filled)
    borrowed_from = src[np.argmin(d2, axis=1)]
    mean, cov = mean[borrowed_from], cov[borrowed_from]
    meta = dict(meta or {})
    meta.update(format_version=FORMAT_VERSION, n_samples=int(len(offsets)), min_count=int(min_count),
                n_filled=int(filled.sum()), borrowed_from=[int(v) for v in borrowed_from],
                edges={k: [float(x) for x in v] for k, v in edges.items()})
    return ObservationModel(edges=edges, mean=mean, cov=cov, count=count.astype(np.int64), meta=meta)


def shipped_path(range_mode: str = "support_plane") -> Path:
    """The shipped OM for a perception range mode: om-v1.npz (support plane), om-belief-v1.npz."""
    return DEFAULT_PATH if range_mode == "support_plane" else DEFAULT_PATH.with_name("om-belief-v1.npz")


@functools.lru_cache(maxsize=4)
def default_model(range_mode: str = "support_plane") -> ObservationModel:
    """The shipped OM learnt through the same range mode as perception uses (loaded once)."""
    om = ObservationModel.load(shipped_path(range_mode))
    made = om.meta.get("range_mode", range_mode)
    if made != range_mode:
        raise ValueError(f"{shipped_path(range_mode)} was learnt with range_mode {made!r}, not {range_mode!r}")
    return om
