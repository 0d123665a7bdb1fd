"""Sea-horizon detection: robust, sub-pixel, and honest about "not found".

SYNOPSIS
    from seaeye_calib.vision import detect_horizon
    res = detect_horizon(image)                 # (H, W) or (H, W, 3|4) uint8/uint16/float
    if res.found:
        res.points        # (N, 2) float64 (u, v) sub-pixel, pixel centres at integers (DESIGN §3)
        res.weights       # (N,) in (0, 1]: (σ_ref / σ_v)², capped at 1
        res.sigma_px      # (N,) 1-σ uncertainty of each v
        res.curve(u)      # fitted smooth curve v(u) (full-resolution pixels)
    else:
        res.reason        # why not: "no edge", "not smooth", "too little of the width", …

The maths and the stages (docs/horizon.md):

1. coarse (horizon_coarse.py): on a frame downscaled to ~320 px wide, weighted Hough candidates of
   either polarity within the roll range, each tracked column by column and fitted by a robust
   quadratic;
2. screening (horizon_fine.py): the best candidates are measured together at 24 full-resolution
   columns with a blurred step + hinge edge model (δ, σ_δ per column, in linear light: the display
   gamma is undone first) and scored by coverage, span, smoothness and contrast-to-noise
   (candidates wholly far below the one chosen are left unmeasured when they cannot matter:
   ``_screen``);
3. choice: the *topmost* horizon-like candidate (the horizon is the top of the sea: foam and surf
   lines below it can be stronger), then a search for a weaker horizon-like edge above it;
4. fine: the chosen curve measured at 64 columns in a narrow band around the screened curve;
   robust polynomial v(u) of degree 2 … 6 by BIC (never a straight line), IRLS with
   Tukey's biweight, so that vessels, masts, glitter and clouds are outliers;
5. decision: a confidence in [0, 1] from coverage, span, smoothness, contrast-to-noise, the margin
   over rival edges above, and the absence of sea texture above the edge; the frame is refused
   (``found = False``, no points) below ``settings.min_confidence`` or when a hard gate fails —
   never a guessed line.

With ``camera`` (a ``geometry.Camera``), the search is limited to the band where that camera's
horizon can be for |ship pitch| ≤ ``settings.max_ship_pitch_deg`` and |ship roll| ≤
``settings.max_ship_roll_deg``. ``prior`` (the previous frame's result) narrows it further.

``track_horizon(image, prior)`` (video): the fine stage alone, guided by the previous frame's
horizon, or None when it cannot vouch for the result (then ``detect_horizon``).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from seaeye_calib.vision.horizon_coarse import Candidate, CoarseImage, find_candidates, sea_texture_above
from seaeye_calib.vision.horizon_curve import PolyCurve, fit_poly, fit_poly_auto, fit_poly_batch, masked_median, median
from seaeye_calib.vision import horizon_track
from seaeye_calib.vision.horizon_fine import fit_edges, initial_offsets, sample_strips, strip_blocks, take_blocks


@dataclass(frozen=True)
class HorizonSettings:
    """Detector settings (defaults are for every camera; nothing is tuned per frame)."""

    coarse_width: int = 320  # width of the coarse frame (px)
    max_tilt_deg: float = 22.0  # largest horizon tilt searched (roll ±15° plus lens and margin)
    n_columns: int = 64  # sampled columns in the fine stage
    n_fine_candidates: int = 5  # coarse candidates measured at full resolution
    max_degree: int = 6  # highest polynomial degree of the curve (strong barrel distortion needs 6)
    sigma_ref_px: float = 0.1  # σ_v that gets weight 1
    min_coverage: float = 0.55  # fraction of the crossed columns with an inlier point
    min_span: float = 0.6  # fraction of the crossed width between the outermost inliers
    max_rms_px: float = 1.0  # RMS of inliers about the curve (full-resolution px)
    min_snr: float = 3.0  # edge contrast / pixel noise
    min_confidence: float = 0.5
    max_ship_pitch_deg: float = 8.0  # camera band: ship attitude range searched
    max_ship_roll_deg: float = 20.0
    prior_band_px: float = 25.0  # ± band around the prior curve (full-resolution px)
    # display gamma undone before the sub-pixel fit (optics blur in linear light, cameras encode
    # gamma after): None = 2.2 (sRGB-like) for colour frames, 1 for grey (thermal) frames
    gamma: float | None = None


@dataclass
class HorizonResult:
    """One frame's horizon. ``points`` etc. are empty when ``found`` is False."""

    found: bool
    reason: str
    confidence: float
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    curve: PolyCurve | None = None
    polarity: int = 0  # +1 sea brighter than sky, −1 darker
    features: dict = field(default_factory=dict)
    time_s: float = 0.0

    def v_at(self, u):
        """Curve row at columns u (NaN when not found)."""
        if self.curve is None:
            return np.full(np.shape(u), np.nan)
        return self.curve(u)


