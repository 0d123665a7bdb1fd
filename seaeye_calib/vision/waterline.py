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
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from seaeye_calib.vision.horizon_curve import masked_median
from seaeye_calib.vision.horizon_fine import fit_edges

_W_BGR = np.array([0.114, 0.587, 0.299])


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


def _pixels(img: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``img[r, c]`` for integer index arrays r, c (broadcast together): pixel values (…) or
    (…, channels). A contiguous frame is read as one flat array of pixels (2-D fancy indexing of
    a full frame costs ~8× more)."""
    if not img.flags.c_contiguous:
        return img[r, c]
    h, w = img.shape[:2]
    flat = img.reshape(h * w, -1) if img.ndim == 3 else img.reshape(-1)
    return flat.take(r * w + c, axis=0)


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
            return lut.take(px)
        return lut[0].take(px[..., 0]) + lut[1].take(px[..., 1]) + lut[2].take(px[..., 2])
    scale = 65535.0 if a.dtype == np.uint16 else (1.0 if a.dtype.kind == "f" and a.max() <= 1.0 else 255.0)
    if colour:
        x = px[..., :3].astype(np.float64) / scale
        return 255.0 * (np.clip(x, 0, None) ** g @ _W_BGR)
    return 255.0 * (np.clip(px.astype(np.float64) / scale, 0, None) ** g)


def box_bottom_sigma_px(box) -> float:
    """1-σ (px) of a waterline taken from a box's bottom: 1 px, or 15 % of the box height when more
    (a big hull's box ends anywhere on its bow wave)."""
    return float(max(1.0, 0.15 * max(float(box[3]) - float(box[1]), 1.0)))


def _fallback(box, reason: str, st: WaterlineSettings) -> Waterline:
    x0, y0, x1, y1 = box
    return Waterline(u=0.5 * (x0 + x1), v=float(y1), sigma_px=box_bottom_sigma_px(box), found=False,
                     method="box-bottom", reason=reason, u_sigma_px=_centre_sigma(box, st))


def refine_waterline(image: np.ndarray, box, *, horizon_v: np.ndarray | None = None, scene=None,
                     settings: WaterlineSettings | None = None) -> Waterline:
    """Sub-pixel waterline point (u, v) of the vessel in ``box`` (x0, y0, x1, y1), module docstring.

    ``horizon_v``: (W,) horizon row per column (or taken from ``scene.horizon_v``); used to refuse
    hull-down boxes, whose bottom is the horizon. Returns a ``Waterline``; never raises for a box
    partly or wholly outside the image (the fallback is returned). One box of
    ``refine_waterlines`` (the same numbers).
    """
    return refine_waterlines(image, [box], horizon_v=horizon_v, scene=scene, settings=settings)[0]


_REFUSED = ("", "outside the image", "hull-down", "no columns", "too few rows")  # refine_waterlines' codes


def refine_waterlines(image: np.ndarray, boxes, *, horizon_v: np.ndarray | None = None, scene=None,
                      settings: WaterlineSettings | None = None) -> list[Waterline]:
    """``refine_waterline`` of every box of one frame, in one batch: [Waterline] in box order.

    The measured columns of all boxes are gathered side by side into one strip of column profiles
    (rows beyond a box's own region repeat its last one and are masked out) and every step of the
    module docstring is done for all boxes at once; the edge models are fitted in one
    ``horizon_fine.fit_edges`` call. A box's result depends only on its own pixels (the padding
    is masked; only the order of floating-point sums differs from a batch of one: on 8 simulated
    frames' 185 boxes a median 2e-6 px, at most 1.2e-4 px, ``test_batch_equals_one_by_one``).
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
    n = len(boxes)
    box = np.asarray(boxes, float).reshape(n, 4)
    x0, y0, x1, y1 = box.T
    # (an infinite side other than the top has no region either)
    inside = ((x1 > x0) & (y1 > y0) & (x1 >= -0.5) & (x0 <= W - 0.5) & (y1 >= -0.5) & (y0 <= H - 0.5)
              & np.isfinite(box[:, [0, 2, 3]]).all(1))
    # step 1's regions, of all boxes at once (of a stand-in for a box outside: no NaN, no warnings)
    x0, y0, x1, y1 = np.where(inside[:, None], box, 0.0).T
    u_mid = 0.5 * (x0 + x1)
    bw, bh = x1 - x0, y1 - y0
    hull_down = np.zeros(n, bool)
    if hv is not None:
        h_at = np.interp(u_mid, np.arange(W), hv)
        hull_down = np.isfinite(h_at) & (y1 - 0.5 <= h_at + st.hull_down_px)
    # columns: the middle share of the hull (pixel centres inside the box), else the nearest one
    half = 0.5 * np.maximum(st.column_share * bw, 1.0)
    c_lo = np.ceil(u_mid - half - 1e-9)
    c_hi = np.floor(u_mid + half + 1e-9)
    narrow = c_hi < c_lo
    c_lo = np.maximum(np.where(narrow, np.round(u_mid), c_lo), 0)
    c_hi = np.minimum(np.where(narrow, np.round(u_mid), c_hi), W - 1)
    up = np.clip(st.above_share * bh, 1.5, st.above_max_px)
    reach = np.minimum(np.maximum(st.search_px, st.search_share * bh), st.search_max_px)
    r0 = np.maximum(0, np.floor(y1 - up - np.minimum(reach, 0.5 * bh) - 2))
    r1 = np.minimum(H, np.ceil(y1 + st.below_px + reach) + 2)
    refused = np.array([~inside, hull_down, c_hi < c_lo, r1 - r0 < 5])  # (_REFUSED[1:], n)
    code = np.where(refused.any(0), refused.argmax(0) + 1, 0)  # the first that applies
    out: list = [None] * n
    listed = box.tolist()
    for i in np.flatnonzero(code).tolist():
        out[i] = _fallback(tuple(listed[i]), _REFUSED[code[i]], st)
    live = np.flatnonzero(code == 0)
    if live.size:
        c_lo, c_hi = c_lo[live], c_hi[live]
        # every column of a box up to max_columns, else that many spread evenly (np.linspace's
        # arithmetic, rounded; distinct, the step being more than a column)
        span = c_hi - c_lo
        n_cols = np.minimum(span + 1, st.max_columns).astype(np.intp)
        owner = np.repeat(np.arange(live.size), n_cols)
        j = np.arange(owner.size) - np.repeat(np.cumsum(n_cols) - n_cols, n_cols)
        spread = (span >= st.max_columns)[owner]
        step = (span / max(st.max_columns - 1, 1))[owner]
        cols = np.where(spread, np.round(j * step + c_lo[owner]), c_lo[owner] + j).astype(np.intp)
        r0 = r0[live].astype(np.intp)
        for i, wl in zip(live.tolist(), _refine_batch(img, box[live], r0, r1[live].astype(np.intp) - r0, cols,
                                                      owner, up[live], reach[live], st)):
            out[i] = wl
    return out


def _centre_sigma(box, st: WaterlineSettings) -> float:
    """1-σ (px) of the hull centre's column about the box centre (``WaterlineSettings.centre_share``)."""
    return st.centre_share * max(float(box[2]) - float(box[0]), 0.0)


def _refine_batch(img, box, r0, n_rows, cols, owner, up, reach, st: WaterlineSettings) -> list[Waterline]:
    """Steps 2–4 of the module docstring for B boxes at once. ``box`` (B, 4); their regions' image
    rows r0 … r0 + n_rows − 1 (B,); the measured pixel columns of all boxes side by side, ``cols``
    (C,), box after box and in increasing order within each, ``owner`` (C,) the box of each;
    ``up``, ``reach`` (B,) px: the rows above the guide fitted (before the look for an edge above)
    and the guide search's reach about the box bottom (``refine_waterlines``)."""
    B = len(box)
    x0, y0, x1, y1 = box.T
    bh = y1 - y0
    u_mid = 0.5 * (x0 + x1)
    Rm = int(n_rows.max())
    ri = np.arange(Rm)
    nR, r0c = n_rows[owner, None], r0[owner, None]  # (C, 1), per strip column
    # pixel rows, the padding repeating a region's last row (so that the "nearest" smoothing below
    # sees at a region's bottom what it would see on the region alone); the profiles are the
    # strip's rows, (C, Rm)
    lin = _linear(_pixels(img, r0c + np.minimum(ri, nR - 1), cols[:, None]), img, st.gamma)
    rows = (r0c + ri).astype(float)  # (C, Rm) image rows (beyond n_rows: padding)
    row_ok = ri < nR
    # per box, the entries of its columns in a (B, Cm) table (padded with its last, masked by col_ok):
    # the medians and lines of step 2 are over a box's columns
    n_cols = np.bincount(owner, minlength=B)
    first = np.cumsum(n_cols) - n_cols
    ci = np.arange(n_cols.max())
    col_ok = ci < n_cols[:, None]
    per_box = first[:, None] + np.minimum(ci, n_cols[:, None] - 1)

    # guide: per column, the lowest strong edge near the box bottom (a detector's box may end on a
    # superstructure above a low-contrast hull, or include a little sea), sub-pixel by a parabola
    prof = gaussian_filter1d(lin, 0.7, axis=1, mode="nearest")
    g = np.zeros_like(prof)
    g[:, 1:-1] = 0.5 * (prof[:, 2:] - prof[:, :-2])
    inner = (ri >= 1) & (ri <= nR - 2)  # rows with a central difference
    g *= inner
    ag = np.abs(g)
    # a detector's box bottom may lie below the waterline as well as above it (the classical one's
    # is +1.3 … +1.9 px low, a big near hull's up to +4 px): the search reaches as far both ways
    lo = y1 - 0.5 - np.minimum(reach, 0.5 * bh)
    hi = y1 - 0.5 + reach
    win = (rows >= lo[owner, None]) & (rows <= hi[owner, None]) & row_ok
    peak = np.zeros(ag.shape, bool)
    peak[:, 1:-1] = (ag[:, 1:-1] >= ag[:, :-2]) & (ag[:, 1:-1] >= ag[:, 2:])
    peak &= inner
    peak_in = peak & win
    strongest = np.max(np.where(peak_in, ag, 0.0), axis=1, keepdims=True)  # (C, 1)
    cand = peak_in & (ag >= st.lowest_edge_share * strongest) & (strongest > 0)
    has = cand.any(axis=1)  # (C,)
    kk = np.clip(Rm - 1 - np.argmax(cand[:, ::-1], axis=1), 1, np.maximum(nR[:, 0] - 2, 1))  # lowest candidate
    c = np.arange(cols.size)  # the strip's columns
    gm, g0, gp = ag[c, kk - 1], ag[c, kk], ag[c, kk + 1]
    den = gm - 2 * g0 + gp
    off = np.where(den < 0, 0.5 * (gm - gp) / np.where(den < 0, den, -1.0), 0.0)
    v_col = rows[c, kk] + np.clip(off, -0.5, 0.5)  # (C,)
    gk = g[c, kk]
    has_b = has[per_box] & col_ok
    pol = np.sign(masked_median(gk[per_box], has_b))  # + : brighter below (a dark hull on the sea); NaN: no edge
    good = has & (np.sign(gk) == pol[owner])
    good_b = good[per_box] & col_ok
    v_b = v_col[per_box]
    n_good = good_b.sum(1)
    med_v = masked_median(v_b, good_b, n_good)
    x = cols - u_mid[owner]  # (C,) columns about the box centre
    slope, icpt = _robust_lines(x[per_box], v_b, good_b, med_v)
    # a level guide where fewer than 4 columns have an edge (a box's columns are distinct, so 4 span
    # 3 px or more) or where the line is steep
    few = (n_good < 4) | (np.abs(slope) > st.max_slope)
    slope, icpt = np.where(few, 0.0, slope), np.where(few, med_v, icpt)

    # the window above the edge ends short of the next edge up (a thin hull under a bright
    # superstructure): per column, the nearest gradient peak above at least half as strong
    above_peak = peak & (ag >= 0.5 * g0[:, None]) & (ri < kk[:, None] - 1) & good[:, None]
    has_up = above_peak.any(axis=1)  # (C,), only good columns
    k_up = Rm - 1 - np.argmax(above_peak[:, ::-1], axis=1)
    up_b = has_up[per_box] & col_ok
    share_up = up_b.sum(1) / np.maximum(n_good, 1)
    med_dist = masked_median((kk - k_up).astype(float)[per_box], up_b)
    up = np.where(up_b.any(1) & (share_up >= 0.5), np.clip(med_dist - 1.0, 1.0, up), up)

    # samples relative to the guide, fitted by the blurred-step model
    guide = icpt[owner] + slope[owner] * x  # (C,)
    d = rows - guide[:, None]  # (C, Rm)
    valid = (d >= -up[owner, None]) & (d <= st.below_px) & row_ok
    n_samp = np.add.reduceat(valid.sum(1), first)
    has_any, good_any = has_b.any(1), good_b.any(1)
    fitted = has_any & (pol != 0) & np.isfinite(pol) & good_any & (n_samp >= 12)
    fit = np.flatnonzero(fitted)
    res = {}
    if fit.size:
        # only the samples in the window (the model's cost is per sample, and most of a region lies
        # outside it), each box's columns first in one row: the strip's C order, box after box
        take = valid & fitted[owner, None]
        vv = np.arange(max(int(n_samp.max()), 1)) < n_samp[fit, None]
        dd, II = np.zeros(vv.shape), np.zeros(vv.shape)
        dd[vv], II[vv] = d[take], lin[take]
        window = np.maximum(up[fit], st.below_px) + 1.0
        res = dict(zip(fit.tolist(), zip(*(r.tolist() for r in fit_edges(
            dd, II, vv, np.zeros(fit.size), window=window, blur0=1.0, n_iter=10, blur_max=st.max_blur,
            prior_sigma=st.guide_sigma_px)))))
    out = []
    for j, (b, um, ic, sl, po, u_) in enumerate(zip(box.tolist(), u_mid.tolist(), icpt.tolist(), slope.tolist(),
                                                    pol.tolist(), up.tolist())):
        b = tuple(b)
        if j in res:
            out.append(_checked(b, um, ic, sl, po, u_, res[j], st))
        elif not has_any[j]:
            out.append(_fallback(b, "no edge", st))
        elif not (po != 0 and math.isfinite(po)):
            out.append(_fallback(b, "no polarity", st))
        elif not good_any[j]:
            out.append(_fallback(b, "no edge of that polarity", st))
        else:
            out.append(_fallback(b, "too few samples", st))
    return out


def _checked(box, u_mid, icpt, slope, pol, up, fit, st: WaterlineSettings) -> Waterline:
    """The waterline from one box's edge fit (``fit_edges``'s values for it, Python numbers), or
    the fallback when a check of step 4 fails."""
    delta, sig, blur, step, kink, noise, ok = fit
    snr = abs(step) / max(noise, 1e-6)
    checks = [(ok and math.isfinite(sig), "fit failed"), ((step > 0) - (step < 0) == pol, "polarity changed"),
              (snr >= st.min_snr, "weak edge"), (0.3 <= blur <= st.max_blur, "blur out of range"),
              (-up + 0.5 <= delta <= st.below_px - 0.5, "edge at the window's end"),
              (sig <= st.max_sigma_px, "uncertain")]
    for passed, why in checks:
        if not passed:
            return _fallback(box, why, st)
    h = float(box[3]) - float(box[1])
    lo, hi = st.small_hull_px
    small = st.small_hull_sigma_px * min(max((hi - h) / max(hi - lo, 1e-9), 0.0), 1.0)
    centre = _centre_sigma(box, st)
    total = math.sqrt(sig ** 2 + st.model_sigma_px ** 2 + (slope * centre) ** 2 + small ** 2)
    return Waterline(u=u_mid, v=icpt + delta, sigma_px=max(total, 0.01), found=True, method="edge",
                     blur_px=blur, contrast=abs(step), snr=snr, fit_sigma_px=max(sig, 0.01), u_sigma_px=centre)


def _robust_lines(x: np.ndarray, y: np.ndarray, mask: np.ndarray, y_med: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_robust_line`` of B point sets at once: rows of x, y (B, N) where ``mask``, ``y_med`` (B,)
    the median of each row's y there (the caller's); returns the slopes and intercepts (B,) (the
    median of y and slope 0 for a row with fewer than 3 points)."""
    keep = mask
    b = np.zeros(len(x))
    a = y_med
    active = np.ones(len(x), bool)
    xy = np.stack([x, y], 1)  # (B, 2, N): both means in one pass
    for it in range(3):
        n = keep.sum(1)
        active &= n >= 3
        if not active.any():
            break
        mx, my = (np.where(keep[:, None], xy, 0.0).sum(2) / np.maximum(n, 1)[:, None]).T
        xc = np.where(keep, x - mx[:, None], 0.0)
        sxx = (xc * xc).sum(1)
        pos = sxx > 0
        bb = np.where(pos, (xc * (y - my[:, None])).sum(1) / np.where(pos, sxx, 1.0), 0.0)
        a, b = np.where(active, my - bb * mx, a), np.where(active, bb, b)
        if it == 2:  # (the points the last fit would keep are not needed)
            break
        res = np.abs(y - (a[:, None] + b[:, None] * x))
        mad = 1.4826 * masked_median(res, keep, n)
        # (a row once inactive stays so: what it keeps no longer matters)
        new = mask & (res <= np.maximum(3 * mad, 0.5)[:, None])
        if not ((new != keep).any(1) & active).any():
            break  # the same points again, so the same lines (mostly so after the first fit)
        keep = new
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
