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

For speed (the detector runs per video frame): a strip is one image block, the model and its
Jacobian are evaluated in float32 with the columns last (per-column parameters broadcast along
rows), Φ comes from φ by Abramowitz & Stegun 26.2.17 (|error| < 7.5e-8), and the normal equations
are solved in float64.

Pixel (u, v) is the centre of the pixel (DESIGN §3): intensities are sampled at integer rows and the
box integration of a pixel is a symmetric blur, which does not move δ.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

_SQRT2PI = float(np.sqrt(2 * np.pi))  # a Python float: float32 arithmetic stays float32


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


def take_blocks(img, r0, c0, nr: int, nc: int):
    """Blocks img[r0 : r0 + nr, c0 : c0 + nc] (float64, (M, nr, nc)) of a 2-D array, or of an
    object with a ``blocks`` method (the linear-light view of a colour frame), for corner arrays
    r0, c0 (M,) inside the image."""
    if hasattr(img, "blocks"):
        return img.blocks(r0, c0, nr, nc)
    a = np.asarray(img)
    return np.asarray(np.lib.stride_tricks.sliding_window_view(a, (nr, nc))[r0, c0], np.float64)


def sample_strips(grey: np.ndarray, guide, u_cols, half_rows: float, half_strip: int, shift=None):
    """Gather (d, I) samples around ``guide`` (callable v(u)) for each column in ``u_cols``.

    The rows taken are those within ±``half_rows`` of guide + ``shift`` (per column, default 0);
    d is always relative to the guide. Returns d (N, S), I (N, S), valid (N, S) with
    S = (2K+1)(2R+1), and the guide rows v_g(u_cols).

    ``guide`` may be a list of G curves: the columns are then taken for each in turn (G·N strips,
    guide after guide; ``shift`` (G·N,)), in one gather. Each strip is one block of the image
    (rows base ± R, pixel columns u ± K); a block reaching over the border is moved inside and
    its extra pixels are marked invalid.
    """
    h, w = grey.shape
    guides = guide if isinstance(guide, (list, tuple)) else [guide]
    u_cols = np.asarray(u_cols, int)
    n, G = len(u_cols), len(guides)
    m = G * n
    R = int(np.ceil(half_rows))
    K = int(half_strip)
    nr, nc = 2 * R + 1, 2 * K + 1
    sh = np.zeros(m) if shift is None else np.asarray(shift, float)
    if nr > h or nc > w:  # frame smaller than a strip: pixel by pixel, outside pixels invalid
        return _sample_strips_px(grey, guides, u_cols, half_rows, K, sh)
    c0 = np.clip(u_cols - K, 0, w - nc)
    cols = c0[:, None] + np.arange(nc)[None]  # (N, 2K+1) the block's pixel columns
    uf = np.concatenate([u_cols[:, None], cols], 1).astype(float)
    vv = np.concatenate([np.broadcast_to(gd(uf), uf.shape) for gd in guides])  # (G·N, 2K+2)
    v_c, vg = vv[:, 0], vv[:, 1:]
    base = np.round(v_c + sh)
    r0 = np.clip(base - R, 0, h - nr).astype(np.intp)
    rows = r0[:, None] + np.arange(nr)[None]  # (G·N, 2R+1)
    I = take_blocks(grey, r0, np.tile(c0, G), nr, nc)  # (G·N, 2R+1, 2K+1)
    d = rows[:, :, None] - vg[:, None, :]
    valid = (np.abs(d - sh[:, None, None]) <= half_rows) & (np.abs(rows - base[:, None]) <= R)[:, :, None]
    if np.any(c0 != u_cols - K):
        valid &= np.tile(np.abs(cols - u_cols[:, None]) <= K, (G, 1))[:, None, :]
    return d.reshape(m, -1), I.reshape(m, -1), valid.reshape(m, -1), v_c