def to_grey(image: np.ndarray) -> np.ndarray:
    """float32 grey image from (H, W), (H, W, 3) BGR or (H, W, 4) BGRA of any integer/float type."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 3:
        if a.shape[2] == 4:
            a = a[..., :3]
        if a.shape[2] != 3:
            raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
        if a.dtype not in (np.uint8, np.uint16, np.float32):
            a = a.astype(np.float32)
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    elif a.ndim != 2:
        raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
    g = a.astype(np.float32)
    if a.dtype == np.uint16:
        g *= 255.0 / 65535.0
    elif a.dtype.kind == "f" and g.size and float(np.nanmax(g)) <= 1.0:
        g *= 255.0
    return g


_LUTS: dict = {}


def _linear_luts(dtype, scale, gamma):
    """(3, 2^bits) tables 255·w_c·(V / scale)^γ for the B, G, R channels of an integer frame."""
    key = (np.dtype(dtype).str, float(scale), float(gamma))
    if key not in _LUTS:
        v = np.arange(np.iinfo(dtype).max + 1, dtype=np.float64) / scale
        _LUTS[key] = 255.0 * _Linear._W_BGR[:, None] * np.power(v, gamma)[None]
    return _LUTS[key]


class _Linear:
    """The frame as the fine stage reads it: indexing gives linear-light grey values,
    Σ_c w_c · 255 (V_c / 255)^γ over the colour channels (BT.601 weights), computed only for the
    pixels read (by table lookup for 8- and 16-bit frames). Mixing channels after undoing the
    gamma keeps a colour edge where it is."""

    _W_BGR = np.array([0.114, 0.587, 0.299])

    def __init__(self, image, grey, gamma, shape=None):
        self.gamma = float(gamma)
        self.shape = grey.shape if shape is None else tuple(shape)
        a = np.asarray(image)
        self.lut = None
        if a.ndim == 3 and a.shape[2] >= 3 and self.gamma != 1.0:
            self.src = a[..., :3]
            scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(a.dtype)
            if scale is None:  # float input, 0…1 or 0…255
                scale = 1.0 if a.size and float(np.nanmax(a)) <= 1.0 else 255.0
            else:
                self.lut = _linear_luts(a.dtype, scale, self.gamma)
            self.scale = scale
        else:
            self.src, self.grey = None, grey

    def blocks(self, r0, c0, nr: int, nc: int):
        """Linear-light blocks [r0 : r0 + nr, c0 : c0 + nc] (M, nr, nc) float64 (corners inside)."""
        if self.src is None:
            b = take_blocks(self.grey, r0, c0, nr, nc)
            return b if self.gamma == 1.0 else 255.0 * np.power(np.clip(b, 0, None) / 255.0, self.gamma)
        px = np.lib.stride_tricks.sliding_window_view(self.src, (nr, nc), axis=(0, 1))[r0, c0]  # (M, 3, nr, nc)
        if self.lut is not None:
            lut = self.lut
            out = lut[0].take(px[:, 0])
            out += lut[1].take(px[:, 1])
            out += lut[2].take(px[:, 2])
            return out
        v = np.asarray(px, np.float64) / self.scale
        return 255.0 * np.einsum("mcij,c->mij", np.power(np.clip(v, 0, None), self.gamma), self._W_BGR)

    def __getitem__(self, idx):
        if self.src is None:
            a = self.grey[idx]
            return a if self.gamma == 1.0 else 255.0 * np.power(np.clip(a, 0, None) / 255.0, self.gamma)
        px = self.src[idx]
        if self.lut is not None:
            lut = self.lut
            return lut[0][px[..., 0]] + lut[1][px[..., 1]] + lut[2][px[..., 2]]
        v = np.asarray(px, np.float64) / self.scale
        return 255.0 * (np.power(np.clip(v, 0, None), self.gamma) @ self._W_BGR)


_BAND_ROWS = 120  # rows converted at a time by ``_small_colour`` (a few hundred kB: stays in the cache)


def _small_colour(a, coarse_width: int):
    """The coarse grey frame, cv2.resize(to_grey(a), INTER_AREA), of an 8- or 16-bit BGR(A) frame
    whose size is a whole multiple of the coarse one, converted band by band (bit for bit the same
    values, without a full-size float copy); None for any other frame."""
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.dtype not in (np.uint8, np.uint16):
        return None
    h, w = a.shape[:2]
    s = w / coarse_width
    if s <= 1 or s != int(s) or h % int(s) or h < 16:
        return None
    s = int(s)
    hc, wc = h // s, w // s
    if int(round(h / (w / coarse_width))) != hc:
        return None
    band = max(s, _BAND_ROWS // s * s)
    out = np.empty((hc, wc), np.float32)
    src = a[..., :3]
    for r in range(0, h, band):
        g = cv2.cvtColor(src[r:r + band], cv2.COLOR_BGR2GRAY).astype(np.float32)
        if a.dtype == np.uint16:
            g *= 255.0 / 65535.0
        out[r // s:(r + g.shape[0]) // s] = cv2.resize(g, (wc, g.shape[0] // s), interpolation=cv2.INTER_AREA)
    return out


def _is_colour(image) -> bool:
    """True for a 3/4-channel frame whose channels differ (a grey frame stored as RGB(A) is grey)."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] < 3:
        return False
    sub = a[::7, ::7, :3]
    return not (np.array_equal(sub[..., 0], sub[..., 1]) and np.array_equal(sub[..., 1], sub[..., 2]))


def _refused(reason, conf=0.0, t0=None, **features):
    return HorizonResult(False, reason, float(conf), features=features,
                         time_s=0.0 if t0 is None else time.perf_counter() - t0)


def _ramp(x, lo, hi):
    """0 at lo, 1 at hi (either order), linear between."""
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _camera_band(camera, w, h, s, settings):
    """(v_min, v_max) per coarse column where ``camera``'s horizon can be (None: not in the image)."""
    from seaeye_calib.vision.horizon_camera import horizon_band
    return horizon_band(camera, w, h, s, settings.max_ship_pitch_deg, settings.max_ship_roll_deg)


@dataclass
class _Fine:
    u: np.ndarray
    v: np.ndarray
    sig: np.ndarray
    inl: np.ndarray
    curve: PolyCurve
    feats: dict


def _fit_window_px(blur: float) -> float:
    """Half-width (px) of the rows about the strongest edge the edge model is fitted to, for an
    edge of blur σ ``blur`` px."""
    return float(np.clip(2.5 * blur + 3.0, 4.0, 8.0))


