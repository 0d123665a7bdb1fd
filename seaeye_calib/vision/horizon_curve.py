"""Smooth horizon curves v(u) and their robust fit to measured edge points.

Two models:

* ``PolyCurve`` (no camera): v = Σ c_k x^k with x = (u − u0) / half_width, degree 2 … 5 chosen by
  BIC. The horizon is a projected cone (a conic for a pinhole, bent further by distortion), never a
  straight line: degree ≥ 2 always.
* ``ConeCurve`` (with a camera): the exact horizon of that camera, ``geometry.horizon_v_at_u``,
  with the frame's ship pitch and roll as the two free parameters. The fit also gives the frame's
  attitude.

Both are fitted by iteratively re-weighted least squares with Tukey's biweight on residuals scaled
by each point's σ combined with a robust model scale, so that points on vessels, masts, glitter or
clouds are rejected as outliers rather than bending the curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TUKEY_C = 4.685


@dataclass(frozen=True)
class PolyCurve:
    """v(u) = polyval(coeffs, (u − u0) / half_width); coeffs highest power first (np.polyval)."""

    coeffs: np.ndarray
    u0: float
    half_width: float

    def __call__(self, u):
        # Horner's scheme as np.polyval computes it (the same roundings), without its temporaries
        x = np.asarray(u, float) - self.u0
        x /= self.half_width
        c = np.asarray(self.coeffs, float)
        y = np.full(x.shape, c[0])
        for ck in c[1:]:
            y *= x
            y += ck
        return y if y.ndim else y[()]

    def slope(self, u):
        """dv/du."""
        return np.polyval(np.polyder(self.coeffs), (np.asarray(u, float) - self.u0) / self.half_width) / self.half_width

    @property
    def degree(self) -> int:
        return len(self.coeffs) - 1

    def scaled(self, s: float) -> "PolyCurve":
        """The same curve in an image scaled by s about pixel centres: u' = (u + 0.5) s − 0.5."""
        c = np.array(self.coeffs, float) * s
        c[-1] += 0.5 * s - 0.5
        return PolyCurve(c, (self.u0 + 0.5) * s - 0.5, self.half_width * s)


@dataclass
class FitResult:
    curve: object
    inliers: np.ndarray  # bool (N,)
    residuals: np.ndarray  # (N,) px, measured − curve
    scale: float  # robust residual scale (px) of the inliers beyond their own σ
    rms: float  # RMS residual of the inliers (px)


def _wlsq(A, v, w):
    """Weighted least squares by the normal equations (A is a small, well-scaled Vandermonde)."""
    Aw = A * w[:, None]
    try:
        return np.linalg.solve(Aw.T @ A + 1e-12 * np.eye(A.shape[1]), Aw.T @ v)
    except np.linalg.LinAlgError:
        sw = np.sqrt(w)
        return np.linalg.lstsq(A * sw[:, None], v * sw, rcond=None)[0]


def _tukey_w(r):
    a = r / TUKEY_C
    a *= a
    np.subtract(1, a, out=a)
    np.maximum(a, 0, out=a)
    return a * a