def _sample_strips_px(grey, guides, u_cols, half_rows, K, sh):
    """``sample_strips`` by pixel indexing (for a frame smaller than one strip)."""
    h, w = grey.shape
    n, G = len(u_cols), len(guides)
    R = int(np.ceil(half_rows))
    uu = u_cols[:, None] + np.arange(-K, K + 1)[None]  # (N, 2K+1)
    uu_c = np.clip(uu, 0, w - 1)
    uf = np.concatenate([u_cols[:, None], uu_c], 1).astype(float)
    vv = np.concatenate([np.broadcast_to(gd(uf), uf.shape) for gd in guides])
    v_c, vg = vv[:, 0], vv[:, 1:]
    base = np.round(v_c + sh)
    rows = base[:, None] + np.arange(-R, R + 1)[None]  # (G·N, 2R+1)
    ri = np.clip(rows, 0, h - 1).astype(np.intp)
    I = np.asarray(grey[ri[:, :, None], np.tile(uu_c, (G, 1))[:, None, :]], np.float64)  # (G·N, 2R+1, 2K+1)
    d = rows[:, :, None] - vg[:, None, :]
    valid = ((np.abs(d - sh[:, None, None]) <= half_rows) & ((rows >= 0) & (rows <= h - 1))[:, :, None]
             & np.tile((uu >= 0) & (uu <= w - 1), (G, 1))[:, None, :])
    m = G * n
    return d.reshape(m, -1), I.reshape(m, -1), valid.reshape(m, -1), v_c


# Φ from φ (A&S 26.2.17, |error| < 7.5e-8): scipy's ndtr costs as much as the rest of the model
_ZS_P = 0.2316419
_ZS_B = (1.330274429, -1.821255978, 1.781477937, -0.356563782, 0.319381530)


def _phi_Phi(t):
    """Standard normal density φ(t) and CDF Φ(t) (Abramowitz & Stegun 26.2.17, absolute error of Φ
    below 7.5e-8: a thousandth of a grey level for a 10⁴-level step)."""
    phi = np.exp(-0.5 * t * t)
    phi *= 1.0 / _SQRT2PI
    k = np.abs(t)
    k *= _ZS_P
    k += 1.0
    np.reciprocal(k, out=k)
    q = _ZS_B[0] * k
    for b in _ZS_B[1:]:
        q += b
        q *= k
    q *= phi  # 1 − Φ(|t|)
    np.subtract(0.5, q, out=q)  # Φ(|t|) − 1/2, then ± by the sign of t (branch-free: np.where is slow here)
    np.copysign(q, t, out=q)
    q += 0.5
    return phi, q


def _model(d, p, wgt, J):
    """Model values f (S, N), and the weighted Jacobian wgt·∂f/∂p written into ``J`` (6, S, N),
    for parameters p = (δ, log σ, a, b, c, e) (6, N); samples d and ``wgt`` (0 or 1) are (S, N)
    (columns last, so that the per-column parameters broadcast along rows)."""
    delta, ls, a, b, c, e = p
    s = np.exp(ls)
    x = d - delta
    t = x * (1.0 / s)
    phi, Phi = _phi_Phi(t)
    H = x * Phi
    H += s * phi
    f = c * x
    f += a
    f += b * Phi
    f += e * H
    np.multiply(-b / s, phi, out=J[0])
    J[0] -= c
    J[0] -= e * Phi
    J[0] *= wgt
    np.multiply(b, t, out=J[1])
    np.subtract(e * s, J[1], out=J[1])
    J[1] *= phi
    J[1] *= wgt
    J[2] = wgt  # (the same at every step)
    np.multiply(Phi, wgt, out=J[3])
    np.multiply(x, wgt, out=J[4])
    np.multiply(H, wgt, out=J[5])
    return f


_work = threading.local()
_LOG_BLUR_MIN = float(np.log(0.25))


def _buffers(shape):
    """Per-thread work arrays (two float32 Jacobians (6, S, N)) reused from call to call: fresh
    arrays of this size can cost more in page faults than the arithmetic."""
    cache = getattr(_work, "bufs", None)
    if cache is None:
        cache = _work.bufs = {}
    if shape not in cache:
        if len(cache) >= 4:
            cache.clear()
        cache[shape] = (np.empty(shape, np.float32), np.empty(shape, np.float32))
    return cache[shape]


