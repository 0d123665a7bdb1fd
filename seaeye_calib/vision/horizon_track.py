"""The arithmetic of a tracked horizon (``vision.horizon.track_horizon``) as two jitted computations.

A tracked video frame measures the horizon near the previous frame's: a few thousand pixels,
little arithmetic. Done by numpy it was ~200 calls on small arrays, whose overhead cost more than
the arithmetic (4.5 ms a 1080p frame); here each stage is one XLA computation, and numpy only
gathers the image blocks (``horizon_fine.strip_blocks``) and checks the results.

* ``locate`` — where the horizon is now: per column the topmost strong edge in its strip around
  the prior curve (``topmost``) and a robust straight line through those offsets.
* ``measure`` — the fine stage of ``detect_horizon`` around the guide (the prior plus that line):
  the strongest edge near it (``strongest``), the blurred-step model fitted about it
  (``horizon_fine.fit_edges_traced``), the robust polynomial through the points and the curve's
  features, as ``vision.horizon._features`` computes them.

Each function computes what its numpy counterpart computes (``horizon_fine.initial_offsets``,
``horizon_curve.fit_poly``, ``vision.horizon._fine_stage``; the topmost-edge rule is stated in numpy
in tests/test_horizon_track.py) on whole arrays with masks, and the results agree to rounding
(that test). Offsets d are rows below the guide curve
(px); grey levels are the frame's linear-light values; columns u are full-resolution pixels.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.vision.horizon_curve import TUKEY_C
from seaeye_calib.vision.horizon_fine import _spd_solve, fit_edges_traced


# -- pieces (traced) ---------------------------------------------------------------------------
def masked_median(a, mask):
    """Median along the last axis of the entries where ``mask`` (NaN for none): numpy's
    ``horizon_curve.masked_median``."""
    b = jnp.sort(jnp.where(mask, a, jnp.inf), axis=-1)
    n = jnp.count_nonzero(mask, axis=-1)
    lo = jnp.take_along_axis(b, jnp.maximum((n - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = jnp.take_along_axis(b, jnp.maximum(n // 2, 0)[..., None], axis=-1)[..., 0]
    return jnp.where(n > 0, 0.5 * (lo + hi), jnp.nan)


def binned_gradient(d, I, valid, R: int, smooth: float):
    """Each column's grey-level profile in 1-px bins of d (−R … R; an empty bin gets the column's
    mean), smoothed by a Gaussian of σ ``smooth`` bins (scipy's ``gaussian_filter1d``, mode
    "nearest", truncated at 4σ), and its central-difference gradient (0 at the two end bins).
    d, I, valid (N, S); returns the gradient (N, 2R+1) and which bins have samples."""
    N, nb = d.shape[0], 2 * R + 1
    bins = jnp.clip(jnp.round(d).astype(jnp.int32) + R, 0, nb - 1) + nb * jnp.arange(N, dtype=jnp.int32)[:, None]
    sums = jnp.zeros(N * nb).at[bins.ravel()].add(jnp.where(valid, I, 0.0).ravel()).reshape(N, nb)
    cnts = jnp.zeros(N * nb, jnp.int32).at[bins.ravel()].add(valid.ravel().astype(jnp.int32)).reshape(N, nb)
    good = cnts > 0
    col_mean = sums.sum(1, keepdims=True) / jnp.maximum(cnts.sum(1, keepdims=True), 1)
    prof = jnp.where(good, sums / jnp.maximum(cnts, 1), col_mean)
    radius = int(4.0 * smooth + 0.5)
    x = np.arange(-radius, radius + 1)
    k = np.exp(-0.5 / smooth ** 2 * x ** 2)
    k /= k.sum()
    padded = jnp.pad(prof, ((0, 0), (radius, radius)), mode="edge")
    ps = sum(float(k[i]) * padded[:, i:i + nb] for i in range(2 * radius + 1))
    g = jnp.zeros_like(ps).at[:, 1:-1].set(0.5 * (ps[:, 2:] - ps[:, :-2]))
    return g, good


def topmost(d, I, valid, R: int, polarity, smooth: float, share: float):
    """Per column the topmost gradient peak of ``polarity`` at least ``share`` × the column's
    strongest, refined to a fraction of a bin by a parabola through it and its neighbours;
    (offset (N,) px, found (N,): the column has a positive peak)."""
    g, good = binned_gradient(d, I, valid, R, smooth)
    g = jnp.where(good, g * polarity[:, None], 0.0)
    nb = g.shape[1]
    inner = (g[:, 1:-1] > g[:, :-2]) & (g[:, 1:-1] >= g[:, 2:]) & (g[:, 1:-1] > 0)
    peak = jnp.pad(inner, ((0, 0), (1, 1)))
    strongest = jnp.max(jnp.where(peak, g, 0.0), axis=1)
    cand = peak & (g >= share * strongest[:, None])
    j = jnp.clip(jnp.argmax(cand, axis=1), 1, nb - 2)
    at = lambda k: jnp.take_along_axis(g, k[:, None], axis=1)[:, 0]
    gm, g0, gp = at(j - 1), at(j), at(j + 1)
    den = gm - 2 * g0 + gp
    sub = jnp.where(den < 0, 0.5 * (gm - gp) / jnp.where(den < 0, den, -1.0), 0.0)
    return j - R + jnp.clip(sub, -0.5, 0.5), cand.any(axis=1)


def strongest(d, I, valid, R: int, polarity, smooth: float):
    """``horizon_fine.initial_offsets``: the bin offset (N,) of the strongest gradient of
    ``polarity``, the guide (d = 0) preferred a little."""
    g, good = binned_gradient(d, I, valid, R, smooth)
    g = jnp.where(good, g * polarity[:, None], -jnp.inf)
    j = np.arange(2 * R + 1) - R
    score = g * jnp.asarray(1.0 - 0.3 * (j / max(R, 1)) ** 2)[None]
    return (jnp.argmax(score, axis=1) - R).astype(float)


def robust_poly(x, v, sigma, mask, degree: int, n_iter: int, min_scale: float):
    """``horizon_curve.fit_poly`` (no ``init``, no ``prior_w``) of the points where ``mask``:
    Tukey-reweighted least squares in x (already standardised), stopping where it stops.
    Returns the coefficients (highest power first), residuals v − curve (N,), inliers (N,),
    robust scale and the inliers' RMS (px)."""
    pw = mask.astype(float)
    v = jnp.where(mask, v, 0.0)
    sigma = jnp.where(mask, jnp.maximum(sigma, 1e-3), 1.0)
    A = jnp.vander(x, degree + 1)
    eye = 1e-12 * jnp.eye(degree + 1)

    def wlsq(w):
        # normal equations as broadcast sums and the unrolled Cholesky solve: XLA's matrix
        # product and LU solve are a library call each, several times the arithmetic at these
        # (degree + 1)² sizes
        Aw = A * w[:, None]
        M = (Aw[:, :, None] * A[:, None, :]).sum(0) + eye
        return _spd_solve(M[None], (Aw * v[:, None]).sum(0)[None])[0]

    def rscale(r, w):
        m = masked_median(jnp.abs(r), w > 0)
        return jnp.maximum(jnp.where(jnp.isnan(m), jnp.inf, 1.4826 * m), min_scale)

    c = wlsq(pw)
    r = v - A @ c
    sig2 = sigma ** 2

    def step(_, state):
        c, r, scale, done = state
        s_tot = jnp.sqrt(sig2 + scale ** 2)
        a = jnp.square(r / s_tot / TUKEY_C)
        w = pw * jnp.square(jnp.maximum(1.0 - a, 0.0)) / s_tot ** 2
        stop = jnp.count_nonzero(w > 0) <= degree  # fit_poly breaks before refitting
        c_new = wlsq(w)
        r_new = v - A @ c_new
        new_scale = rscale(r_new / jnp.sqrt(1 + (sigma / jnp.maximum(scale, 1e-9)) ** 2), w)
        take = ~done & ~stop & jnp.all(jnp.isfinite(c_new))  # (Cholesky: NaN where singular)
        conv = jnp.abs(new_scale - scale) < 1e-3 * scale
        return (jnp.where(take, c_new, c), jnp.where(take, r_new, r), jnp.where(take, new_scale, scale),
                done | stop | conv)

    c, r, scale, _ = jax.lax.fori_loop(0, n_iter, step, (c, r, rscale(r, pw), jnp.array(False)))
    inl = (jnp.abs(r) <= 3.0 * jnp.sqrt(sigma ** 2 + scale ** 2)) & mask
    n_in = jnp.count_nonzero(inl)
    rms = jnp.where(n_in > 0, jnp.sqrt(jnp.sum(jnp.where(inl, r * r, 0.0)) / jnp.maximum(n_in, 1)), jnp.inf)
    return c, r, inl, scale, rms