def median(a) -> float:
    """np.median of a 1-D array (the same value), without its overhead (for short arrays)."""
    a = np.asarray(a).ravel()
    k = a.size
    if k == 0:
        return np.nan
    if k % 2:
        return float(np.partition(a, k // 2)[k // 2])
    p = np.partition(a, (k // 2 - 1, k // 2))
    return float((p[k // 2 - 1] + p[k // 2]) / 2)


def _robust_scale(r, w=None):
    r = np.abs(r if w is None else r[w > 0])
    return 1.4826 * median(r) if r.size else np.inf


def fit_poly(u, v, sigma=None, *, degree=2, prior_w=None, n_iter=12, min_scale=0.05,
             init: PolyCurve | None = None, half_width=None, u0=None) -> FitResult:
    """Robust polynomial fit of degree ``degree``; ``sigma`` (N,) are the points' own σ (px)."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    n = u.size
    sigma = np.ones(n) if sigma is None else np.maximum(np.asarray(sigma, float), 1e-3)
    pw = np.ones(n) if prior_w is None else np.asarray(prior_w, float)
    u0 = float(0.5 * (u.min() + u.max())) if u0 is None else u0
    hw = float(max(0.5 * (u.max() - u.min()), 1.0)) if half_width is None else half_width
    x = (u - u0) / hw
    A = np.vander(x, degree + 1)
    if init is not None:
        r = v - init(u)
    else:  # start from a least-median-ish line through a robust subset: plain LSQ then IRLS
        r = v - A @ _wlsq(A, v, pw)
    scale = max(_robust_scale(r, pw), min_scale)
    c = _wlsq(A, v, pw) if init is None else None
    sig2 = sigma ** 2
    for _ in range(n_iter):
        s_tot = np.sqrt(sig2 + scale ** 2)
        w = pw * _tukey_w(r / s_tot) / s_tot ** 2
        if np.count_nonzero(w > 0) <= degree:
            break
        c = _wlsq(A, v, w)
        r = v - A @ c
        new_scale = max(_robust_scale(r / np.sqrt(1 + (sigma / max(scale, 1e-9)) ** 2), w), min_scale)
        if abs(new_scale - scale) < 1e-3 * scale:
            scale = new_scale
            break
        scale = new_scale
    if c is None:
        c = np.polyfit(x, v, degree)
    s_tot = np.sqrt(sigma ** 2 + scale ** 2)
    inl = (np.abs(r) <= 3.0 * s_tot) & (pw > 0)
    rms = float(np.sqrt(np.mean(r[inl] ** 2))) if np.any(inl) else np.inf
    return FitResult(PolyCurve(np.asarray(c), u0, hw), inl, r, float(scale), rms)


def masked_median(a, mask, n=None):
    """Median along the last axis of the entries where ``mask``; NaN for a row with none. ``n``:
    the rows' counts of ``mask`` when the caller has them (a count is a numpy call, and on the
    few columns of a frame's boxes the calls cost more than the sorting)."""
    b = np.sort(np.where(mask, a, np.inf), axis=-1)
    n = np.broadcast_to(np.count_nonzero(mask, axis=-1) if n is None else n, b.shape[:-1])
    k = b.shape[-1]
    if k == 0:
        return np.full(n.shape, np.nan)
    flat = b.ravel()
    first = np.arange(0, flat.size, k).reshape(n.shape)  # each row's first entry
    med = 0.5 * (flat[first + np.maximum((n - 1) // 2, 0)] + flat[first + np.maximum(n // 2, 0)])
    return np.where(n > 0, med, np.nan)


def _wlsq_batch(X, A, hankel, v, w):
    """``_wlsq`` for G weighted problems sharing the Vandermonde A (N, D): v, w (G, N) → (G, D).
    The normal matrices Σ w x^(i+j) from the moments w @ X, X = [x^(2D−2) … x, 1] (N, 2D − 1)."""
    M = (w @ X)[:, hankel] + 1e-12 * np.eye(A.shape[1])[None]
    rhs = (w * v) @ A
    try:
        return np.linalg.solve(M, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.array([_wlsq(A, v[g], w[g]) for g in range(len(v))])


def fit_poly_batch(u, v, sigma, mask, *, degree, n_iter=12, min_scale=0.05, half_width, u0) -> list[FitResult]:
    """``fit_poly`` (no ``init``, no ``prior_w``) of G curves at once: each row g of v, sigma
    (G, N) is fitted on its points where ``mask`` (G, N), at the shared columns u (N,). The same
    iterations as ``fit_poly`` on ``u[mask[g]], v[g, mask[g]], sigma[g, mask[g]]``, row by row
    (a row stops where that fit would stop)."""
    u = np.asarray(u, float)
    v = np.where(mask, v, 0.0)
    sigma = np.where(mask, np.maximum(np.asarray(sigma, float), 1e-3), 1.0)
    pw = mask.astype(float)
    G = v.shape[0]
    x = (u - u0) / half_width
    A = np.vander(x, degree + 1)
    X = np.vander(x, 2 * degree + 1)
    hankel = np.arange(degree + 1)[:, None] + np.arange(degree + 1)[None]
    c = _wlsq_batch(X, A, hankel, v, pw)
    r = v - c @ A.T
    med = masked_median(np.abs(r), mask)
    scale = np.maximum(np.where(np.isnan(med), np.inf, 1.4826 * med), min_scale)
    active = np.ones(G, bool)
    for _ in range(n_iter):
        s_tot = np.sqrt(sigma ** 2 + scale[:, None] ** 2)
        w = pw * _tukey_w(r / s_tot) / s_tot ** 2
        active &= np.count_nonzero(w > 0, axis=1) > degree
        if not np.any(active):
            break
        c_new = _wlsq_batch(X, A, hankel, v, w)
        r_new = v - c_new @ A.T
        med = masked_median(np.abs(r_new / np.sqrt(1 + (sigma / np.maximum(scale, 1e-9)[:, None]) ** 2)), w > 0)
        new_scale = np.maximum(np.where(np.isnan(med), np.inf, 1.4826 * med), min_scale)
        c = np.where(active[:, None], c_new, c)
        r = np.where(active[:, None], r_new, r)
        conv = np.abs(new_scale - scale) < 1e-3 * scale
        scale = np.where(active, new_scale, scale)
        active &= ~conv
    s_tot = np.sqrt(sigma ** 2 + scale[:, None] ** 2)
    inl = (np.abs(r) <= 3.0 * s_tot) & mask
    n_in = np.count_nonzero(inl, axis=1)
    rms = np.where(n_in > 0, np.sqrt(np.sum(np.where(inl, r * r, 0.0), axis=1) / np.maximum(n_in, 1)), np.inf)
    return [FitResult(PolyCurve(c[g], u0, half_width), inl[g], r[g], float(scale[g]), float(rms[g])) for g in range(G)]


def fit_poly_auto(u, v, sigma=None, *, max_degree=4, prior_w=None, min_points_per_param=6,
                  half_width=None, u0=None) -> FitResult:
    """Robust fit with the degree (2 … max_degree) chosen by BIC on the inliers of degree 2."""
    best = fit_poly(u, v, sigma, degree=2, prior_w=prior_w, half_width=half_width, u0=u0)
    inl = best.inliers
    sig = np.ones(len(u)) if sigma is None else np.asarray(sigma, float)

    s2 = sig[inl] ** 2 + best.scale ** 2
    n_in = max(np.count_nonzero(inl), 1)

    def bic(fr, k):  # Gaussian BIC on the degree-2 inliers, with their (fixed) σ
        chi2 = np.sum(fr.residuals[inl] ** 2 / s2)
        return n_in * np.log(max(chi2, 1e-12) / n_in) + k * np.log(n_in)

    best_bic = bic(best, 3)
    for deg in range(3, max_degree + 1):
        if np.count_nonzero(inl) < min_points_per_param * (deg + 1):
            break
        fr = fit_poly(u, v, sigma, degree=deg, prior_w=prior_w, init=best.curve, half_width=half_width, u0=u0)
        b = bic(fr, deg + 1)
        if b < best_bic - 2.0:
            best, best_bic = fr, b
    return best