def _normal(J, r):
    """Jᵀ J (N, 6, 6) and Jᵀ r (N, 6) of weighted Jacobians J (6, S, N) and residuals r (S, N).

    Many samples per column (a waterline: hundreds of samples, a few boxes) go faster as one
    small matrix product per column (BLAS) than through einsum, which wins for many short columns
    (the horizon's strips)."""
    if J.shape[1] > 8 * J.shape[2]:
        Jt = np.ascontiguousarray(J.transpose(2, 0, 1))  # (N, 6, S)
        return np.matmul(Jt, Jt.transpose(0, 2, 1)), np.matmul(Jt, np.ascontiguousarray(r.T)[:, :, None])[..., 0]
    return np.einsum("isn,jsn->nij", J, J), np.einsum("ksn,sn->nk", J, r)


def fit_edges(d, I, valid, delta0, *, window, blur0: float = 1.0, n_iter: int = 6,
              blur_max: float = 8.0):
    """Batched LM fit of the edge model to samples with |d − δ0| ≤ window.

    ``window`` (px): a scalar, or one per column (N,). Returns δ, σ_δ, blur, step b, kink e,
    residual std, ok (all (N,)).

    The model and its Jacobian are evaluated in float32 (the samples are 8- or 16-bit grey levels
    and d is a few pixels: 1e-7 relative is 1e-6 px), the normal equations are solved and the
    parameters kept in float64.
    """
    n = d.shape[0]
    ft = np.float32
    window = np.broadcast_to(np.asarray(window, float), (n,))
    w64 = valid & (np.abs(d - delta0[:, None]) <= window[:, None])
    # each column's intensities about their mean (an offset of a: δ, σ, b, c, e and the residuals do
    # not change), so that float32 keeps 1e-7 of the edge's contrast rather than of the grey level
    cnt = np.count_nonzero(w64, 1).astype(float)
    mean = np.where(w64, I, 0.0).sum(1) / np.maximum(cnt, 1)
    d = np.ascontiguousarray(d.T, ft)  # (S, N)
    I = np.ascontiguousarray((I - mean[:, None]).T, ft)
    wgt = np.ascontiguousarray(w64.T, ft)
    # linear start: a, b from the means on either side of δ0, no slope terms
    below = wgt * (d > delta0.astype(ft))
    above = wgt - below
    m_b = (I * below).sum(0, dtype=float) / np.maximum(below.sum(0, dtype=float), 1)
    m_a = (I * above).sum(0, dtype=float) / np.maximum(above.sum(0, dtype=float), 1)
    p = np.zeros((6, n))
    p[0] = delta0
    p[1] = np.log(blur0)
    p[2] = m_a
    p[3] = m_b - m_a
    lam = np.full(n, 1e-2)
    J, J_new = _buffers((6,) + d.shape)
    f = _model(d, p.astype(ft), wgt, J)
    r = (I - f) * wgt
    cost = np.einsum("sn,sn->n", r, r, dtype=float)
    eye = np.eye(6)[None]
    for _ in range(n_iter):
        A, g = _normal(J, r)  # Jᵀ W J and Jᵀ W (I − f) (W binary)
        Al = A.astype(float)  # a fresh float64 copy: the damping is added to its diagonal
        diag = Al.reshape(n, 36)[:, ::7]  # (a view)
        diag += lam[:, None] * (diag + 1e-9)
        g = g.astype(float)
        try:
            step = np.linalg.solve(Al, g[..., None])[..., 0].T
        except np.linalg.LinAlgError:
            step = np.array([np.linalg.lstsq(Al[i], g[i], rcond=None)[0] for i in range(n)]).T
        # (np.minimum / np.maximum: the same as np.clip, without its overhead on small arrays)
        np.minimum(np.maximum(step[0], -0.5 * window, out=step[0]), 0.5 * window, out=step[0])
        np.minimum(np.maximum(step[1], -0.7, out=step[1]), 0.7, out=step[1])
        p_new = p + step
        np.minimum(np.maximum(p_new[1], _LOG_BLUR_MIN, out=p_new[1]), np.log(blur_max), out=p_new[1])
        f_new = _model(d, p_new.astype(ft), wgt, J_new)
        r_new = (I - f_new) * wgt
        cost_new = np.einsum("sn,sn->n", r_new, r_new, dtype=float)
        better = cost_new < cost
        worse = np.flatnonzero(~better)  # usually few: keep their state, take the new one elsewhere
        if worse.size:
            p_new[:, worse] = p[:, worse]
            r_new[:, worse] = r[:, worse]
            J_new[..., worse] = J[..., worse]
            cost_new[worse] = cost[worse]
        p, r, cost = p_new, r_new, cost_new
        J, J_new = J_new, J
        lam = lam * np.where(better, 0.3, 10.0)
    dof = np.maximum(cnt - 6, 1)
    s2 = cost / dof
    A = _normal(J, r)[0].astype(float) + 1e-9 * eye
    try:
        cov00 = np.linalg.solve(A, np.broadcast_to(np.eye(6)[:, :1], (n, 6, 1)))[:, 0, 0]
    except np.linalg.LinAlgError:
        cov00 = np.array([np.linalg.pinv(a)[0, 0] for a in A])
    sig = np.sqrt(np.maximum(cov00, 0) * s2)
    delta = p[0]
    ok = (np.abs(delta - delta0) < window - 1.0) & np.isfinite(sig) & (cnt >= 12) & (cov00 > 0)
    return delta, sig, np.exp(p[1]), p[3], p[5], np.sqrt(s2), ok


