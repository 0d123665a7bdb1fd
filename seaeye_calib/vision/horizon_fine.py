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

For speed (the detector runs per video frame): a strip is one image block, and the whole batched
fit is one jitted XLA computation (numpy's per-call overhead on these small arrays cost more than
the arithmetic): the model and its Jacobian in float32, the normal equations solved in float64.

Pixel (u, v) is the centre of the pixel (DESIGN §3): intensities are sampled at integer rows and the
box integration of a pixel is a symmetric blur, which does not move δ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy.ndimage import gaussian_filter1d

from seaeye_calib.jaxconfig import pad_to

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


def strip_blocks(grey, guide, u_cols, R: int, K: int, shift=None):
    """The image blocks ``sample_strips`` reads: per column in ``u_cols`` (and per guide), rows
    round(v_g(u) + shift) ± R and pixel columns u ± K, moved inside the image where they would
    reach over its border (2R + 1 ≤ height and 2K + 1 ≤ width).

    Returns I (m, 2R+1, 2K+1) grey levels (linear light for a ``_Linear`` frame), r0 (m,) each
    block's first row, base (m,) its central row round(v_g(u) + shift), vg (m, 2K+1) the guide's
    rows at the block's pixel columns, v_c (m,) at u itself, and col_ok (m, 2K+1) which pixel
    columns lie within ±K of u (all but where a block was moved sideways); m = G·N, guide after
    guide.
    """
    h, w = grey.shape
    guides = guide if isinstance(guide, (list, tuple)) else [guide]
    u_cols = np.asarray(u_cols, int)
    G = len(guides)
    nr, nc = 2 * R + 1, 2 * K + 1
    sh = np.zeros(G * len(u_cols)) if shift is None else np.asarray(shift, float)
    c0 = np.clip(u_cols - K, 0, w - nc)
    cols = c0[:, None] + np.arange(nc)[None]  # (N, 2K+1) the block's pixel columns
    uf = np.concatenate([u_cols[:, None], cols], 1).astype(float)
    vv = np.concatenate([np.broadcast_to(gd(uf), uf.shape) for gd in guides])  # (G·N, 2K+2)
    v_c, vg = vv[:, 0], vv[:, 1:]
    base = np.round(v_c + sh)
    r0 = np.clip(base - R, 0, h - nr).astype(np.intp)
    I = take_blocks(grey, r0, np.tile(c0, G), nr, nc)  # (G·N, 2R+1, 2K+1)
    col_ok = np.tile(np.abs(cols - u_cols[:, None]) <= K, (G, 1))
    return I, r0, base, vg, v_c, col_ok


def sample_strips(grey: np.ndarray, guide, u_cols, half_rows: float, half_strip: int, shift=None):
    """Gather (d, I) samples around ``guide`` (callable v(u)) for each column in ``u_cols``.

    The rows taken are those within ±``half_rows`` of guide + ``shift`` (per column, default 0);
    d is always relative to the guide. Returns d (N, S), I (N, S), valid (N, S) with
    S = (2K+1)(2R+1), and the guide rows v_g(u_cols).

    ``guide`` may be a list of G curves: the columns are then taken for each in turn (G·N strips,
    guide after guide; ``shift`` (G·N,)), in one gather. Each strip is one block of the image
    (``strip_blocks``: rows base ± R, pixel columns u ± K); a block reaching over the border is
    moved inside and its extra pixels are marked invalid.
    """
    h, w = grey.shape
    guides = guide if isinstance(guide, (list, tuple)) else [guide]
    u_cols = np.asarray(u_cols, int)
    m = len(guides) * len(u_cols)
    R = int(np.ceil(half_rows))
    K = int(half_strip)
    nr, nc = 2 * R + 1, 2 * K + 1
    sh = np.zeros(m) if shift is None else np.asarray(shift, float)
    if nr > h or nc > w:  # frame smaller than a strip: pixel by pixel, outside pixels invalid
        return _sample_strips_px(grey, guides, u_cols, half_rows, K, sh)
    I, r0, base, vg, v_c, col_ok = strip_blocks(grey, guides, u_cols, R, K, sh)
    rows = r0[:, None] + np.arange(nr)[None]  # (G·N, 2R+1)
    d = rows[:, :, None] - vg[:, None, :]
    valid = ((np.abs(d - sh[:, None, None]) <= half_rows) & (np.abs(rows - base[:, None]) <= R)[:, :, None]
             & col_ok[:, None, :])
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


def _edge_model(d, p):
    """Model values f (N, S) and ∂f/∂p (6, N, S) for parameters p = (δ, log σ, a, b, c, e) (6, N)
    at offsets d (N, S); float32 (the samples are 8- or 16-bit grey levels about their mean and d
    is a few pixels: 1e-7 relative is 1e-6 px)."""
    delta, ls, a, b, c, e = (q[:, None] for q in p)
    s = jnp.exp(ls)
    x = d - delta
    t = x / s
    phi = jnp.exp(-0.5 * t * t) * (1.0 / math.sqrt(2.0 * math.pi))
    Phi = 0.5 + 0.5 * jax.lax.erf(t * (1.0 / math.sqrt(2.0)))
    H = x * Phi + s * phi
    f = a + c * x + b * Phi + e * H
    J = jnp.stack([-(b / s) * phi - c - e * Phi, (e * s - b * t) * phi, jnp.ones_like(x), Phi, x, H])
    return f, J


