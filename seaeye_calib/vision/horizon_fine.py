"""Fine stage: sub-pixel horizon position per sampled column, at full resolution.

Around a guide curve v_g(u), each sampled column u_i takes a strip of 2K+1 pixel columns and the
rows within ±R of the curve. Every pixel gives one sample (d, I) with d = v − v_g(u) its exact
offset from the curve in its own column, so a tilted or curved horizon is followed without
resampling (and, with tilt, the samples fall at many sub-pixel offsets). The 1-D edge model

    I(d) = a + c·x + b·Φ(x/σ) + e·H(x; σ),   x = d − δ,
    Φ the standard normal CDF,  H(x; σ) = x·Φ(x/σ) + σ·φ(x/σ)   (a Gaussian-blurred hinge)

is a linear background plus a blurred step (b: sky/sea contrast) and a blurred change of slope
(e: the bright haze ramp of thermal images ends at the horizon); δ (the sub-pixel horizon offset)
and σ (the blur) are fitted with a, b, c, e by Levenberg–Marquardt, batched over all columns. σ_δ
comes from the Gauss–Newton covariance scaled by the residual variance.

Pixel (u, v) is the centre of the pixel (DESIGN §3): intensities are sampled at integer rows and the
box integration of a pixel is a symmetric blur, which does not move δ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.special import ndtr

_SQRT2PI = np.sqrt(2 * np.pi)


@dataclass
class ColumnFits:
    """Per sampled column: u, the fitted row v = v_g(u) + δ, and the fit's diagnostics."""

    u: np.ndarray
    v: np.ndarray
    sigma_v: np.ndarray  # 1-σ uncertainty of v (px)
    blur: np.ndarray  # fitted σ of the edge (px)
    step: np.ndarray  # b: signed step, grey levels (+ = brighter below)
    kink: np.ndarray  # e: change of slope, grey levels / px
    noise: np.ndarray  # residual std (grey levels)
    ok: np.ndarray  # bool: converged, inside the window, an edge at all


def sample_strips(grey: np.ndarray, guide, u_cols, half_rows: float, half_strip: int, shift=None):
    """Gather (d, I) samples around ``guide`` (callable v(u)) for each column in ``u_cols``.

    The rows taken are those within ±``half_rows`` of guide + ``shift`` (per column, default 0);
    d is always relative to the guide. Returns d (N, S), I (N, S), valid (N, S) with
    S = (2K+1)(2R+1), and the guide rows v_g(u_cols).
    """
    h, w = grey.shape
    R = int(np.ceil(half_rows))
    du = np.arange(-half_strip, half_strip + 1)
    uu = np.asarray(u_cols, int)[:, None] + du[None]  # (N, 2K+1)
    uu_c = np.clip(uu, 0, w - 1)
    vg = guide(uu_c.astype(float))  # (N, 2K+1)
    sh = np.zeros(len(u_cols)) if shift is None else np.asarray(shift, float)
    base = np.round(guide(np.asarray(u_cols, float)) + sh)[:, None, None]
    rows = base + np.arange(-R, R + 1)[None, None, :]  # (N, 1, 2R+1) common rows per strip
    rows = np.broadcast_to(rows, (len(u_cols), uu.shape[1], 2 * R + 1))
    valid = (rows >= 0) & (rows <= h - 1) & (uu[..., None] >= 0) & (uu[..., None] <= w - 1)
    ri = np.clip(rows, 0, h - 1).astype(np.intp)
    I = grey[ri, uu_c[..., None]].astype(np.float64)
    d = rows - vg[..., None]
    valid &= np.abs(d - sh[:, None, None]) <= half_rows
    n = len(u_cols)
    return d.reshape(n, -1), I.reshape(n, -1), valid.reshape(n, -1), guide(np.asarray(u_cols, float))


def _model(d, p):
    """Model values and Jacobian (N, S, 6) for parameters p = (δ, log σ, a, b, c, e) (N, 6)."""
    delta, ls, a, b, c, e = (p[:, i:i + 1] for i in range(6))
    s = np.exp(ls)
    x = d - delta
    t = x / s
    phi = np.exp(-0.5 * t * t) / _SQRT2PI
    Phi = ndtr(t)
    H = x * Phi + s * phi
    f = a + c * x + b * Phi + e * H
    J = np.empty(d.shape + (6,))
    J[..., 0] = -(b * phi / s + c + e * Phi)
    J[..., 1] = -b * phi * t + e * s * phi
    J[..., 2] = 1.0
    J[..., 3] = Phi
    J[..., 4] = x
    J[..., 5] = H
    return f, J


