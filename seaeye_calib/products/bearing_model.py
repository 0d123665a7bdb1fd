"""A compact bearing model: relative bearing as a rational function of the pixel, with its max error.

For systems that want a formula instead of a W×H map. With normalised pixel coordinates
x = (u − cx) / W and y = (v − cy) / H (cx, cy: the lens's principal point),

    bearing_deg(u, v) = degrees(atan2(P(x, y), Q(x, y))),
    P = Σ_k p_k x^{i_k} y^{j_k}  (i + j ≤ degree),   Q = 1 + Σ_k q_k x^{i_k} y^{j_k}  (1 ≤ i + j ≤ degree).

Why rational: for a pinhole camera pitched by θ, tan(bearing) = x' / (cos θ − y' sin θ) exactly, a
ratio of polynomials; lens distortion adds smooth polynomial corrections. A plain polynomial of
the bearing needs far more terms for the same error (degree 7: 0.3° on the thesis camera, against
0.001° for this form). Fitted by linear least squares on P − tan(b)·(Q − 1) = tan(b) over the pixels
that see the sea (where a bearing is used with a range). The degree is the smallest, up to
``max_degree``, whose maximum error over those pixels is within ``tolerance_deg``; the model states
that maximum error (and the RMS), measured on every such pixel, so a user knows what the formula
costs against the map.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from seaeye_calib.nav.geodesy import wrap180


def _exponents(degree, *, constant=True):
    return tuple((i, t - i) for t in range(0 if constant else 1, degree + 1) for i in range(t, -1, -1))


def _poly(x, y, exps, coef):
    """Σ c_k x^i y^j, accumulated from cached powers (no (N, K) matrix: fast on whole images)."""
    deg = max((i + j for i, j in exps), default=0)
    xp, yp = [np.ones_like(x)], [np.ones_like(y)]
    for _ in range(deg):
        xp.append(xp[-1] * x)
        yp.append(yp[-1] * y)
    out = np.zeros_like(x)
    for (i, j), c in zip(exps, coef):
        out += c * (xp[i] * yp[j])
    return out


def _poly_grid(xs, ys, exps, coef):
    """Σ c_k x^i y^j on the grid ys × xs (H×W): Σ_j y^j A_j(x), one matrix product.

    On a whole image x depends only on the column and y only on the row, so the polynomial is a
    (H, d+1) @ (d+1, W) product: ~50× fewer operations than evaluating every pixel's monomials.
    """
    deg = max((i + j for i, j in exps), default=0)
    dtype = np.result_type(xs, ys, np.asarray(coef))   # (np.vander alone promotes float32 to float64)
    X = np.vander(xs, deg + 1, increasing=True).astype(dtype, copy=False)  # (W, d+1)
    Y = np.vander(ys, deg + 1, increasing=True).astype(dtype, copy=False)  # (H, d+1)
    C = np.zeros((deg + 1, deg + 1), dtype)
    for (i, j), c in zip(exps, coef):
        C[j, i] += c
    return Y @ (C @ X.T)


@dataclass(frozen=True)
class BearingModel:
    degree: int
    p: tuple[float, ...]   # coefficients of P, exponents _exponents(degree)
    q: tuple[float, ...]   # coefficients of Q − 1, exponents _exponents(degree, constant=False)
    cx: float
    cy: float
    width: int
    height: int
    max_error_deg: float
    rms_error_deg: float
    offset_deg: float = 0.0   # the bearing the rational part is relative to (a camera facing aft: ~180)

    def __call__(self, u, v):
        """Bearing (deg, in (−180, 180]) at pixels u, v (arrays broadcast)."""
        x = (np.asarray(u, float) - self.cx) / self.width
        y = (np.asarray(v, float) - self.cy) / self.height
        P = _poly(x, y, _exponents(self.degree), self.p)
        Q = 1.0 + _poly(x, y, _exponents(self.degree, constant=False), self.q)
        b = np.degrees(np.arctan2(P, Q))
        return wrap180(b + self.offset_deg) if self.offset_deg else b

    def to_dict(self) -> dict:
        return {"kind": "rational2d",
                "formula": "bearing_deg = offset_deg + degrees(atan2(P, Q)), wrapped to (-180, 180]; "
                           "x = (u - cx) / width, y = (v - cy) / height; "
                           "P = sum_k p[k] * x**i_k * y**j_k over p_exponents; "
                           "Q = 1 + sum_k q[k] * x**i_k * y**j_k over q_exponents",
                "degree": self.degree, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height,
                "p_exponents": [list(e) for e in _exponents(self.degree)], "p": list(self.p),
                "q_exponents": [list(e) for e in _exponents(self.degree, constant=False)], "q": list(self.q),
                "offset_deg": self.offset_deg,
                "max_error_deg": self.max_error_deg, "rms_error_deg": self.rms_error_deg,
                "fitted_over": "pixels below the horizon (that see the sea)"}

    @staticmethod
    def from_dict(d: dict) -> "BearingModel":
        return BearingModel(degree=int(d["degree"]), p=tuple(float(c) for c in d["p"]),
                            q=tuple(float(c) for c in d["q"]), cx=float(d["cx"]), cy=float(d["cy"]),
                            width=int(d["width"]), height=int(d["height"]),
                            max_error_deg=float(d["max_error_deg"]), rms_error_deg=float(d["rms_error_deg"]),
                            offset_deg=float(d.get("offset_deg", 0.0)))


def offset_for(bearings_deg) -> float:
    """The bearing a model is made relative to: 0 for a camera looking within ±45° of the bow (the
    forward cameras' formulas stay as they were), else the sea's circular mean bearing, whole
    degrees (tan b is finite only within ±90° of it: a camera facing aft or to the side)."""
    b = np.radians(np.asarray(bearings_deg, float))
    b = b[np.isfinite(b)]
    if b.size == 0:
        return 0.0
    m = float(np.degrees(np.arctan2(np.mean(np.sin(b)), np.mean(np.cos(b)))))
    return 0.0 if abs(m) <= 45.0 else float(wrap180(np.round(m)))


def usable_pixels(bearing_deg: np.ndarray, mask: np.ndarray, offset_deg: float = 0.0) -> np.ndarray:
    """The pixels a bearing model is fitted to and measured on: in ``mask``, finite, within 89° of
    ``offset_deg``."""
    rel = bearing_deg if not offset_deg else wrap180(bearing_deg - np.float32(offset_deg))
    usable = np.abs(rel) < 89.0   # (False at NaN)
    usable &= mask
    return usable


def fit_bearing_model(bearing_deg: np.ndarray, mask: np.ndarray, cx: float, cy: float, *,
                      tolerance_deg: float = 0.01, max_degree: int = 7, max_samples: int = 1_500,
                      seed: int = 0) -> BearingModel:
    """Fit the rational model to the map ``bearing_deg`` (H×W) over ``mask`` (True = use the pixel).

    Samples: a regular sub-grid of the usable pixels (``usable_pixels``), about 4 × ``max_samples``
    of them (``fit_bearing_samples``); the stated errors are then measured on every usable pixel
    (``measure_on_map``).
    """
    h, w = bearing_deg.shape
    off = offset_for(bearing_deg[::8, ::8][mask[::8, ::8]] if mask[::8, ::8].any() else bearing_deg[mask])
    usable = usable_pixels(bearing_deg, mask, off)
    n_usable = int(np.count_nonzero(usable))   # (a sampling density; the measure recounts)
    if n_usable < 100:
        raise ValueError("too few sea pixels to fit a bearing model")
    # a regular sub-grid, not a random draw over all pixels: np.nonzero and gathers over 2 M pixels
    # cost more than the whole fit at 1080p, and a grid covers the field's edges evenly
    stride = max(1, int(np.sqrt(n_usable / (4 * max_samples))))
    rows, cols = (np.unique(np.r_[np.arange(0, n, stride), n - 1]) for n in (h, w))   # the edges too
    vv, uu = np.nonzero(usable[np.ix_(rows, cols)])
    vv, uu = rows[vv], cols[uu]
    if uu.size < 100:   # a thin mask that a coarse grid misses
        vv, uu = np.nonzero(usable)
    model = fit_bearing_samples(uu, vv, wrap180(bearing_deg[vv, uu].astype(float) - off), cx, cy, w, h,
                                tolerance_deg=tolerance_deg, max_degree=max_degree,
                                max_samples=max_samples, seed=seed)
    return measure_on_map(dataclasses.replace(model, offset_deg=off), bearing_deg, mask)


def fit_bearing_samples(u, v, bearing_deg, cx: float, cy: float, width: int, height: int, *,
                        tolerance_deg: float = 0.01, max_degree: int = 7, max_samples: int = 1_500,
                        seed: int = 0) -> BearingModel:
    """Fit the rational model to exact bearings (deg) at pixels (u, v) of a width × height image.

    Linear least squares on a seeded random subset of at most ``max_samples`` of the samples; the
    degree is the smallest whose max error over a check subset (at most 3 × ``max_samples``, the
    fitted ones among them) is within ``tolerance_deg`` (else the best up to ``max_degree``). The
    returned model's ``max_error_deg`` / ``rms_error_deg`` are over that subset;
    ``measure_on_map`` states them over a whole map.
    """
    u, v, b = (np.asarray(a, float).ravel() for a in (u, v, bearing_deg))
    if u.size < 100:
        raise ValueError("too few sea pixels to fit a bearing model")
    rng = np.random.default_rng(seed)
    check = rng.permutation(u.size)[:3 * max_samples]
    u, v, b = u[check], v[check], b[check]
    n_fit = min(max_samples, u.size)   # the fit's samples: the first n_fit of the check subset
    t = np.tan(np.radians(b[:n_fit]))
    x, y = (u - cx) / width, (v - cy) / height
    xp, yp = [np.ones_like(x)], [np.ones_like(y)]   # powers, shared by every degree
    for _ in range(max_degree):
        xp.append(xp[-1] * x)
        yp.append(yp[-1] * y)
    best, best_err = None, np.inf
    for degree in range(1, max_degree + 1):
        ep, eq = _exponents(degree), _exponents(degree, constant=False)
        Mp = np.stack([xp[i] * yp[j] for i, j in ep], axis=-1)
        Mq = np.stack([xp[i] * yp[j] for i, j in eq], axis=-1)
        coef = _least_squares(np.concatenate([Mp[:n_fit], -t[:, None] * Mq[:n_fit]], axis=1), t)
        cp, cq = coef[:len(ep)], coef[len(ep):]
        err = np.abs(np.degrees(np.arctan2(Mp @ cp, 1.0 + Mq @ cq)) - b)
        e = float(err.max())
        if e < best_err:
            best, best_err, best_rms = (degree, cp, cq), e, float(np.sqrt(np.mean(err ** 2)))
        if e <= tolerance_deg:
            break
    degree, cp, cq = best
    return BearingModel(degree=degree, p=tuple(float(c) for c in cp), q=tuple(float(c) for c in cq),
                        cx=float(cx), cy=float(cy), width=int(width), height=int(height),
                        max_error_deg=best_err, rms_error_deg=best_rms)


def _least_squares(A, b):
    """argmin |A c − b|: normal equations of the column-equilibrated A by Cholesky (~10× faster
    than an SVD here; with unit columns of monomials in |x|, |y| ≤ ½ their condition number stays
    far from float64's limit), an SVD solve when Cholesky finds them not positive definite. A poor
    solve cannot go unnoticed: the caller measures every candidate's error."""
    scale = np.sqrt(np.einsum("ij,ij->j", A, A))
    scale[scale == 0.0] = 1.0
    As = A / scale
    try:
        c = scipy.linalg.cho_solve(scipy.linalg.cho_factor(As.T @ As, check_finite=False), As.T @ b,
                                   check_finite=False)
    except np.linalg.LinAlgError:
        c = np.linalg.lstsq(As, b, rcond=None)[0]
    return c / scale


_F32_MARGIN_DEG = 1e-4   # float32 rounding of the error is ~2e-5° at 1080p


def measure_on_map(model: BearingModel, bearing_deg: np.ndarray, mask: np.ndarray) -> BearingModel:
    """``model`` with its max and RMS |model − map| (deg) over every pixel of the map in ``mask``
    (the sea: finite bearings; beyond ±89°, where the fit takes no samples, too).

    Measured in float32 over the rows that hold masked pixels: at 1080p this is the largest cost
    of a bearing model (two threads gain nothing on this machine's two cores). The RMS is good to
    ~0.2%; the max is re-evaluated in float64 at every pixel within 1e-4° of the float32 max
    (float32 rounding is ~2e-5° here), so the stated max is the float64 model's against the map.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        raise ValueError("too few sea pixels to fit a bearing model")
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    xs = ((np.arange(model.width) - model.cx) / model.width).astype(np.float32)
    ys = ((np.arange(r0, r1) - model.cy) / model.height).astype(np.float32)
    P = _poly_grid(xs, ys, _exponents(model.degree), np.asarray(model.p, np.float32))
    Q = _poly_grid(xs, ys, _exponents(model.degree, constant=False), np.asarray(model.q, np.float32))
    Q += np.float32(1.0)
    err = np.arctan2(P, Q, out=P)
    err *= np.float32(180.0 / np.pi)
    if model.offset_deg:   # (the rational part against the map's bearings relative to the offset)
        err -= wrap180(bearing_deg[r0:r1] - np.float32(model.offset_deg)).astype(np.float32)
    else:
        err -= bearing_deg[r0:r1]
    np.abs(err, out=err)
    np.copyto(err, np.float32(0.0), where=~mask[r0:r1])   # (not a product: NaN · 0 is NaN)
    n = int(np.count_nonzero(mask[r0:r1]))
    if n < 100:
        raise ValueError("too few sea pixels to fit a bearing model")
    row_max = err.max(axis=1, initial=0.0)
    max_err = float(row_max.max(initial=0.0))
    # the candidates from the rows that hold one: a comparison and np.nonzero over the whole map
    # cost more than the rest of the measure
    near = np.flatnonzero(row_max >= max_err - _F32_MARGIN_DEG)
    vv, uu = np.nonzero(err[near] >= max_err - _F32_MARGIN_DEG)
    vv = near[vv]
    if max_err > 0.0 and vv.size:
        max_err = float(np.abs(wrap180(model(uu, vv + r0) - bearing_deg[vv + r0, uu].astype(float))).max())
    flat = err.ravel()
    return BearingModel(**{**model.__dict__, "max_error_deg": max_err,
                           "rms_error_deg": float(np.sqrt(np.dot(flat, flat) / n))})