_barrier = jax.lax.optimization_barrier


def _spd_solve(A, b):
    """x = A⁻¹ b for a batch of small symmetric positive definite A (n, k, k), b (n, k): Cholesky
    unrolled over the entries and vectorised over the batch (XLA's batched solve is one LAPACK
    call per matrix, slower here than the whole edge model). NaN where A is not positive definite.

    Each row of L and each entry of y and x is materialised (``_barrier``): fused whole, XLA
    recomputed the shared entries for every output, which at 64 columns cost 4× the solve itself
    (the tracked horizon's fine stage 2.5 → 1.2 ms a 1080p frame)."""
    k = A.shape[-1]
    L = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            r = A[:, i, j] - sum((L[i][m] * L[j][m] for m in range(j)), jnp.zeros(()))
            L[i][j] = jnp.sqrt(r) if i == j else r / L[j][j]
        L[i][:i + 1] = list(_barrier(jnp.stack(L[i][:i + 1])))
    y = []
    for i in range(k):
        y.append(_barrier((b[:, i] - sum((L[i][m] * y[m] for m in range(i)), jnp.zeros(()))) / L[i][i]))
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = _barrier((y[i] - sum((L[m][i] * x[m] for m in range(i + 1, k)), jnp.zeros(()))) / L[i][i])
    return jnp.stack(x, -1)


_LOG_BLUR_MIN = float(np.log(0.25))


def fit_edges_traced(d, I, valid, delta0, window, blur0, blur_max, n_iter, prior_sigma):
    """``fit_edges`` on (N, S) arrays inside a jitted computation (``_fit_edges_jit``, and the
    tracked horizon's, vision/horizon_track.py): per-column arithmetic only, so padded columns and
    samples, with ``valid`` False, change nothing. ``window`` and ``prior_sigma`` are (N,)."""
    f32 = jnp.float32
    w = valid & (jnp.abs(d - delta0[:, None]) <= window[:, None])
    cnt = jnp.count_nonzero(w, axis=1).astype(float)
    # each column's intensities about their mean (an offset of a: δ, σ, b, c, e and the residuals do
    # not change), so that float32 keeps 1e-7 of the edge's contrast rather than of the grey level
    mean = jnp.where(w, I, 0.0).sum(1) / jnp.maximum(cnt, 1.0)
    wgt = w.astype(f32)
    d = d.astype(f32)
    I = (I - mean[:, None]).astype(f32)
    # linear start: a, b from the means on either side of δ0, no slope terms
    below = wgt * (d > delta0[:, None].astype(f32))
    above = wgt - below
    m_b = (I * below).sum(1, dtype=float) / jnp.maximum(below.sum(1, dtype=float), 1.0)
    m_a = (I * above).sum(1, dtype=float) / jnp.maximum(above.sum(1, dtype=float), 1.0)
    n = d.shape[0]
    zero = jnp.zeros(n)
    p = jnp.stack([delta0, zero + jnp.log(blur0), m_a, m_b - m_a, zero, zero])
    # the start's own measurement of δ (δ0, ± prior_sigma px) as a term of the cost, in the data's
    # units: weighted by the residual variance of the start's two-level step
    r0 = I - (m_a[:, None] + (m_b - m_a)[:, None] * (d > delta0[:, None].astype(f32))).astype(f32)
    s2_0 = (wgt * r0 * r0).sum(1, dtype=float) / jnp.maximum(cnt - 2.0, 1.0)
    has_prior = jnp.isfinite(prior_sigma)
    lam_p = jnp.where(has_prior, s2_0 / jnp.square(jnp.where(has_prior, prior_sigma, 1.0)), 0.0)

    def evaluate(p):
        """Cost, Jᵀ W J (n, 6, 6) and Jᵀ W r (n, 6) at p (W binary): float32 products summed per
        column, as 21 + 6 fused reductions (a batched dot is a small matrix call per column)."""
        f, J = _edge_model(d, p.astype(f32))
        J = J * wgt
        r = (I - f) * wgt
        ent = {}
        for i in range(6):
            for j in range(i + 1):
                ent[i, j] = ent[j, i] = (J[i] * J[j]).sum(-1).astype(float)
        ent[0, 0] = ent[0, 0] + lam_p
        A = jnp.stack([jnp.stack([ent[i, j] for j in range(6)], -1) for i in range(6)], -2)
        off = p[0] - delta0
        g = jnp.stack([(J[i] * r).sum(-1).astype(float) - (lam_p * off if i == 0 else 0.0) for i in range(6)], -1)
        return (r * r).sum(-1, dtype=float) + lam_p * off * off, A, g

    def lm_step(_, state):
        p, cost, A, g, lam = state
        diag = jnp.diagonal(A, axis1=1, axis2=2)
        step = _spd_solve(A + jnp.eye(6) * (lam[:, None] * (diag + 1e-9))[:, :, None], g).T
        step = jnp.where(jnp.isfinite(step), step, 0.0)
        step = step.at[0].set(jnp.clip(step[0], -0.5 * window, 0.5 * window))
        step = step.at[1].set(jnp.clip(step[1], -0.7, 0.7))
        p_new = p + step
        p_new = p_new.at[1].set(jnp.clip(p_new[1], _LOG_BLUR_MIN, jnp.log(blur_max)))
        cost_new, A_new, g_new = evaluate(p_new)
        better = cost_new < cost   # per column: take the step, or keep the state and damp more
        return (jnp.where(better, p_new, p), jnp.where(better, cost_new, cost),
                jnp.where(better[:, None, None], A_new, A), jnp.where(better[:, None], g_new, g),
                lam * jnp.where(better, 0.3, 10.0))

    cost, A, g = evaluate(p)
    p, cost, A, g, _ = jax.lax.fori_loop(0, n_iter, lm_step, (p, cost, A, g, jnp.full(n, 1e-2)))
    s2 = (cost - lam_p * jnp.square(p[0] - delta0)) / jnp.maximum(cnt - 6.0, 1.0)
    cov00 = _spd_solve(A + 1e-9 * jnp.eye(6), jnp.broadcast_to(jnp.eye(6)[0], (n, 6)))[:, 0]
    sig = jnp.sqrt(jnp.maximum(cov00, 0.0) * s2)
    delta = p[0]
    ok = (jnp.abs(delta - delta0) < window - 1.0) & jnp.isfinite(sig) & (cnt >= 12) & (cov00 > 0)
    return delta, sig, jnp.exp(p[1]), p[3], p[5], jnp.sqrt(s2), ok