def fit_edges(d, I, valid, delta0, *, window: float, blur0: float = 1.0, n_iter: int = 6,
              blur_max: float = 8.0):
    """Batched LM fit of the edge model to samples with |d − δ0| ≤ window.

    Returns δ, σ_δ, blur, step b, kink e, residual std, ok (all (N,)).
    """
    n = d.shape[0]
    wgt = (valid & (np.abs(d - delta0[:, None]) <= window)).astype(float)
    cnt = wgt.sum(1)
    # linear start: a, b from the means on either side of δ0, no slope terms
    below = wgt * (d > delta0[:, None])
    above = wgt * (d <= delta0[:, None])
    m_b = (I * below).sum(1) / np.maximum(below.sum(1), 1)
    m_a = (I * above).sum(1) / np.maximum(above.sum(1), 1)
    p = np.zeros((n, 6))
    p[:, 0] = delta0
    p[:, 1] = np.log(blur0)
    p[:, 2] = m_a
    p[:, 3] = m_b - m_a
    lam = np.full(n, 1e-2)
    f, J = _model(d, p)
    r = (I - f) * wgt
    cost = np.sum(r * r, 1)
    for _ in range(n_iter):
        Jw = J * wgt[..., None]
        JwT = Jw.transpose(0, 2, 1)
        A = JwT @ J
        g = (JwT @ (I - f)[..., None])[..., 0]
        D = np.diagonal(A, axis1=1, axis2=2) + 1e-9
        Al = A + lam[:, None, None] * D[:, :, None] * np.eye(6)[None]
        try:
            step = np.linalg.solve(Al, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.zeros_like(g)
            for i in range(n):
                step[i] = np.linalg.lstsq(Al[i], g[i], rcond=None)[0]
        step[:, 0] = np.clip(step[:, 0], -0.5 * window, 0.5 * window)
        step[:, 1] = np.clip(step[:, 1], -0.7, 0.7)
        p_new = p + step
        p_new[:, 1] = np.clip(p_new[:, 1], np.log(0.25), np.log(blur_max))
        f_new, J_new = _model(d, p_new)
        r_new = (I - f_new) * wgt
        cost_new = np.sum(r_new * r_new, 1)
        better = cost_new < cost
        p[better] = p_new[better]
        f[better] = f_new[better]
        J[better] = J_new[better]
        cost = np.where(better, cost_new, cost)
        lam = np.where(better, lam * 0.3, lam * 10.0)
    dof = np.maximum(cnt - 6, 1)
    s2 = cost / dof
    Jw = J * wgt[..., None]
    A = Jw.transpose(0, 2, 1) @ J + 1e-9 * np.eye(6)[None]
    try:
        cov00 = np.linalg.inv(A)[:, 0, 0]
    except np.linalg.LinAlgError:
        cov00 = np.array([np.linalg.pinv(a)[0, 0] for a in A])
    sig = np.sqrt(np.maximum(cov00, 0) * s2)
    delta = p[:, 0]
    ok = (np.abs(delta - delta0) < window - 1.0) & np.isfinite(sig) & (cnt >= 12) & (cov00 > 0)
    return delta, sig, np.exp(p[:, 1]), p[:, 3], p[:, 5], np.sqrt(s2), ok


def initial_offsets(d, I, valid, half_rows, polarity, smooth: float = 1.0):
    """Offset of the strongest edge of the given polarity (scalar or per column) in each column's
    binned profile."""
    R = int(np.ceil(half_rows))
    bins = np.clip(np.round(d).astype(int) + R, 0, 2 * R)
    n = d.shape[0]
    idx = bins + (2 * R + 1) * np.arange(n)[:, None]
    sums = np.bincount(idx[valid], I[valid], minlength=n * (2 * R + 1)).reshape(n, -1)
    cnts = np.bincount(idx[valid], minlength=n * (2 * R + 1)).reshape(n, -1)
    prof = sums / np.maximum(cnts, 1)
    good = cnts > 0
    # fill empty bins from the nearest filled one (edges of the image)
    col_mean = sums.sum(1, keepdims=True) / np.maximum(cnts.sum(1, keepdims=True), 1)
    prof = np.where(good, prof, col_mean)
    ps = gaussian_filter1d(prof, smooth, axis=1, mode="nearest")
    g = np.zeros_like(ps)
    g[:, 1:-1] = 0.5 * (ps[:, 2:] - ps[:, :-2])
    g = g * np.broadcast_to(np.asarray(polarity, float), (n,))[:, None]
    g[~good] = -np.inf
    # prefer the guide (d = 0) a little, so that a neighbouring line of equal strength loses
    j = np.arange(2 * R + 1) - R
    score = g * (1.0 - 0.3 * (j / max(R, 1)) ** 2)[None]
    best = np.argmax(score, axis=1)
    return (best - R).astype(float), g[np.arange(n), best]
