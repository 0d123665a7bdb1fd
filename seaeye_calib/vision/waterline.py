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
   I(d) = a + c·x + b·Φ(x/σ) + e·H(x; σ), x = d − δ, by Levenberg–Marquardt, with the guide's own
   δ = 0 ± ``guide_sigma_px`` as one more term of the cost (MAP: the guide's gradient peak is a
   measurement of the edge too; without it, a small far hull's fit drifts onto sea texture in the
   window or is refused at the window's end — measured in docs/detector.md). The waterline is
   v = v_g(u) + δ at u = the middle column of the box; its fit σ from the Gauss–Newton
   covariance (scaled by the residual variance), and ``sigma_px`` that combined with what the fit
   cannot see (``WaterlineSettings``: the model's misfit, the slant times the box centre's offset
   from the hull centre, small hulls).
4. **Checks.** The step must have the polarity found in 2, a contrast of at least ``min_snr`` times
   the residual noise, a blur within [0.3, ``max_blur``] px and δ inside the window; otherwise, or
   when the box bottom lies on the horizon (hull-down: the waterline is not in view), the result is
   the box bottom (found = False, method "box-bottom").

Pixel convention: docs/conventions.md ((0, 0) is the centre of the top-left pixel); v is the row of
the boundary in those coordinates (a hull covering rows ≤ Y in continuous coordinates gives v = Y).

SYNOPSIS
    wl = refine_waterline(image_bgr, det.box, horizon_v=scene.horizon_v)
    wl.u, wl.v, wl.sigma_px, wl.found, wl.method     # float, float, float, bool, "edge" | "box-bottom"
    wls = refine_waterlines(image_bgr, [d.box for d in dets], horizon_v=scene.horizon_v)  # all at once
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from seaeye_calib.vision.horizon_curve import masked_median
from seaeye_calib.vision.horizon_fine import fit_edges

_W_BGR = np.array([0.114, 0.587, 0.299])
W_BIG = np.iinfo(np.int64).max  # a column index above any image's


@dataclass(frozen=True)
class Waterline:
    """The waterline point of one detection.

    u, v: pixel (sub-pixel v); sigma_px: 1-σ uncertainty of v (the fit's own, ``fit_sigma_px``,
    combined with the model's, ``WaterlineSettings.model_sigma_px`` …); found: an edge was measured;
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
    fit_sigma_px: float = float("nan")  # the edge fit's own 1-σ of v (Gauss–Newton; NaN for the fallback)
    u_sigma_px: float = 0.0  # 1-σ of the hull centre's column about u (the box centre): the vessel's own

    @property
    def frame_sigma_px(self) -> float:
        """The share of ``sigma_px`` that is new in every frame: the edge fit's own σ (all of it for
        a fallback, whose box bottom moves with the detector's blobs)."""
        return min(self.fit_sigma_px, self.sigma_px) if math.isfinite(self.fit_sigma_px) else self.sigma_px

    @property
    def kept_sigma_px(self) -> float:
        """The rest of ``sigma_px``, which a vessel keeps frame after frame (the model's misfit, the
        slant × centre offset, a small hull's sea texture)."""
        return math.sqrt(max(self.sigma_px ** 2 - self.frame_sigma_px ** 2, 0.0))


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
    search_share: float = 0.2  # … and this share of the box height above and below it …
    search_max_px: float = 6.0  # … but never further (waves below a big hull; never above half the box)
    lowest_edge_share: float = 0.5  # the lowest edge at least this strong (× the column's strongest) wins
    max_slope: float = 0.5  # |dv/du| of the guide; steeper fits are replaced by a level guide
    max_blur: float = 4.0
    min_snr: float = 4.0  # |step| ≥ min_snr × residual noise
    max_sigma_px: float = 1.0  # a fit less certain than this (its own σ) is not taken
    guide_sigma_px: float = 1.0  # the guide's own δ = 0, ± this, is a term of the edge fit's cost
    # sigma_px = √(fit σ² + model σ² + (slope · centre σ)² + small-hull σ²): what the fit's own σ
    # does not see — a hull's shape beside the model's straight step; the slant of the waterline
    # times how far the box centre may be from the hull centre's column (the range is of the hull
    # centre's waterline point); on a small far hull, sea texture taken for its edge. Measured on
    # simulated hulls (docs/detector.md; the fit's σ alone: median |v − v_true| / σ 1.2–2, 6 beyond 5 km)
    model_sigma_px: float = 0.08
    # the box centre is not the hull centre's line of sight (the hull's outline, superstructures,
    # its aspect): 1-σ of the column as a share of the box width (``Waterline.u_sigma_px``).
    # Measured on the demo data: median |u_box − u_true| / width 0.03–0.04 below 1 km, 0.01–0.045
    # beyond. The bearings' median |error| / σ at 0–1 km on the thesis-sd demo (`seaeye evaluate`,
    # column brg|e|/σ; 0.67 if honest): 1.54 with σ_u = 0.5 px alone, 0.73 with this share
    centre_share: float = 0.025
    small_hull_sigma_px: float = 1.1  # all of it at ≤ small_hull_px[0] px of box height, none from [1]
    small_hull_px: tuple = (4.5, 8.0)
    hull_down_px: float = 0.5  # a box bottom within this of the horizon has no waterline in view


_LUTS: dict = {}


def _lut(dtype, gamma: float, colour: bool) -> np.ndarray:
    """Tables of the linear-light grey value (0–255 scale) of each code value of an 8- or 16-bit
    frame: (3, 2^bits) per BGR channel, 255·w_c·(V/scale)^γ, for colour; (2^bits,) for grey."""
    key = (np.dtype(dtype).str, float(gamma), colour)
    if key not in _LUTS:
        v = np.arange(np.iinfo(dtype).max + 1, dtype=np.float64) / float(np.iinfo(dtype).max)
        lin = 255.0 * np.power(v, gamma)
        _LUTS[key] = _W_BGR[:, None] * lin[None] if colour else lin
    return _LUTS[key]


def _linear(px: np.ndarray, image: np.ndarray, gamma: float | None) -> np.ndarray:
    """Linear-light grey values (0–255 scale, float64) of pixels ``px`` (…, [3+]) gathered from
    ``image``: gamma ``gamma`` (default 2.2 for colour frames, 1 for grey) undone, then the BT.601
    mix of the colour channels (after undoing the gamma: a colour edge stays where it is).
    8- and 16-bit frames by table lookup; float frames are 0…1 when their maximum is ≤ 1, else
    0…255."""
    a = image
    colour = a.ndim == 3
    g = (2.2 if colour else 1.0) if gamma is None else float(gamma)
    if a.dtype in (np.uint8, np.uint16):
        lut = _lut(a.dtype, g, colour)
        if not colour:
            return lut[px]
        return lut[0][px[..., 0]] + lut[1][px[..., 1]] + lut[2][px[..., 2]]
    scale = 65535.0 if a.dtype == np.uint16 else (1.0 if a.dtype.kind == "f" and a.max() <= 1.0 else 255.0)
    if colour:
        x = px[..., :3].astype(np.float64) / scale
        return 255.0 * (np.clip(x, 0, None) ** g @ _W_BGR)
    return 255.0 * (np.clip(px.astype(np.float64) / scale, 0, None) ** g)


def box_bottom_sigma_px(box) -> float:
    """1-σ (px) of a waterline taken from a box's bottom: 1 px, or 15 % of the box height when more
    (a big hull's box ends anywhere on its bow wave)."""
    return float(max(1.0, 0.15 * max(float(box[3]) - float(box[1]), 1.0)))


def _fallback(box, reason: str) -> Waterline:
    x0, y0, x1, y1 = box
    return Waterline(u=0.5 * (x0 + x1), v=float(y1), sigma_px=box_bottom_sigma_px(box), found=False,
                     method="box-bottom", reason=reason)


def refine_waterline(image: np.ndarray, box, *, horizon_v: np.ndarray | None = None, scene=None,
                     settings: WaterlineSettings | None = None) -> Waterline:
    """Sub-pixel waterline point (u, v) of the vessel in ``box`` (x0, y0, x1, y1), module docstring.

    ``horizon_v``: (W,) horizon row per column (or taken from ``scene.horizon_v``); used to refuse
    hull-down boxes, whose bottom is the horizon. Returns a ``Waterline``; never raises for a box
    partly or wholly outside the image (the fallback is returned). One box of
    ``refine_waterlines`` (the same numbers).
    """
    return refine_waterlines(image, [box], horizon_v=horizon_v, scene=scene, settings=settings)[0]


@dataclass(frozen=True)
class _Roi:
    """One box's measurement region: image rows r0 … r1 − 1, the columns ``cols``."""

    i: int  # index of the box in the call
    box: tuple
    u_mid: float
    cols: np.ndarray
    r0: int
    r1: int
    up: float  # rows above the guide fitted (before the look for an edge above)


def refine_waterlines(image: np.ndarray, boxes, *, horizon_v: np.ndarray | None = None, scene=None,
                      settings: WaterlineSettings | None = None) -> list[Waterline]:
    """``refine_waterline`` of every box of one frame, in one batch: [Waterline] in box order.

    The boxes' regions are gathered into one padded (B, R, C) stack (rows and columns beyond a
    box's own region repeat its last ones and are masked out) and every step of the module
    docstring is done for all boxes at once; the edge models are fitted in one
    ``horizon_fine.fit_edges`` call. A box's result depends only on its own pixels (the padding
    is masked; only the order of floating-point sums can differ from a batch of one, ~1e-7).
    """
    st = settings or WaterlineSettings()
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}")
    if img.ndim == 3 and img.shape[2] < 3:
        img = img[..., 0]
    H, W = img.shape[:2]
    if horizon_v is None and scene is not None:
        horizon_v = getattr(scene, "horizon_v", None)
    hv = None
    if horizon_v is not None:
        hv = np.asarray(horizon_v, float)
        if hv.shape != (W,):
            hv = None
    out: list = [None] * len(boxes)
    rois: list[_Roi] = []
    for i, box in enumerate(boxes):
        x0, y0, x1, y1 = b = tuple(float(x) for x in box)
        if not (x1 > x0 and y1 > y0) or x1 < -0.5 or x0 > W - 0.5 or y1 < -0.5 or y0 > H - 0.5:
            out[i] = _fallback(b, "outside the image")
            continue
        u_mid = 0.5 * (x0 + x1)
        if hv is not None:
            h_at = float(np.interp(u_mid, np.arange(W), hv))
            if np.isfinite(h_at) and y1 - 0.5 <= h_at + st.hull_down_px:
                out[i] = _fallback(b, "hull-down")
                continue
        bw, bh = x1 - x0, y1 - y0
        # columns: the middle share of the hull (pixel centres inside the box)
        half = 0.5 * max(st.column_share * bw, 1.0)
        c_lo = int(math.ceil(u_mid - half - 1e-9))
        c_hi = int(math.floor(u_mid + half + 1e-9))
        if c_hi < c_lo:
            c_lo = c_hi = int(round(u_mid))
        c_lo, c_hi = max(c_lo, 0), min(c_hi, W - 1)
        if c_hi < c_lo:
            out[i] = _fallback(b, "no columns")
            continue
        cols = np.arange(c_lo, c_hi + 1)
        if cols.size > st.max_columns:
            cols = np.unique(np.round(np.linspace(c_lo, c_hi, st.max_columns)).astype(int))
        up = float(np.clip(st.above_share * bh, 1.5, st.above_max_px))
        reach = min(max(st.search_px, st.search_share * bh), st.search_max_px)
        r0 = int(max(0, math.floor(y1 - up - min(reach, 0.5 * bh) - 2)))
        r1 = int(min(H, math.ceil(y1 + st.below_px + reach) + 2))
        if r1 - r0 < 5:
            out[i] = _fallback(b, "too few rows")
            continue
        rois.append(_Roi(i, b, u_mid, cols, r0, r1, up))
    if rois:
        for roi, wl in zip(rois, _refine_batch(img, rois, st)):
            out[roi.i] = wl
    return [replace(wl, u_sigma_px=_centre_sigma(box, st)) for wl, box in zip(out, boxes)]