def _search_px(blur: float) -> float:
    """How far (px) from a measured curve the fine stage looks for its edge, for blur ``blur``."""
    return float(np.clip(1.5 * blur + 2.0, 2.5, 5.0))


def _measure(grey, guides, u_cols, polarity, search, K, s, blur0=1.0):
    """Sub-pixel edge rows at ``u_cols`` near each guide curve: the strongest edge of ``polarity``
    within ±``search`` px, then the edge model fitted in a narrow window around it.

    ``guides`` is one curve or a list (each measured at all ``u_cols``, in one batched fit);
    the outputs are (G·N,) arrays, guide after guide.
    """
    guides = guides if isinstance(guides, (list, tuple)) else [guides]
    pol = np.repeat(np.broadcast_to(np.asarray(polarity), (len(guides),)), len(u_cols))
    d, I, valid, _ = sample_strips(grey, guides, u_cols, search, K)
    delta0, _ = initial_offsets(d, I, valid, search, pol, smooth=max(0.8, 0.5 * s))
    win = _fit_window_px(blur0)
    d, I, valid, vg = sample_strips(grey, guides, u_cols, win, K, shift=delta0)
    delta, sig, blur, step, kink, noise, ok = fit_edges(d, I, valid, delta0, window=win, blur0=blur0)
    ok &= (pol * step > 0) & (sig < 2.0)
    return vg + delta, sig, blur, step, noise, ok


def _features(grey, uf, v, sig, blur, step, noise, ok, settings, quick=False, fr=None, degree=None) -> _Fine | None:
    """Curve and features of one measured edge; ``fr`` a robust fit already made (by
    ``fit_poly_batch``: the screening's cubic) of the points where ``ok``; ``degree``: the robust
    polynomial's degree when known (tracking: the last full detection's), else chosen by BIC."""
    h, w = grey.shape
    if np.count_nonzero(ok) < 8:
        return None
    if fr is not None:
        inl = fr.inliers
    else:
        if quick:  # candidate screening: one robust cubic
            fr = fit_poly(uf[ok], v[ok], sig[ok], degree=3, half_width=0.5 * (w - 1), u0=0.5 * (w - 1), n_iter=8)
        elif degree is not None:
            fr = fit_poly(uf[ok], v[ok], sig[ok], degree=degree, half_width=0.5 * (w - 1), u0=0.5 * (w - 1))
        else:
            fr = fit_poly_auto(uf[ok], v[ok], sig[ok], max_degree=settings.max_degree,
                               half_width=0.5 * (w - 1), u0=0.5 * (w - 1))
        inl = np.zeros(len(uf), bool)
        inl[np.flatnonzero(ok)[fr.inliers]] = True
    vc = fr.curve(uf)
    n_cross = max(np.count_nonzero((vc >= 0) & (vc <= h - 1)), 1)
    n_in = np.count_nonzero(inl)
    cov = n_in / n_cross
    if n_in:
        ui = uf[inl]
        span = (ui.max() - ui.min()) / max(uf.max() - uf.min(), 1)
        st = step[inl]
        snr = float(median(np.abs(st) / np.maximum(noise[inl], 0.3)))
        blur_px, step_px = float(median(blur[inl])), float(median(st))
    else:
        span, snr, blur_px, step_px = 0.0, 0.0, np.nan, 0.0
    feats = dict(coverage=float(cov), span=float(span), rms_px=float(fr.rms), snr=snr, blur_px=blur_px, step=step_px,
                 degree=fr.curve.degree, n_points=int(n_in), n_columns=int(len(uf)))
    return _Fine(uf, v, sig, inl, fr.curve, feats)


def _columns(w, n, settings):
    """``n`` sampled columns (at most a third of the width) and the strip half-width K (px)."""
    return _columns_of(int(w), int(n), int(settings.n_columns))