# -- the two computations ------------------------------------------------------------------------
@functools.partial(jax.jit, static_argnames=("R",))
def locate(I, r0, vg, v_c, col_ok, inside, x, polarity, band, *, R: int):
    """Stage 1 of ``track_horizon``: per column the topmost strong edge of ``polarity`` within
    ±``band`` px of the prior curve (smoothing σ 0.8 bins, half the strongest peak), and the
    robust line d ≈ c₁x + c₀ through those offsets (8 iterations, scale ≥ 0.3 px).

    I (N, 2R+1, nc), r0, vg, v_c, col_ok: ``strip_blocks`` of the prior curve at N columns
    (R = ⌈band⌉); inside (N,) the columns used (the prior near the image); x (N,) the columns in
    the prior curve's standardised coordinate.
    Returns [columns with an edge, line inliers, c₁, c₀]."""
    N, nr, _ = I.shape
    rows = r0[:, None] + jnp.arange(nr)
    d = rows[:, :, None] - vg[:, None, :]
    valid = ((jnp.abs(d) <= band) & (jnp.abs(rows - jnp.round(v_c)[:, None]) <= R)[:, :, None] & col_ok[:, None, :]
             & inside[:, None, None])
    off, found = topmost(d.reshape(N, -1), I.reshape(N, -1), valid.reshape(N, -1), R,
                         jnp.broadcast_to(polarity, (N,)).astype(float), 0.8, 0.5)
    c, _, inl, _, _ = robust_poly(x, off, jnp.ones_like(off), found, 1, 8, 0.3)
    return jnp.concatenate([jnp.stack([jnp.count_nonzero(found), jnp.count_nonzero(inl)]).astype(float), c])