def _centre_sigma(box, st: WaterlineSettings) -> float:
    """1-σ (px) of the hull centre's column about the box centre (``WaterlineSettings.centre_share``)."""
    return st.centre_share * max(float(box[2]) - float(box[0]), 0.0)


def _refine_batch(img, rois: list[_Roi], st: WaterlineSettings) -> list[Waterline]:
    """Steps 2–4 of the module docstring for the regions ``rois`` (all boxes at once)."""
    B = len(rois)
    nR = np.array([r.r1 - r.r0 for r in rois])
    nC = np.array([r.cols.size for r in rois])
    Rm, Cm = int(nR.max()), int(nC.max())
    ri = np.arange(Rm)
    ci = np.arange(Cm)
    r0 = np.array([r.r0 for r in rois])
    # pixel indices, the padding repeating a region's last row / column (so that the "nearest"
    # smoothing below sees at a region's bottom what it would see on the region alone)
    RI = r0[:, None] + np.minimum(ri[None], nR[:, None] - 1)  # (B, Rm)
    CI = np.stack([r.cols[np.minimum(ci, r.cols.size - 1)] for r in rois])  # (B, Cm)
    lin = _linear(img[RI[:, :, None], CI[:, None, :]], img, st.gamma)  # (B, Rm, Cm)
    rows = (r0[:, None] + ri[None]).astype(float)  # (B, Rm) image rows (beyond nR: padding)
    row_ok = ri[None] < nR[:, None]  # (B, Rm)
    col_ok = ci[None] < nC[:, None]  # (B, Cm)
    x0, y0, x1, y1 = (np.array([r.box[k] for r in rois]) for k in range(4))
    bh = y1 - y0
    u_mid = np.array([r.u_mid for r in rois])
    up = np.array([r.up for r in rois])

    # guide: per column, the lowest strong edge near the box bottom (a detector's box may end on a
    # superstructure above a low-contrast hull, or include a little sea), sub-pixel by a parabola
    prof = gaussian_filter1d(lin, 0.7, axis=1, mode="nearest")
    g = np.zeros_like(prof)
    g[:, 1:-1] = 0.5 * (prof[:, 2:] - prof[:, :-2])
    inner = (ri[None] >= 1) & (ri[None] <= nR[:, None] - 2)  # rows with a central difference
    g *= inner[:, :, None]
    ag = np.abs(g)
    # a detector's box bottom may lie below the waterline as well as above it (the classical one's
    # is +1.3 … +1.9 px low, a big near hull's up to +4 px): the search reaches as far both ways
    reach = np.minimum(np.maximum(st.search_px, st.search_share * bh), st.search_max_px)
    lo = y1 - 0.5 - np.minimum(reach, 0.5 * bh)
    hi = y1 - 0.5 + reach
    win = ((rows >= lo[:, None]) & (rows <= hi[:, None]) & row_ok)[:, :, None]  # (B, Rm, 1)
    peak = np.zeros(ag.shape, bool)
    peak[:, 1:-1] = (ag[:, 1:-1] >= ag[:, :-2]) & (ag[:, 1:-1] >= ag[:, 2:])
    peak &= inner[:, :, None]
    strongest = np.max(np.where(win & peak, ag, 0.0), axis=1)  # (B, Cm)
    cand = (peak & win & (ag >= st.lowest_edge_share * strongest[:, None, :]) & (strongest[:, None, :] > 0)
            & col_ok[:, None, :])
    has = cand.any(axis=1)  # (B, Cm)
    k = Rm - 1 - np.argmax(cand[:, ::-1], axis=1)  # lowest candidate row per column
    kk = np.clip(k, 1, np.maximum(nR - 2, 1)[:, None])
    take = lambda a, idx: np.take_along_axis(a, idx[:, None, :], axis=1)[:, 0]
    gm, g0, gp = take(ag, kk - 1), take(ag, kk), take(ag, kk + 1)
    den = gm - 2 * g0 + gp
    off = np.where(den < 0, 0.5 * (gm - gp) / np.where(den < 0, den, -1.0), 0.0)
    v_col = np.take_along_axis(rows, kk, axis=1) + np.clip(off, -0.5, 0.5)  # (B, Cm)
    gk = take(g, kk)
    pol = np.sign(masked_median(gk, has))  # + : brighter below (a dark hull on the sea); NaN: no edge
    good = has & (np.sign(gk) == pol[:, None])
    cols = CI.astype(float) - u_mid[:, None]
    slope, icpt = _robust_lines(cols, v_col, good)
    med_v = masked_median(v_col, good)
    spread = np.where(good, CI, -1).max(1) - np.where(good, CI, W_BIG).min(1)
    few = (good.sum(1) < 4) | (spread <= 0) | (np.abs(slope) > st.max_slope)
    slope, icpt = np.where(few, 0.0, slope), np.where(few, med_v, icpt)

    # the window above the edge ends short of the next edge up (a thin hull under a bright
    # superstructure): per column, the nearest gradient peak above at least half as strong
    above_peak = peak & (ag >= 0.5 * g0[:, None, :]) & (ri[None, :, None] < kk[:, None, :] - 1) & good[:, None, :]
    has_up = above_peak.any(axis=1)  # (B, Cm), only good columns
    k_up = Rm - 1 - np.argmax(above_peak[:, ::-1], axis=1)
    n_good = np.maximum(good.sum(1), 1)
    share_up = has_up.sum(1) / n_good
    med_dist = masked_median((kk - k_up).astype(float), has_up)
    up = np.where(has_up.any(1) & (share_up >= 0.5), np.clip(med_dist - 1.0, 1.0, up), up)

    # samples relative to the guide, fitted by the blurred-step model (columns first, as one strip)
    guide = icpt[:, None] + slope[:, None] * cols  # (B, Cm)
    d = rows[:, :, None] - guide[:, None, :]  # (B, Rm, Cm)
    valid = (d >= -up[:, None, None]) & (d <= st.below_px) & row_ok[:, :, None] & col_ok[:, None, :]
    vv = valid.transpose(0, 2, 1).reshape(B, -1)
    n_samp = vv.sum(1)
    # only the samples in the window, moved to the front in their order (the model's cost is per
    # sample, and most of a padded region lies outside the window)
    order = np.argsort(~vv, axis=1, kind="stable")[:, :max(int(n_samp.max()), 1)]
    dd = np.take_along_axis(d.transpose(0, 2, 1).reshape(B, -1), order, axis=1)
    II = np.take_along_axis(lin.transpose(0, 2, 1).reshape(B, -1), order, axis=1)
    vv = np.arange(order.shape[1])[None] < n_samp[:, None]
    window = np.maximum(up, st.below_px) + 1.0
    fit = np.flatnonzero(has.any(1) & (pol != 0) & np.isfinite(pol) & good.any(1) & (n_samp >= 12))
    res = {}
    if fit.size:
        res = dict(zip(fit, zip(*fit_edges(dd[fit], II[fit], vv[fit], np.zeros(fit.size), window=window[fit],
                                           blur0=1.0, n_iter=10, blur_max=st.max_blur,
                                           prior_sigma=st.guide_sigma_px))))
    out = []
    for j, roi in enumerate(rois):
        b = roi.box
        if not has[j].any():
            out.append(_fallback(b, "no edge"))
        elif not (pol[j] != 0 and np.isfinite(pol[j])):
            out.append(_fallback(b, "no polarity"))
        elif not good[j].any():
            out.append(_fallback(b, "no edge of that polarity"))
        elif n_samp[j] < 12:
            out.append(_fallback(b, "too few samples"))
        else:
            out.append(_checked(b, roi.u_mid, float(icpt[j]), float(slope[j]), float(pol[j]), float(up[j]), res[j], st))
    return out