@functools.lru_cache(maxsize=64)
def _columns_of(w, n, n_columns):
    # (cached: a video asks for the same few column sets every frame; callers do not write to them)
    K = int(np.clip(w / n_columns / 2 - 1, 1, 3))
    u = np.round(np.linspace(K, w - 1 - K, min(n, w // 3))).astype(int)
    u.flags.writeable = False
    return u, K


def _evaluate(grey, guides, pols, s, settings) -> list[_Fine | None]:
    """One batched single-pass measurement of several candidate curves at a few columns."""
    h, w = grey.shape
    u_cols, K = _columns(w, 24, settings)
    v, sig, blur, step, noise, ok = _measure(grey, guides, u_cols, pols, 2.0 * s + 5.0, K, s)
    n, G = len(u_cols), len(guides)
    uf = u_cols.astype(float)
    vg = np.array([gd(uf) for gd in guides])
    cross = (vg >= 0) & (vg <= h - 1)
    okm = ok.reshape(G, n) & cross
    use = np.flatnonzero((np.count_nonzero(cross, 1) >= 8) & (np.count_nonzero(okm, 1) >= 8))
    out: list[_Fine | None] = [None] * G
    if use.size == 0:
        return out
    # the screening fit: one robust cubic per candidate, all at once
    V, S = v.reshape(G, n)[use], sig.reshape(G, n)[use]
    fits = fit_poly_batch(uf, V, S, okm[use], degree=3, n_iter=8, half_width=0.5 * (w - 1), u0=0.5 * (w - 1))
    # the features of every candidate at once (as ``_features`` computes them for one)
    inl = np.array([fr.inliers for fr in fits])  # (U, n)
    vc = np.array([fr.curve.coeffs for fr in fits]) @ np.vander((uf - 0.5 * (w - 1)) / (0.5 * (w - 1)), 4).T
    n_cross = np.maximum(np.count_nonzero((vc >= 0) & (vc <= h - 1), 1), 1)
    n_in = np.count_nonzero(inl, 1)
    span = ((np.where(inl, uf, -np.inf).max(1) - np.where(inl, uf, np.inf).min(1)) / max(uf.max() - uf.min(), 1))
    B, ST, NS = (a.reshape(G, n)[use] for a in (blur, step, noise))
    snr = masked_median(np.abs(ST) / np.maximum(NS, 0.3), inl)
    blur_m, step_m = masked_median(B, inl), masked_median(ST, inl)
    for j, (i, fr) in enumerate(zip(use, fits)):
        has = n_in[j] > 0
        feats = dict(coverage=float(n_in[j] / n_cross[j]), span=float(span[j]) if has else 0.0, rms_px=float(fr.rms),
                     snr=float(snr[j]) if has else 0.0, blur_px=float(blur_m[j]) if has else np.nan,
                     step=float(step_m[j]) if has else 0.0, degree=fr.curve.degree, n_points=int(n_in[j]),
                     n_columns=int(n))
        out[i] = _Fine(uf, V[j], S[j], inl[j], fr.curve, feats)
    return out


def _fine_stage(grey, guide: PolyCurve, polarity, s, settings, blur=None, degree=None) -> _Fine | None:
    """Full measurement of one curve at all columns; with ``blur`` (the screening's measured edge
    blur, the guide then being a measured curve) in one pass in a narrow band, else in two;
    ``degree``: the final curve's polynomial degree (None: by BIC)."""
    h, w = grey.shape
    u_cols, K = _columns(w, settings.n_columns, settings)
    vg = guide(u_cols.astype(float))
    u_cols = u_cols[(vg >= 0) & (vg <= h - 1)]
    if len(u_cols) < 8:
        return None
    uf = u_cols.astype(float)
    if blur is not None and np.isfinite(blur):
        search = _search_px(blur)
        return _features(grey, uf, *_measure(grey, guide, u_cols, polarity, search, K, 1.0, blur0=blur), settings,
                         degree=degree)
    f = _features(grey, uf, *_measure(grey, guide, u_cols, polarity, 2.0 * s + 5.0, K, s), settings)
    if f is None:
        return None
    b_med = f.feats["blur_px"] if np.isfinite(f.feats["blur_px"]) else 1.5
    search = float(np.clip(1.5 * b_med + 1.5, 2.0, 5.0))
    return _features(grey, uf, *_measure(grey, f.curve, u_cols, polarity, search, K, 1.0, blur0=b_med), settings,
                     degree=degree)


def _tracked_fine(img, guide: PolyCurve, polarity, settings, blur: float, degree: int) -> _Fine | None:
    """``_fine_stage(img, guide, polarity, 1.0, settings, blur=blur, degree=degree)`` with its
    arithmetic in one jitted computation (``horizon_track.measure``): numpy gathers the blocks."""
    h, w = img.shape
    u_cols, K = _columns(w, settings.n_columns, settings)
    uf = u_cols.astype(float)
    vg = guide(uf)
    col_in = (vg >= 0) & (vg <= h - 1)
    if np.count_nonzero(col_in) < 8:
        return None
    search, win = _search_px(blur), _fit_window_px(blur)
    R_s, R_w = int(np.ceil(search)), int(np.ceil(win))
    R = R_s + R_w + 1  # the search's rows and the window's about its edge (≤ 14: the frame has
    # the 51 rows ``track_horizon``'s first stage needs)
    I, r0, _, vg, v_c, col_ok = strip_blocks(img, guide, u_cols, R, K)
    half = 0.5 * (w - 1)
    cols, curve, ft = (np.asarray(a) for a in horizon_track.measure(
        I, r0, vg, v_c, col_ok, col_in, (uf - half) / half, polarity, h, search, win,
        blur, R_s=R_s, R_w=R_w, degree=degree))
    n_ok, n_in, coverage, span, rms, snr, blur_px, step = ft
    if n_ok < 8:
        return None
    feats = dict(coverage=float(coverage), span=float(span), rms_px=float(rms), snr=float(snr), blur_px=float(blur_px),
                 step=float(step), degree=degree, n_points=int(n_in), n_columns=int(np.count_nonzero(col_in)))
    v, sig, inl = cols[:, col_in]
    return _Fine(uf[col_in], v, sig, inl.astype(bool), PolyCurve(curve, half, half), feats)


def _passes(ft, settings) -> bool:
    return (ft["coverage"] >= settings.min_coverage and ft["span"] >= settings.min_span
            and ft["rms_px"] <= settings.max_rms_px and ft["snr"] >= settings.min_snr)


def _horizon_like(ft, settings, s=1.0) -> bool:
    """Smooth, long and clear enough to be the sea horizon (stricter than the refusal gates).

    The screening fit is a cubic; a strongly distorted horizon departs from it by an amount that
    scales with the frame size, hence the smoothness limit of 0.4 coarse pixels (``s`` = full
    pixels per coarse pixel) when that is more than 0.9 ``max_rms_px``."""
    return (ft["coverage"] >= 0.7 and ft["span"] >= 0.75 and ft["snr"] >= settings.min_snr
            and ft["rms_px"] <= max(0.9 * settings.max_rms_px, 0.4 * s))


SAME_EDGE_PX = 3.0


def _choose(fines, w, settings, s=1.0):
    """The sea horizon among measured candidates: the topmost horizon-like one (the best of those
    within ``SAME_EDGE_PX`` of it: one edge measured twice).

    Edges inside the sea (foam and surf lines, wakes, swell crests in thermal images) can be
    stronger and just as long as the horizon, but the horizon is the top of the sea; edges above it
    (clouds, land) are rarely as smooth. Without a horizon-like candidate: the best one (which the
    gates will then refuse).
    """
    q0 = fines[0][0]
    uu = np.linspace(0, w - 1, 32)
    ok = [t for t in fines if t[0] >= 0.15 * q0 and _horizon_like(t[1].feats, settings, s)]
    if not ok:
        return fines[0]
    row = [float(median(t[1].curve(uu))) for t in ok]
    # candidates within SAME_EDGE_PX of the topmost are measurements of one edge (the rival test's
    # 3 px): the best of them, not a rough copy 0.5 px higher (which the confidence then refused)
    top = min(row)
    return max((t for t, r in zip(ok, row) if r <= top + SAME_EDGE_PX), key=lambda t: t[0])


def _evaluate_candidates(grey, cands, s_u, s_v, settings, memo=None):
    """[(quality, _Fine, Candidate)] for the coarse candidates that could be measured.

    ``memo`` (a dict) keeps the measurements by coarse curve and polarity: a candidate the search
    above the chosen edge finds again, the same curve, is not measured twice (a measurement
    depends on nothing but the curve, the polarity and the frame)."""
    if not cands:
        return []
    memo = {} if memo is None else memo
    keys = [(c.polarity, np.asarray(c.curve.coeffs, float).tobytes(), float(c.curve.u0), float(c.curve.half_width))
            for c in cands]
    new = [i for i, k in enumerate(keys) if k not in memo]
    new = [i for j, i in enumerate(new) if keys[i] not in {keys[n] for n in new[:j]}]
    if new:
        guides = [_to_full(cands[i].curve, s_u, s_v) for i in new]
        fs = _evaluate(grey, guides, [cands[i].polarity for i in new], s_v, settings)
        for i, f in zip(new, fs):
            memo[keys[i]] = None if f is None else (_quality(f, settings, s_u), f)
    return [(m[0], m[1], c) for c, m in ((c, memo[k]) for c, k in zip(cands, keys)) if m is not None]


def _screen(grey, short: list[Candidate], s_u, s_v, settings, memo=None):
    """``_evaluate_candidates(grey, short, …)``, except that a candidate lying wholly far below the
    one ``_choose`` takes is not measured: it could be neither chosen (the topmost horizon-like
    candidate is) nor a rival for the margin (only edges not below the chosen one are), and the
    choice does not depend on it when the chosen candidate's quality is at least 0.15 (the
    eligibility threshold is 0.15 of the best quality, which is at most 1). "Far": more than
    ``_far_px`` at every column, beyond where its screened curve can be (its points are within the
    search band of its coarse curve over most of the width). Candidates wholly far below the
    topmost smooth coarse candidate are measured only if the choice needs them."""
    if not short:
        return []
    w = grey.shape[1]
    uu = np.linspace(0, w - 1, 32)
    gv = [_to_full(c.curve, s_u, s_v)(uu) for c in short]
    far = _far_px(s_v)
    # first those not wholly far below the topmost very smooth, well-covered coarse candidate (the
    # likeliest horizon; foam and surf lines below it are often the strongest edges). Only the
    # order of the work depends on this guess, not the result.
    smooth = [i for i, c in enumerate(short) if c.coverage >= 0.8 and c.rms <= 0.35]
    anchor = min(smooth, key=lambda i: median(gv[i])) if smooth else 0
    todo = [i for i in range(len(short)) if not np.min(gv[i] - gv[anchor]) > far]
    rest = [i for i in range(len(short)) if i not in todo]
    fines: list = []
    while todo:
        fines += _evaluate_candidates(grey, [short[i] for i in todo], s_u, s_v, settings, memo)
        if not rest:
            break
        todo = rest
        if fines:
            q, f, c = _choose(sorted(fines, key=lambda t: -t[0]), w, settings, s_u)
            if q >= 0.15 and _horizon_like(f.feats, settings, s_u):
                fv = f.curve(uu)
                todo = [i for i in rest if not np.min(gv[i] - fv) > far]
        rest = [i for i in rest if i not in todo]
    rank = {id(c): i for i, c in enumerate(short)}
    fines.sort(key=lambda t: rank[id(t[2])])  # the shortlist's order, as measured all at once
    return fines


def _far_px(s):
    """Distance (full-resolution px) beyond which a screened curve is certainly below another:
    the screening search band (2s + 5) and window plus a margin for the fit of a partial edge."""
    return 3.0 * (2.0 * s + 5.0) + 20.0


def _shortlist(cands: list[Candidate], wc, n):
    """The best ``n`` coarse candidates, plus up to 3 smooth, well-covered ones above the best
    (the horizon is the top of the sea and is often weaker than the foam or surf below it)."""
    top = list(cands[:n])
    if not top:
        return top
    uu = np.linspace(0, wc - 1, 16)
    ref = median(top[0].curve(uu))
    above = [c for c in cands[n:] if c.coverage >= 0.6 and c.rms <= 1.0 and median(c.curve(uu)) < ref - 1.0]
    above.sort(key=lambda c: -c.score)
    return top + above[:3]


def _summaries(fines):
    """Short, JSON-friendly description of the measured candidates (diagnostics)."""
    return [dict(quality=round(float(q), 3), v_median=round(float(median(f.v)), 1), polarity=c.polarity,
                 **{k: round(float(f.feats[k]), 3) for k in ("coverage", "span", "rms_px", "snr")})
            for q, f, c in fines]


def _to_coarse(curve: PolyCurve, s_u, s_v) -> PolyCurve:
    """Inverse of ``_to_full``."""
    c = np.array(curve.coeffs, float) / s_v
    c[-1] += 0.5 / s_v - 0.5
    return PolyCurve(c, (curve.u0 + 0.5) / s_u - 0.5, curve.half_width / s_u)


def _to_full(curve: PolyCurve, s_u, s_v) -> PolyCurve:
    """A coarse-image curve in full-resolution pixels (pixel centres: x_full = (x + 0.5) s − 0.5)."""
    c = np.array(curve.coeffs, float) * s_v
    c[-1] += 0.5 * s_v - 0.5
    return PolyCurve(c, (curve.u0 + 0.5) * s_u - 0.5, curve.half_width * s_u)


def _quality(f: _Fine, settings, s=1.0) -> float:
    """Plausibility in [0, 1] of a measured curve: coverage, span, smoothness, contrast/noise."""
    ft = f.feats
    r_ok = max(0.5, 0.2 * s)  # cubic screening fits: the misfit of a distorted horizon grows with size
    return (_ramp(ft["coverage"], settings.min_coverage - 0.05, 0.85) * _ramp(ft["span"], settings.min_span - 0.05, 0.85)
            * _ramp(ft["rms_px"], 3.0 * r_ok, r_ok) * _ramp(ft["snr"], settings.min_snr * 0.7, 6.0))


def detect_horizon(image: np.ndarray, *, camera=None, prior: HorizonResult | None = None,
                   settings: HorizonSettings | None = None) -> HorizonResult:
    """Find the sea horizon in one frame (see the module docstring); never raises on image content.

    ARGUMENTS
        image: (H, W) grey or (H, W, 3) BGR / (H, W, 4) BGRA, uint8, uint16 or float (0…1 or 0…255).
        camera: optional ``geometry.Camera`` of this frame's size: limits the search band.
        prior: optional previous ``HorizonResult`` (found) of the same camera: narrows the band.
        settings: ``HorizonSettings``.
    RETURNED VALUE
        ``HorizonResult``; ``found`` False with a ``reason`` when there is no trustworthy horizon.
    """
    t0 = time.perf_counter()
    settings = settings or HorizonSettings()
    a = np.asarray(image)
    gamma = settings.gamma if settings.gamma is not None else (2.2 if _is_colour(a) else 1.0)
    small = _small_colour(a, settings.coarse_width) if gamma != 1.0 else None
    if small is not None:  # an 8/16-bit colour frame: the fine stage reads the colour pixels only
        h, w = a.shape[:2]
        grey = None
    else:
        grey = to_grey(a)
        h, w = grey.shape
    if h < 16 or w < 32:
        return _refused(f"image too small ({w}×{h})", t0=t0)
    if a.dtype.kind == "f" and not np.all(np.isfinite(grey)):
        grey = np.nan_to_num(grey)
    fine_img = _Linear(a, grey, gamma, (h, w))
    s = max(1.0, w / settings.coarse_width)
    wc, hc = int(round(w / s)), int(round(h / s))
    s_u, s_v = w / wc, h / hc
    if small is None:
        small = cv2.resize(grey, (wc, hc), interpolation=cv2.INTER_AREA) if s > 1 else grey.copy()
    band = None
    if camera is not None:
        band = _camera_band(camera, wc, hc, (s_u, s_v), settings)
        if band is None:
            return _refused("the camera's horizon cannot be in this frame", t0=t0)
    if prior is not None and prior.found and prior.curve is not None:
        uc = (np.arange(wc) + 0.5) * s_u - 0.5
        pv = (prior.curve(uc) + 0.5) / s_v - 0.5
        b = settings.prior_band_px / s_v
        pb = (pv - b, pv + b)
        band = pb if band is None else (np.maximum(band[0], pb[0]), np.minimum(band[1], pb[1]))
    p1, p99 = np.percentile(small, [1, 99])
    if float(p99 - p1) < 2.0:
        return _refused("blank frame (no contrast)", t0=t0)
    coarse = CoarseImage(small, settings.max_tilt_deg)
    cands = find_candidates(coarse, max_tilt_deg=settings.max_tilt_deg, band=band)
    if not cands:
        if prior is not None and prior.found:  # the prior may be stale: search the whole frame
            return detect_horizon(image, camera=camera, settings=settings)
        return _refused("no long edge of horizon orientation", t0=t0, n_candidates=0)
    memo: dict = {}  # measurements by coarse curve
    fines = _screen(fine_img, _shortlist(cands, wc, settings.n_fine_candidates), s_u, s_v, settings, memo)
    if not fines:
        return _refused("no candidate edge could be measured at full resolution", t0=t0, n_candidates=len(cands))
    fines.sort(key=lambda t: -t[0])
    q, f, c = _choose(fines, w, settings, s_u)
    screened_ok = _horizon_like(f.feats, settings, s_u)
    q0_screen = q
    # the horizon is the top of the sea: look for a weaker horizon-like edge above the one chosen
    for _ in range(3):
        if not _horizon_like(f.feats, settings, s_u):
            break
        uc = (np.arange(wc) + 0.5) * s_u - 0.5
        top = (f.curve(uc) + 0.5) / s_v - 0.5 - 2.0
        above = (np.full(wc, -1e9) if band is None else band[0], top if band is None else np.minimum(band[1], top))
        if not coarse.has_edges_in(above):  # a clean sky: nothing above to look at
            break
        c_above = find_candidates(coarse, max_tilt_deg=settings.max_tilt_deg, band=above, n_peaks=4)
        measured = [t for t in _evaluate_candidates(fine_img, c_above[:3], s_u, s_v, settings, memo)
                    if median(t[1].curve(uc) - f.curve(uc)) < -2.0]
        fines += measured  # rivals for the margin below, even when not horizon-like
        f_above = [t for t in measured if _horizon_like(t[1].feats, settings, s_u) and t[0] >= 0.15]
        if not f_above:
            break
        q, f, c = min(f_above, key=lambda t: float(median(t[1].curve(uc))))
    full = _fine_stage(fine_img, f.curve, c.polarity, 1.0, settings, blur=f.feats["blur_px"])
    if full is not None:
        f = full
    # margin over the best candidate that is a different curve and not below the chosen one
    uu = np.linspace(0, w - 1, 32)
    rivals = [qq for qq, ff, _ in fines if ff is not f and median(np.abs(ff.curve(uu) - f.curve(uu))) > 3.0
              and not median(ff.curve(uu) - f.curve(uu)) > 3.0]
    q2 = max(rivals, default=0.0)
    q = max(q, _quality(f, settings))
    margin = 1.0 - q2 / q if q > 0 else 0.0
    ft = dict(f.feats, candidates=_summaries(fines), quiet=c.quiet, region_step=c.step, coarse_score=c.score, n_candidates=len(cands))
    ft["rival_quality"] = q2
    conf = _quality(f, settings) * _ramp(margin, 0.0, 0.35)
    if not screened_ok:  # the fallback "best" edge was never horizon-like: the full fit cannot vouch for it
        conf = min(conf, q0_screen)
    # sea texture must not continue above the horizon (a foam or surf line under a faint horizon).
    # Not asked of an edge smooth to 0.2 px across the frame: breaking waves are never that
    # straight, while a cloud bank just above a crisp horizon has texture of its own.
    tex_ratio, tex_contrast = sea_texture_above(coarse, _to_coarse(f.curve, s_u, s_v))
    tex_ok = 1.0
    if np.isfinite(tex_ratio) and tex_contrast >= 1.0 and f.feats["rms_px"] > 0.2:
        tex_ok = _ramp(tex_ratio, 0.35, 0.15)
        conf *= tex_ok
    ft["quality"] = q
    ft["sea_texture_above"] = float(tex_ratio) if np.isfinite(tex_ratio) else None
    # what ``track_horizon`` carries to the next frames: the share of the confidence that came from
    # the rivals and the texture above (it does not measure them); none when the screening could
    # not vouch for the edge
    if screened_ok:
        ft["track_factor"] = _ramp(margin, 0.0, 0.35) * tex_ok
        # and the edge it is: a tracked edge must stay like it (a jump to another edge is refused)
        ft["track_ref"] = dict(step=f.feats["step"], snr=f.feats["snr"], quality=_quality(f, settings),
                               blur=f.feats["blur_px"])
    # hard gates, with the reason a person can act on
    reason = ""
    if ft["snr"] < settings.min_snr:
        reason = f"edge too faint (contrast/noise {ft['snr']:.1f} < {settings.min_snr:g})"
    elif ft["coverage"] < settings.min_coverage:
        reason = f"edge covers too little of the width ({ft['coverage']:.0%} < {settings.min_coverage:.0%})"
    elif ft["span"] < settings.min_span:
        reason = f"edge spans too little of the width ({ft['span']:.0%} < {settings.min_span:.0%})"
    elif ft["rms_px"] > settings.max_rms_px:
        reason = f"edge is not smooth (RMS {ft['rms_px']:.2f} px > {settings.max_rms_px:g} px): land, cloud or deck"
    elif conf < settings.min_confidence and tex_ok < 0.6:
        reason = (f"sea texture continues above the edge ({tex_ratio:.0%} of that below): "
                  "probably a foam or surf line under a faint horizon")
    elif conf < settings.min_confidence:
        reason = (f"ambiguous: another edge is nearly as good (margin {margin:.0%})" if margin < 0.35
                  else f"low confidence {conf:.2f}")
    if reason:
        return _refused(reason, conf, t0=t0, **ft)
    inl = f.inl
    pts = np.stack([f.u[inl], f.v[inl]], -1)
    sig = np.maximum(f.sig[inl], 1e-3)
    wts = np.minimum(1.0, (settings.sigma_ref_px / sig) ** 2)
    return HorizonResult(True, "", conf, pts, wts, sig, f.curve, c.polarity, ft, time.perf_counter() - t0)


def track_horizon(image: np.ndarray, prior: HorizonResult, *, settings: HorizonSettings | None = None
                  ) -> HorizonResult | None:
    """The horizon of a video frame near the previous frame's, or None when that cannot be vouched
    for (the caller then runs ``detect_horizon``).

    SYNOPSIS
        res = track_horizon(image, prior) or detect_horizon(image, camera=cam, prior=prior)

    The previous frame's horizon moves between frames by the change of ship attitude: nearly a
    shift and a tilt of the same curve. So, instead of the coarse search and the screening:

    1. **Where is it now.** At 24 full-resolution columns, the strip within ±``prior_band_px`` of the
       prior curve, binned by the offset d from the curve, smoothed (σ 0.8 px); per column the
       *topmost* gradient peak of the prior's polarity at least half as strong as the strip's
       strongest (the horizon is the top of the sea: a foam line or a hull below may be stronger),
       sub-pixel by a parabola; a robust straight line d(u) through those offsets (Tukey).
       The guide is the prior curve plus that line.
    2. **Fine stage**, as ``detect_horizon``'s final one (``_fine_stage`` with the prior's edge
       blur): 64 columns in a narrow band around the guide, the robust polynomial of the prior's
       degree (the lens's and the attitude's; ``detect_horizon`` chooses it by BIC).
    3. **Checks.** The hard gates of ``detect_horizon`` and its "horizon-like" thresholds (coverage
       ≥ 0.7, span ≥ 0.75), the curve within 2 px of the guide (median), the confidence
       ``quality × track_factor`` ≥ ``min_confidence``, where ``track_factor`` (the margin over
       rival edges and the sea-texture check) is carried from the last full detection: this path
       measures neither; and the same edge as that detection's (``track_ref``): signed contrast
       within a factor 2, contrast/noise ≥ ½, quality ≥ 0.8 of it, edge blur within a factor 1.5
       — a prior that has slipped onto
       a wave or foam edge, or a horizon fading into fog, is left to ``detect_horizon``. Any
       failure returns None.

    Steps 1 and 2 are each one jitted computation (vision/horizon_track.py: ``locate``,
    ``measure``) on image blocks numpy gathers; step 3 is numpy.

    ARGUMENTS
        image: as for ``detect_horizon``; prior: a found ``HorizonResult`` of the previous frame
        of the same camera that carries ``features["track_factor"]`` (one from ``detect_horizon``
        or from this function, which carries ``track_factor`` and ``track_ref`` along);
        settings: ``HorizonSettings``.
    RETURNED VALUE
        ``HorizonResult`` (``features["tracked"]`` True) or None. On simulated frames its points
        agree with ``detect_horizon``'s to a few hundredths of a pixel (tests/test_horizon_sim.py).
    """
    t0 = time.perf_counter()
    settings = settings or HorizonSettings()
    if prior is None or not prior.found or prior.curve is None or prior.polarity == 0:
        return None
    factor = prior.features.get("track_factor")
    ref = prior.features.get("track_ref")
    blur = prior.features.get("blur_px")
    if factor is None or ref is None or blur is None or not np.isfinite(blur):
        return None
    a = np.asarray(image)
    gamma = settings.gamma if settings.gamma is not None else (2.2 if _is_colour(a) else 1.0)
    if a.ndim == 3 and a.shape[2] >= 3 and gamma != 1.0 and a.dtype in (np.uint8, np.uint16):
        grey = None  # the fine stage reads the colour pixels it needs, by table lookup
        h, w = a.shape[:2]
    elif a.ndim == 2 and a.dtype == np.uint8:
        grey = a  # already grey levels 0–255 (``to_grey`` would only copy it to float)
        h, w = a.shape
    else:
        grey = to_grey(a)
        if a.dtype.kind == "f" and not np.all(np.isfinite(grey)):
            grey = np.nan_to_num(grey)
        h, w = grey.shape
    if h < 16 or w < 32:
        return None
    fine_img = _Linear(a, grey, gamma, (h, w))
    pol = int(prior.polarity)
    # 1. where is it now: the topmost strong edge in each strip around the prior curve
    u_cols, K = _columns(w, 24, settings)
    uf = u_cols.astype(float)
    vp = prior.curve(uf)
    band = float(settings.prior_band_px)
    inside = (vp >= -band) & (vp <= h - 1 + band)
    if np.count_nonzero(inside) < 12:
        return None
    c = prior.curve
    R = int(np.ceil(band))
    if 2 * R + 1 > h:
        return None
    I, r0, _, vg, v_c, col_ok = strip_blocks(fine_img, c, u_cols, R, K)
    n_found, n_line, *line = np.asarray(horizon_track.locate(
        I, r0, vg, v_c, col_ok, inside, (uf - c.u0) / c.half_width, pol, band, R=R))
    if n_found < 12 or n_line < 0.6 * np.count_nonzero(inside):
        return None
    coeffs = np.array(c.coeffs, float)
    coeffs[-2:] += line
    guide = PolyCurve(coeffs, c.u0, c.half_width)
    # 2. the fine stage of ``detect_horizon``
    # (the curve's degree is the lens's and the attitude's, kept from the last full detection)
    f = _tracked_fine(fine_img, guide, pol, settings, blur, c.degree)
    if f is None:
        return None
    # 3. checks
    ft = f.feats
    uu = np.linspace(0, w - 1, 32)
    if not (_passes(ft, settings) and ft["coverage"] >= 0.7 and ft["span"] >= 0.75
            and median(np.abs(f.curve(uu) - guide(uu))) <= 2.0):
        return None
    q = _quality(f, settings)
    conf = q * float(factor)
    # the same edge as the last full detection's: contrast within a factor 2, contrast/noise at
    # least half, quality at least 0.8 of it, edge blur within a factor 1.5 (the references are
    # that detection's, carried unchanged, so that a slow drift cannot compound over the tracked
    # frames; the blur tells the sea horizon from a sharper or softer edge 40–80 px off, which the
    # other tests can pass once the curve has the prior's degree)
    r_step = ft["step"] / ref["step"] if ref["step"] else 0.0
    r_blur = ft["blur_px"] / ref["blur"] if ref.get("blur") else 1.0
    if (conf < settings.min_confidence or not 0.5 <= r_step <= 2.0 or ft["snr"] < 0.5 * ref["snr"]
            or q < 0.8 * ref["quality"] or not (1 / 1.5 <= r_blur <= 1.5)):
        return None
    inl = f.inl
    pts = np.stack([f.u[inl], f.v[inl]], -1)
    sig = np.maximum(f.sig[inl], 1e-3)
    wts = np.minimum(1.0, (settings.sigma_ref_px / sig) ** 2)
    feats = dict(ft, quality=q, track_factor=float(factor), track_ref=ref, tracked=True,
                 track_shift_px=float(median(guide(uu) - c(uu))))
    return HorizonResult(True, "", conf, pts, wts, sig, f.curve, pol, feats, time.perf_counter() - t0)


def with_settings(**kw) -> HorizonSettings:
    """``HorizonSettings`` with some fields changed."""
    return replace(HorizonSettings(), **kw)
