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
        return np.polyval(self.coeffs, (np.asarray(u, float) - self.u0) / self.half_width)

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
    a = np.clip(1 - (r / TUKEY_C) ** 2, 0, None)
    return a * a


def _robust_scale(r, w=None):
    r = np.abs(r if w is None else r[w > 0])
    return 1.4826 * float(np.median(r)) if r.size else np.inf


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
    for _ in range(n_iter):
        s_tot = np.sqrt(sigma ** 2 + scale ** 2)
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