def _checked(box, u_mid, icpt, slope, pol, up, fit, st: WaterlineSettings) -> Waterline:
    """The waterline from one box's edge fit, or the fallback when a check of step 4 fails."""
    delta, sig, blur, step, kink, noise, ok = fit
    delta, sig, blur, step, noise = float(delta), float(sig), float(blur), float(step), float(noise)
    snr = abs(step) / max(noise, 1e-6)
    checks = [(bool(ok) and np.isfinite(sig), "fit failed"), (np.sign(step) == pol, "polarity changed"),
              (snr >= st.min_snr, "weak edge"), (0.3 <= blur <= st.max_blur, "blur out of range"),
              (-up + 0.5 <= delta <= st.below_px - 0.5, "edge at the window's end"),
              (sig <= st.max_sigma_px, "uncertain")]
    for passed, why in checks:
        if not passed:
            return _fallback(box, why)
    h = float(box[3]) - float(box[1])
    lo, hi = st.small_hull_px
    small = st.small_hull_sigma_px * float(np.clip((hi - h) / max(hi - lo, 1e-9), 0.0, 1.0))
    total = math.sqrt(sig ** 2 + st.model_sigma_px ** 2 + (slope * _centre_sigma(box, st)) ** 2 + small ** 2)
    return Waterline(u=u_mid, v=icpt + delta, sigma_px=max(total, 0.01), found=True, method="edge",
                     blur_px=blur, contrast=abs(step), snr=snr, fit_sigma_px=max(sig, 0.01))


