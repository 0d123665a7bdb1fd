"""Sub-pixel waterline of a detected vessel: the hull–sea boundary below the middle of its box.

The thesis (§3.4.2) widened the box downwards, blurred it (3×3) and took Canny edges to find the
middle point of the vessel's bottom. Here the same region is measured to a fraction of a pixel:

1. **Region.** The middle half of the box's columns (at least one column), rows from above the box
   bottom (≤ 0.6 × the box height, so that a small hull's top edge stays out) to a few pixels below
   it. Intensities are made linear (display gamma 2.2 undone for colour frames, as in
   ``horizon_fine``: optics blur in linear light, so an edge fitted in encoded values moves towards
   its dark side by a fraction of the blur).
2. **Guide.** Per column, in the lightly smoothed profile, the *lowest* gradient peak near the
   box bottom that is at least half as strong as the column's strongest (a detector's box may end
   on a superstructure above a low-contrast hull, or include a little sea), refined by a parabola;
   the polarity is the majority sign of those edges; a robust straight line v_g(u) through them
   (a hull seen at an angle has a slanted waterline).
3. **Edge model.** Every pixel gives a sample (d, I), d = v − v_g(u) its offset from the guide in
   its own column, and ``horizon_fine.fit_edges`` fits the 1-D blurred step
   I(d) = a + c·x + b·Φ(x/σ) + e·H(x; σ), x = d − δ, by Levenberg–Marquardt. The waterline is
   v = v_g(u) + δ at u = the middle column of the box; σ_v from the Gauss–Newton covariance
   (scaled by the residual variance).
4. **Checks.** The step must have the polarity found in 2, a contrast of at least ``min_snr`` times
   the residual noise, a blur within [0.3, ``max_blur``] px and δ inside the window; otherwise, or
   when the box bottom lies on the horizon (hull-down: the waterline is not in view), the result is
   the box bottom (found = False, method "box-bottom").

Pixel convention: docs/conventions.md ((0, 0) is the centre of the top-left pixel); v is the row of
the boundary in those coordinates (a hull covering rows ≤ Y in continuous coordinates gives v = Y).

SYNOPSIS
    wl = refine_waterline(image_bgr, det.box, horizon_v=scene.horizon_v)
    wl.u, wl.v, wl.sigma_px, wl.found, wl.method     # float, float, float, bool, "edge" | "box-bottom"
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from seaeye_calib.vision.horizon_fine import fit_edges

_W_BGR = np.array([0.114, 0.587, 0.299])


@dataclass(frozen=True)
class Waterline:
    """The waterline point of one detection.

    u, v: pixel (sub-pixel v); sigma_px: 1-σ uncertainty of v; found: an edge was measured;
    method: "edge" (fitted) or "box-bottom" (fallback: the box's bottom edge, centre column);
    blur_px, contrast, snr: diagnostics of the fit (NaN for the fallback).
    """

    u: float
    v: float
    sigma_px: float
    found: bool
    method: str
    blur_px: float = float("nan")
    contrast: float = float("nan")
    snr: float = float("nan")
    reason: str = ""  # why the fallback was taken ("" when found)


@dataclass(frozen=True)
class WaterlineSettings:
    """Parameters of ``refine_waterline`` (defaults measured, docs/detector.md)."""

    gamma: float | None = None  # None: 2.2 for colour frames, 1.0 (linear) for grey ones
    column_share: float = 0.5  # the middle share of the box's columns that is measured
    max_columns: int = 64  # at most this many columns (evenly spread) are fitted
    above_share: float = 0.6  # rows above the box bottom: ≤ this × box height …
    above_max_px: float = 3.0  # … and ≤ this (the hull above its waterline is rarely uniform)
    below_px: float = 3.5  # rows below the guide fitted
    search_px: float = 3.0  # the waterline is searched this far above and below the box bottom …
    search_share: float = 0.2  # … and down to this share of the box height below it …
    search_max_px: float = 6.0  # … but never further (waves below a big hull)
    lowest_edge_share: float = 0.5  # the lowest edge at least this strong (× the column's strongest) wins
    max_slope: float = 0.5  # |dv/du| of the guide; steeper fits are replaced by a level guide
    max_blur: float = 4.0
    min_snr: float = 4.0  # |step| ≥ min_snr × residual noise
    max_sigma_px: float = 1.0  # a fit less certain than this is not taken
    hull_down_px: float = 0.5  # a box bottom within this of the horizon has no waterline in view


def _linear_patch(image: np.ndarray, r0: int, r1: int, c0: int, c1: int, gamma: float | None) -> np.ndarray:
    """Linear-light grey values (0–255 scale) of image[r0:r1, c0:c1]."""
    a = np.asarray(image)
    patch = a[r0:r1, c0:c1]
    if a.ndim == 3:
        g = 2.2 if gamma is None else gamma
        scale = 65535.0 if a.dtype == np.uint16 else (1.0 if a.dtype.kind == "f" and a.max() <= 1.0 else 255.0)
        x = patch[..., :3].astype(np.float64) / scale
        lin = np.clip(x, 0, None) ** g
        return 255.0 * (lin @ _W_BGR)
    g = 1.0 if gamma is None else gamma
    scale = 65535.0 if a.dtype == np.uint16 else (1.0 if a.dtype.kind == "f" and a.max() <= 1.0 else 255.0)
    return 255.0 * (np.clip(patch.astype(np.float64) / scale, 0, None) ** g)


def _fallback(box, reason: str) -> Waterline:
    x0, y0, x1, y1 = box
    h = max(y1 - y0, 1.0)
    return Waterline(u=0.5 * (x0 + x1), v=float(y1), sigma_px=float(max(1.0, 0.15 * h)), found=False,
                     method="box-bottom", reason=reason)


def refine_waterline(image: np.ndarray, box, *, horizon_v: np.ndarray | None = None, scene=None,
                     settings: WaterlineSettings | None = None) -> Waterline:
    """Sub-pixel waterline point (u, v) of the vessel in ``box`` (x0, y0, x1, y1), module docstring.

    ``horizon_v``: (W,) horizon row per column (or taken from ``scene.horizon_v``); used to refuse
    hull-down boxes, whose bottom is the horizon. Returns a ``Waterline``; never raises for a box
    partly or wholly outside the image (the fallback is returned).
    """
    st = settings or WaterlineSettings()
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}")
    H, W = img.shape[:2]
    x0, y0, x1, y1 = (float(b) for b in box)
    if not (x1 > x0 and y1 > y0) or x1 < -0.5 or x0 > W - 0.5 or y1 < -0.5 or y0 > H - 0.5:
        return _fallback((x0, y0, x1, y1), "outside the image")
    u_mid = 0.5 * (x0 + x1)
    if horizon_v is None and scene is not None:
        horizon_v = getattr(scene, "horizon_v", None)
    if horizon_v is not None:
        hv = np.asarray(horizon_v, float)
        if hv.shape == (W,):
            h_at = float(np.interp(u_mid, np.arange(W), hv))
            if np.isfinite(h_at) and y1 - 0.5 <= h_at + st.hull_down_px:
                return _fallback((x0, y0, x1, y1), "hull-down")
    bw, bh = x1 - x0, y1 - y0
    # columns: the middle share of the hull (pixel centres inside the box)
    half = 0.5 * max(st.column_share * bw, 1.0)
    c_lo = int(np.ceil(u_mid - half - 1e-9))
    c_hi = int(np.floor(u_mid + half + 1e-9))
    if c_hi < c_lo:
        c_lo = c_hi = int(round(u_mid))
    c_lo, c_hi = max(c_lo, 0), min(c_hi, W - 1)
    if c_hi < c_lo:
        return _fallback((x0, y0, x1, y1), "no columns")
    cols = np.arange(c_lo, c_hi + 1)
    if cols.size > st.max_columns:
        cols = np.unique(np.round(np.linspace(c_lo, c_hi, st.max_columns)).astype(int))
    up = float(np.clip(st.above_share * bh, 1.5, st.above_max_px))
    r0 = int(max(0, np.floor(y1 - up - st.search_px - 2)))
    r1 = int(min(H, np.ceil(y1 + st.below_px + min(max(st.search_px, st.search_share * bh), st.search_max_px)) + 2))
    if r1 - r0 < 5:
        return _fallback((x0, y0, x1, y1), "too few rows")
    lin = _linear_patch(img, r0, r1, int(cols[0]), int(cols[-1]) + 1, st.gamma)[:, cols - cols[0]]  # (R, C)
    rows = np.arange(r0, r1, dtype=float)

    # guide: per column, the lowest strong edge near the box bottom (a detector's box may end on a
    # superstructure above a low-contrast hull, or include a little sea), sub-pixel by a parabola
    prof = gaussian_filter1d(lin, 0.7, axis=0, mode="nearest")
    g = np.zeros_like(prof)
    g[1:-1] = 0.5 * (prof[2:] - prof[:-2])
    ag = np.abs(g)
    lo = y1 - 0.5 - min(st.search_px, 0.5 * bh)
    hi = y1 - 0.5 + min(max(st.search_px, st.search_share * bh), st.search_max_px)
    win = ((rows >= lo) & (rows <= hi))[:, None]
    peak = np.zeros_like(ag, bool)
    peak[1:-1] = (ag[1:-1] >= ag[:-2]) & (ag[1:-1] >= ag[2:])
    strongest = np.max(np.where(win & peak, ag, 0.0), axis=0)
    cand = peak & win & (ag >= st.lowest_edge_share * strongest[None, :]) & (strongest[None, :] > 0)
    has = cand.any(axis=0)
    if not has.any():
        return _fallback((x0, y0, x1, y1), "no edge")
    k = len(rows) - 1 - np.argmax(cand[::-1], axis=0)  # lowest candidate row per column
    ci = np.arange(len(cols))
    kk = np.clip(k, 1, len(rows) - 2)
    gm, g0, gp = ag[kk - 1, ci], ag[kk, ci], ag[kk + 1, ci]
    den = gm - 2 * g0 + gp
    off = np.where(den < 0, 0.5 * (gm - gp) / np.where(den < 0, den, -1.0), 0.0)
    v_col = rows[kk] + np.clip(off, -0.5, 0.5)
    pol = float(np.sign(np.median(g[kk, ci][has])))  # + : brighter below (a dark hull on the sea)
    if pol == 0:
        return _fallback((x0, y0, x1, y1), "no polarity")
    good = has & (np.sign(g[kk, ci]) == pol)
    if good.sum() == 0:
        return _fallback((x0, y0, x1, y1), "no edge of that polarity")
    uu = cols[good].astype(float)
    vc = v_col[good]
    if uu.size >= 4 and np.ptp(uu) > 0:
        slope, icpt = _robust_line(uu - u_mid, vc)
    else:
        slope, icpt = 0.0, float(np.median(vc))
    if abs(slope) > st.max_slope:
        slope, icpt = 0.0, float(np.median(vc))

    # the window above the edge ends short of the next edge up (a thin hull under a bright
    # superstructure): per column, the nearest gradient peak above at least half as strong
    above_peak = peak & (ag >= 0.5 * ag[kk, ci][None, :]) & (np.arange(len(rows))[:, None] < kk[None, :] - 1)
    has_up = above_peak[:, good].any(axis=0)
    if has_up.any():
        k_up = len(rows) - 1 - np.argmax(above_peak[::-1][:, good], axis=0)
        dist = (kk[good] - k_up)[has_up]
        if has_up.mean() >= 0.5:
            up = float(np.clip(np.median(dist) - 1.0, 1.0, up))

    # samples relative to the guide, fitted by the blurred-step model
    guide = icpt + slope * (cols - u_mid)  # (C,)
    d = rows[:, None] - guide[None, :]
    valid = (d >= -up) & (d <= st.below_px)
    dd, II, vv = d.T.reshape(1, -1), lin.T.reshape(1, -1), valid.T.reshape(1, -1)
    if vv.sum() < 12:
        return _fallback((x0, y0, x1, y1), "too few samples")
    window = max(up, st.below_px) + 1.0
    delta, sig, blur, step, kink, noise, ok = fit_edges(dd, II, vv, np.zeros(1), window=window, blur0=1.0,
                                                       n_iter=10, blur_max=st.max_blur)
    delta, sig, blur, step, noise = float(delta[0]), float(sig[0]), float(blur[0]), float(step[0]), float(noise[0])
    snr = abs(step) / max(noise, 1e-6)
    checks = [(bool(ok[0]) and np.isfinite(sig), "fit failed"), (np.sign(step) == pol, "polarity changed"),
              (snr >= st.min_snr, "weak edge"), (0.3 <= blur <= st.max_blur, "blur out of range"),
              (-up + 0.5 <= delta <= st.below_px - 0.5, "edge at the window's end"),
              (sig <= st.max_sigma_px, "uncertain")]
    for passed, why in checks:
        if not passed:
            return _fallback((x0, y0, x1, y1), why)
    return Waterline(u=u_mid, v=icpt + delta, sigma_px=max(sig, 0.01), found=True, method="edge",
                     blur_px=blur, contrast=abs(step), snr=snr)


def _robust_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Slope and intercept of y ≈ a + b·x: least squares after dropping points more than 3 MAD (≥ 0.5
    px) from a first fit, twice."""
    keep = np.ones(x.size, bool)
    b, a = 0.0, float(np.median(y))
    for _ in range(3):
        if keep.sum() < 3:
            break
        A = np.c_[np.ones(keep.sum()), x[keep]]
        a, b = np.linalg.lstsq(A, y[keep], rcond=None)[0]
        res = y - (a + b * x)
        mad = 1.4826 * np.median(np.abs(res[keep]))
        keep = np.abs(res) <= max(3 * mad, 0.5)
    return float(b), float(a)