@functools.partial(jax.jit, static_argnames=("R_s", "R_w", "degree"))
def measure(I, r0, vg, v_c, col_ok, col_in, x, polarity, h, search, window, blur0, *,
            R_s: int, R_w: int, degree: int):
    """Stage 2 of ``track_horizon``: ``detect_horizon``'s one-pass fine stage around a guide
    curve, for N columns at once.

    I (N, nr, nc): each column's block (``strip_blocks``: rows r0 (N,) onwards, nr ≥ 2(R_s + R_w
    + 1) + 1 rows about the guide's row); vg (N, nc) the guide's rows at the block's pixel
    columns, v_c (N,) at the column itself; col_ok (N, nc) the pixel columns of the strip;
    col_in (N,) the columns used (the guide inside the image); x (N,) the columns standardised,
    (u − u0)/half_width with u0 = half_width = (W − 1)/2; h the image height.

    1. The strongest edge of ``polarity`` within ±``search`` px of the guide (rows base ± R_s),
       to the bin: δ₀.
    2. The edge model in the rows round(v_c + δ₀) ± R_w, samples within ``window`` px of δ₀,
       started at δ₀ with blur ``blur0`` (6 Levenberg–Marquardt iterations): v = v_c + δ; a point
       is kept where the fit is good, its step has the polarity and σ_v < 2 px.
    3. The robust polynomial of ``degree`` through the kept points (12 iterations, scale ≥ 0.05
       px) and the features ``_features`` reports.

    Returns (3, N) [v, σ_v, inlier] per column, the curve's coefficients (highest power first, in
    x) and [points kept, inliers, coverage, span, RMS (px), contrast/noise, blur (px), step]
    (as ``_features``: over the inliers; NaN blur when there are none)."""
    N, nr, nc = I.shape
    pol = jnp.broadcast_to(polarity, (N,)).astype(float)
    rows = r0[:, None] + jnp.arange(nr)  # (N, nr)
    base = jnp.round(v_c)
    d = rows[:, :, None] - vg[:, None, :]
    ok_s = (jnp.abs(d) <= search) & (jnp.abs(rows - base[:, None]) <= R_s)[:, :, None] & col_ok[:, None, :]
    delta0 = strongest(d.reshape(N, -1), I.reshape(N, -1), ok_s.reshape(N, -1), R_s, pol, 0.8)
    # the window's rows, as a block of their own would have them (moved inside the image)
    nw = 2 * R_w + 1
    base_w = jnp.round(v_c + delta0)
    r0_w = jnp.clip(base_w - R_w, 0, h - nw).astype(r0.dtype)
    take = jnp.clip(r0_w - r0, 0, nr - nw)[:, None] + jnp.arange(nw)  # (N, nw)
    I_w = jnp.take_along_axis(I, take[:, :, None], axis=1)
    rows_w = (r0_w[:, None] + jnp.arange(nw)).astype(float)
    d_w = rows_w[:, :, None] - vg[:, None, :]
    ok_w = ((jnp.abs(d_w - delta0[:, None, None]) <= window) & (jnp.abs(rows_w - base_w[:, None]) <= R_w)[:, :, None]
            & col_ok[:, None, :])
    delta, sig, blur, step, _, noise, ok = fit_edges_traced(
        d_w.reshape(N, -1), I_w.reshape(N, -1), ok_w.reshape(N, -1), delta0, jnp.full(N, window), blur0, 8.0,
        6, jnp.full(N, jnp.inf))
    ok &= (pol * step > 0) & (sig < 2.0) & col_in
    v = v_c + delta
    c, _, inl, _, rms = robust_poly(x, v, sig, ok, degree, 12, 0.05)
    vc = jnp.polyval(c, x)
    n_in = jnp.count_nonzero(inl)
    has = n_in > 0
    n_cross = jnp.maximum(jnp.count_nonzero(col_in & (vc >= 0) & (vc <= h - 1)), 1)
    # span: of the inliers' columns over the used columns' (x is u up to a scale and offset)
    width = jnp.max(jnp.where(col_in, x, -jnp.inf)) - jnp.min(jnp.where(col_in, x, jnp.inf))
    span = (jnp.max(jnp.where(inl, x, -jnp.inf)) - jnp.min(jnp.where(inl, x, jnp.inf))) / width
    snr = masked_median(jnp.abs(step) / jnp.maximum(noise, 0.3), inl)
    features = jnp.stack([jnp.count_nonzero(ok), n_in, n_in / n_cross, jnp.where(has, span, 0.0), rms,
                          jnp.where(has, snr, 0.0), masked_median(blur, inl),
                          jnp.where(has, masked_median(step, inl), 0.0)]).astype(float)
    return jnp.stack([v, sig, inl.astype(float)]), c, features