def _robust_lines(x: np.ndarray, y: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_robust_line`` of B point sets at once: rows of x, y (B, N) where ``mask``; returns the
    slopes and intercepts (B,) (the median of y and slope 0 for a row with fewer than 3 points)."""
    keep = mask.copy()
    b = np.zeros(len(x))
    a = masked_median(y, mask)
    active = np.ones(len(x), bool)
    for _ in range(3):
        active &= keep.sum(1) >= 3
        if not active.any():
            break
        w = keep.astype(float)
        n = w.sum(1)
        nz = np.maximum(n, 1)
        mx, my = (w * x).sum(1) / nz, (w * y).sum(1) / nz
        xc = np.where(keep, x - mx[:, None], 0.0)
        sxx = (xc * xc).sum(1)
        bb = np.where(sxx > 0, (xc * (y - my[:, None])).sum(1) / np.where(sxx > 0, sxx, 1.0), 0.0)
        aa = my - bb * mx
        a, b = np.where(active, aa, a), np.where(active, bb, b)
        res = y - (a[:, None] + b[:, None] * x)
        mad = 1.4826 * masked_median(np.abs(res), keep)
        keep = np.where(active[:, None], mask & (np.abs(res) <= np.maximum(3 * mad, 0.5)[:, None]), keep)
    return b, a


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