_fit_edges_jit = jax.jit(fit_edges_traced)


def _two_per_octave(n: int, quantum: int, upto: int) -> int:
    """``n`` rounded up to a multiple of ``quantum`` up to ``upto``, beyond that to one of two
    counts per octave (3·2^k or 4·2^k)."""
    q = quantum if n <= upto else 1 << (n.bit_length() - 2)
    return max(-(-n // q) * q, quantum)


def fit_edges(d, I, valid, delta0, *, window, blur0: float = 1.0, n_iter: int = 6,
              blur_max: float = 8.0, prior_sigma=np.inf):
    """Batched LM fit of the edge model to samples with |d − δ0| ≤ window.

    d, I, valid: (N, S) offsets (px), grey levels and which samples exist; delta0 (N,) the start.
    ``window`` (px): a scalar, or one per column (N,). ``prior_sigma`` (px, scalar or (N,); inf:
    none): δ0 is a measurement of δ with this σ, a term λ(δ − δ0)² of the cost with λ the residual
    variance of the start's two-level step over σ² (the data's units; on a clean edge it moves δ by
    ~1 % of δ − δ0 at σ = 1 px). Returns δ, σ_δ, blur, step b, kink e, residual std, ok (all (N,)
    numpy arrays).

    One jitted XLA computation (``_fit_edges_jit``), on arrays padded to a few shapes (below), so
    that a video's varying column and sample counts reuse a few compiled shapes (the iteration
    count is an argument, not a shape). The model and its Jacobian are evaluated in float32, the
    normal equations solved and the parameters kept in float64; each column's LM damping is its
    own (× 0.3 after a step that lowers its cost, × 10 and no step otherwise).
    """
    d = np.asarray(d, float)
    n, S = d.shape
    # few shapes: every new one costs ~1 s of compilation (a video's first frames, a test's):
    # samples to multiples of 16 up to 128 (the horizon's strips), then two counts per octave
    # (192, 256, 384, …: ≤ 50 % padding; ``padded_size``'s four per octave made the box-by-box
    # waterline test compile for 86 s against 15 s); columns to 8, then two counts per octave
    # (12, 16, 24, …: the cost follows columns × samples, and a frame's 9 boxes padded to 16
    # took 2.0 ms against 1.7 ms at 12)
    shape = (_two_per_octave(n, 8, 8), _two_per_octave(S, 16, 128))
    window = np.broadcast_to(np.asarray(window, float), (n,))
    res = _fit_edges_jit(pad_to(d, shape, 0.0), pad_to(np.asarray(I, float), shape, 0.0),
                         pad_to(np.asarray(valid, bool), shape, False),
                         pad_to(np.asarray(delta0, float), shape[:1], 0.0), pad_to(window, shape[:1], 1.0),
                         float(blur0), float(blur_max), np.int32(n_iter),
                         pad_to(np.broadcast_to(np.asarray(prior_sigma, float), (n,)), shape[:1], np.inf))
    return tuple(np.asarray(r)[:n].copy() for r in res)   # (writable: callers mask them in place)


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