def initial_offsets(d, I, valid, half_rows, polarity, smooth: float = 1.0):
    """Offset of the strongest edge of the given polarity (scalar or per column) in each column's
    binned profile."""
    R = int(np.ceil(half_rows))
    bins = np.clip(np.round(d).astype(int) + R, 0, 2 * R)
    n = d.shape[0]
    idx = (bins + (2 * R + 1) * np.arange(n)[:, None]).ravel()
    # (the samples left out weigh 0: the same sums as selecting the valid ones, without the copy)
    sums = np.bincount(idx, (I * valid).ravel(), minlength=n * (2 * R + 1)).reshape(n, -1)
    cnts = np.bincount(idx, valid.ravel(), minlength=n * (2 * R + 1)).reshape(n, -1)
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


def topmost_offsets(d, I, valid, half_rows, polarity, smooth: float = 1.0, share: float = 0.5):
    """Offset of the topmost strong edge of ``polarity`` in each column's binned profile.

    As ``initial_offsets`` (1-px bins of d, smoothed by σ ``smooth`` bins, the central-difference
    gradient times ``polarity``), but of the gradient's local maxima at least ``share`` × the
    column's strongest, the one with the smallest d (highest in the image) wins, refined to a
    fraction of a bin by a parabola through it and its neighbours. Returns (offset (N,) px,
    found (N,) bool: the column has a positive peak)."""
    R = int(np.ceil(half_rows))
    nb = 2 * R + 1
    bins = np.clip(np.round(d).astype(int) + R, 0, 2 * R)
    n = d.shape[0]
    idx = (bins + nb * np.arange(n)[:, None]).ravel()
    sums = np.bincount(idx, (I * valid).ravel(), minlength=n * nb).reshape(n, -1)
    cnts = np.bincount(idx, valid.ravel(), minlength=n * nb).reshape(n, -1)
    good = cnts > 0
    col_mean = sums.sum(1, keepdims=True) / np.maximum(cnts.sum(1, keepdims=True), 1)
    prof = np.where(good, sums / np.maximum(cnts, 1), col_mean)
    ps = gaussian_filter1d(prof, smooth, axis=1, mode="nearest")
    g = np.zeros_like(ps)
    g[:, 1:-1] = 0.5 * (ps[:, 2:] - ps[:, :-2])
    g *= np.broadcast_to(np.asarray(polarity, float), (n,))[:, None]
    g[~good] = 0.0
    peak = np.zeros(g.shape, bool)
    peak[:, 1:-1] = (g[:, 1:-1] > g[:, :-2]) & (g[:, 1:-1] >= g[:, 2:]) & (g[:, 1:-1] > 0)
    strongest = np.max(np.where(peak, g, 0.0), axis=1)
    cand = peak & (g >= share * strongest[:, None])
    found = cand.any(axis=1)
    j = np.clip(np.argmax(cand, axis=1), 1, nb - 2)
    rows = np.arange(n)
    gm, g0, gp = g[rows, j - 1], g[rows, j], g[rows, j + 1]
    den = gm - 2 * g0 + gp
    sub = np.where(den < 0, 0.5 * (gm - gp) / np.where(den < 0, den, -1.0), 0.0)
    return (j - R + np.clip(sub, -0.5, 0.5)).astype(float), found
