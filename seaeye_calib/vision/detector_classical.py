"""Classical vessel detector: sea-surface anomalies in a band around the horizon (no weights).

The thesis's saliency idea (§2.3.1, §5.2: image regions "which stand out relatively to their
neighboring pixels"), made sea-specific and scale-aware. docs/detector.md has the measured figures.

1. **Band.** Only rows from ``above_frac``·H over the horizon (superstructures seen against the
   sky) down to the row where the sea is ``min_range_m`` away (``FrameScene.range_m``; else
   ``below_frac``·H) are searched. The band is cut out, turned grey and downscaled by an integer
   factor to at most ``max_work_width`` columns (INTER_AREA). When that factor f is > 1, the band's
   far part (from ``fine_above_frac``·H over the horizon to where the sea is ``fine_strip_m``
   away) is searched again at ⌈f/2⌉ and its boxes that overlap no box of the first pass are added
   (``_with_fine_strip``): small far boats vanish at the coarse scale.
2. **Horizon-rectified rows.** Each work column is resampled at rows d = −A … B relative to the
   horizon (``FrameScene.horizon_v``, cv2.remap). The sea's brightness depends on the depression,
   i.e. on d, and only slowly on the column (sun azimuth, vignetting), so in these coordinates a row
   is one statistical population even when the ship rolls or the lens bends the horizon.
3. **Background (two passes).** Per row, medians of blocks of W/``blocks`` columns and a running
   median over ``bg_blocks`` blocks × 3 rows. Pass 1 also uses a wide running median
   (``wide_blocks``) so that a big near hull, wider than the local window, is found — at the
   frame's sides also with the window mirrored there, for objects touching the side whose inner
   end is a sharp vertical edge (``edge_sharpness``: a hull cut by the frame's side, which fills
   the replicated end of the window); pass 2 repeats the block statistics without the pixels of
   pass 1's dark objects (blocks mostly covered are interpolated along the row), so a hull does not
   darken its own background.
4. **Noise.** σ = mean |residual| × √(π/2) over blocks of ``noise_rows`` rows (without the objects),
   running-median smoothed over ``noise_blocks`` blocks × 5 rows, floored at ``noise_floor`` grey
   levels; z = residual / σ. A coherent noise σ_c (spread of the block-level residuals) is kept too.
5. **Components.** Dark (z < −``k_low``) and bright (z > ``k_low_bright``) pixels form separate
   8-connected components (3×3 closing), trimmed to the pixels with ≥ ``rel_peak`` of the peak
   contrast within ``peak_radius`` px and ≥ ``rel_peak_global`` of their component's peak (a faint
   swell trough touching a hull falls away, a fainter hull touching a dark one stays). A component is kept when it is
   *strong* (a pixel past ``k_high``, or ``k_high_bright`` for bright ones, × the roughness factor
   e = max(1, σ/σ_ref)^``rough_exponent``, σ_ref the frame's smoothest σ: rough sea is heavy
   tailed; or, dark, a mean |r| ≥ ``k_mean_dark`` × its mean σ over ≥ ``n_mean_dark`` px with a
   Weber contrast ≥ ``weber_mean_dark`` and a width ≤ ``aspect_mean_dark`` × its height — or of
   any shape with a Weber contrast ≥ ``weber_band_dark``: a big dark hull in sun glitter, or a long
   low one in a rough near sea, whose mean has no heavy tail), *coherent* (|mean residual| ≥
   ``k_coherent``·σ_c) and *sharp* (median |∇I|/|r| on its outline ≥ ``min_sharpness`` per px: a
   blurred step gives ≈ 1/blur, a soft patch of sea far less).
6. **One box per vessel.** Parts are linked pairwise (single linkage on their own boxes): boxes
   that overlap or touch corner to corner, parts stacked vertically (columns overlapping by half
   the narrower, gap ≤ max(1 px, ``stack_gap``·taller)), side by side (rows overlapping by half, gap ≤
   ``merge_gap_px``, bottoms within ``side_bottom`` of the taller: one waterline), and a part
   standing on a group's top within its columns (a superstructure over a low-contrast hull) — each
   of these but side by side only when the parts' pixels come within ``link_reach`` px, or what
   lies near both is mostly not sea (``gap_reach``, ``gap_z``, ``gap_share``): a box is not an
   outline, and a rolled far hull over a near deck has its box touching the near one's; then
   groups side by side on one waterline, by the groups' boxes (a faint hull beside its bridge and a
   sunlit face, which link only as a group). A group whose bottom outline steps by more than
   ``split_step`` of its height and more than 2 rows (from one column to the next, or over up to
   3 columns between level stretches), the outline's level differing across it next to the cut or
   3 columns further out (a notch where two parts of a hull meet is no step), is cut there (a far
   vessel behind a near one: different waterline rows), the biggest step first, each judged
   within the piece it cuts (and tried again once others have narrowed it) — at a column no part
   crosses (two vessels whose parts only touch) also into pieces narrower than that
   (``split_whole_px``), and a stretch of the outline lower than on both sides, which lie on one
   row (a boat in front of a ship: ``tooth_outer``), at any width; a piece that is no part's
   main piece joins the piece on its waterline where its parts lie (a ship's two ends beyond a
   boat), and parts cut by a piece's edge stay whole where most of them lies
   (``_pieces_of_parts``: a ship's hull above a boat in front of it is the ship's); last,
   neighbouring pieces whose median bottom rows lie within max(1, ``rejoin_level`` × the group's
   height) rows are joined again (one waterline: the step was a notch of one hull's outline).
   ``split_step`` is not below ``side_bottom``, so that a cut does not undo a side-by-side link.
7. **Plausibility** of each group: the bottom below the horizon (or ≤ ``hull_down_px`` above: a
   hull-down ship is cut by it); ``min_aspect`` ≤ width/height ≤ ``max_aspect``; in metres from
   ``FrameScene.px_per_m`` at the bottom centre: height in [``min_height_m``, ``max_height_m``],
   width ≤ ``max_length_m``; nearer than ``near_range_m`` a Weber contrast ≥ ``near_min_contrast``
   (no haze there to excuse a faint blob), a peak |z| ≥ ``near_peak_z``·e, or a dark and a bright
   part each past ``near_bipolar_z``·e (a small boat's hull and cabin); not touching the
   band's bottom edge (own ship's bow and rails, the nearest sea); matched-filter SNR =
   Σ|r| / (σ √n) ≥ ``snr_min``·e.
8. **Score** = 1 − exp(−SNR / (e · ``snr_scale``)), halved for a box touching the frame's left or
   right edge (own-ship structure, cut vessels); kept when ≥ ``min_score``. A kept box inside
   another kept box, its bottom ≥ 2 work px above the other's, is a part of that vessel (a mast,
   a superstructure, a sunlit face that did not link) and is dropped; so is a narrow tall box
   (≤ ``mast_share`` of the other's width, ≥ ``mast_tall`` × as tall as wide) sticking up out
   of another's top and ending inside it (a crane or mast on a pale hull).

Pixel convention: docs/conventions.md ((0, 0) is the centre of the top-left pixel). Boxes are the
extents (pixel edges, ±0.5) of the group's pixels.

SYNOPSIS
    det = ClassicalDetector()                                     # or ClassicalDetector(k_high=6.0)
    scene = frame_scene(cam, pitch_rad, roll_rad)                 # seaeye_calib.estimate.scene
    dets = det.detect(image_bgr, scene)                           # list[Detection], label "boat"
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from seaeye_calib.vision.detection import Detection, FrameScene
from seaeye_calib.vision.horizon import to_grey


@dataclass(frozen=True)
class ClassicalSettings:
    """Parameters of ``ClassicalDetector`` (module docstring; defaults as measured in docs/detector.md).

    Lengths in work pixels unless the name says otherwise; grey levels on the 0–255 scale.
    """

    # band and scale
    max_work_width: int = 1024  # integer downscale until the band is at most this wide
    fine_strip_m: float = 2000.0  # when downscaled: the band's far part, sea farther than this, also searched
    # at half the downscale (a 3 × 2 px boat at 4 km is a 1.5 × 1 px blob at ×2; 0: off)
    fine_above_frac: float = 0.015  # … from this share of the frame height over the horizon (the boats it is
    # for lie below the horizon; measured: 0.07, 0.03, 0.015 and 0.008 find the same on 17 fullhd sets)
    fine_smooth_px: float = 1.2  # … with this smoothing (in the fine pass's pixels)
    above_frac: float = 0.07  # band rows above the horizon, share of the frame height
    below_frac: float = 0.30  # band rows below the horizon when the range is not known
    max_below_frac: float = 0.6  # cap on the band below the horizon (share of the frame height)
    min_range_m: float = 150.0  # nearest waterline searched (sets the band's bottom row)
    # background and noise
    blocks: int = 64  # block width = work width / blocks
    bg_blocks: int = 7  # running-median window of the local background, in blocks (× 3 rows)
    wide_blocks: int = 33  # … of pass 1's wide (dark-only) background
    noise_blocks: int = 15  # … of the noise (× 5 rows)
    noise_rows: int = 3  # rows per noise block (swell bands vary from row to row)
    noise_floor: float = 0.8  # σ never below this (JPEG, quantisation)
    smooth_px: float = 0.7  # Gaussian σ on the band before the residual
    mask_fraction: float = 0.3  # pass 2 interpolates blocks with less than this share of sea pixels
    # components
    k_low: float = 2.5  # dark region threshold on |z|
    k_high: float = 5.0  # dark seed threshold (× roughness)
    k_low_bright: float = 3.5  # bright region threshold
    k_high_bright: float = 8.0  # bright seed threshold (× roughness; glitter is bright)
    k_mean_dark: float = 4.0  # … or, dark, a mean |r| ≥ this × its mean σ (no roughness factor) …
    n_mean_dark: int = 12  # … over ≥ this many work px …
    weber_mean_dark: float = 0.3  # … with a Weber contrast ≥ this (a big dark hull in sun glitter) …
    aspect_mean_dark: float = 4.0  # … and a width ≤ this × its height
    weber_band_dark: float = 0.4  # … or of any shape, with a Weber contrast ≥ this …
    plateau_band_dark: float = 0.6  # … and a mean |r| ≥ this × its peak |r| (a flat-toned hull)
    k_low_wide: float = 3.0  # pass 1, wide channel: region …
    k_high_wide: float = 5.0  # … and seed thresholds
    rel_peak: float = 0.25  # a component keeps its pixels with ≥ this share of its peak contrast
    rough_exponent: float = 0.5  # roughness factor e = max(1, σ / σ_ref)^this
    peak_radius: int = 5  # trimming compares a pixel with the peak contrast within this many work px
    rel_peak_global: float = 0.1  # … and with this share of its whole component's peak
    k_coherent: float = 4.0  # |mean residual| ≥ this × the coherent (block-level) noise
    min_sharpness: float = 0.3  # median |∇I| / |r| on the outline, per px
    edge_sharpness: float = 0.45  # pass 1 at the frame's sides: the wide window mirrored, for objects whose
    # inner end is this sharp (|∂I/∂u| / |r|; 0: off)
    # grouping
    merge_gap_px: float = 2.0  # side-by-side parts merge across at most this gap …
    side_bottom: float = 0.15  # … when their bottoms differ by at most this share of the taller part
    stack_gap: float = 0.0  # parts stacked in one column range merge across max(1 px, this × the taller's height)
    link_reach: int = 2  # parts whose boxes overlap, stack or touch link only if their pixels come within
    # this many work px (Chebyshev; 0: the boxes alone decide) …
    gap_reach: int = 6  # … or if, of the pixels within this many work px of both, …
    gap_z: float = 3.0  # … at least ``gap_share`` are not sea: |wide-window z| ≥ this (a pale
    gap_share: float = 0.3  # superstructure the residual did not keep, between a funnel and its hull)
    split_step: float = 0.15  # cut a group where its bottom outline steps by more than this share of its height (and 2 rows)
    split_whole_px: int = 4  # … also into pieces narrower than its share (≥ this many columns) where no
    # part crosses the step: two vessels whose parts only touch (0: off)
    tooth_outer: float = 0.5  # a stretch of the bottom outline lower than on both sides, one level there (a
    # boat in front of a ship), is cut out at any width ≥ 4 columns when each side is ≥ this × its width (0: off)
    rejoin_level: float = 0.15  # neighbouring pieces of a cut group whose waterlines (median bottom rows) lie
    # within max(1, this × the group's height) rows are one hull again: the step was a notch (0: off)
    # plausibility (full-res px and metres)
    hull_down_px: float = 2.0  # the bottom may lie this far above the horizon
    min_aspect: float = 0.25  # width ≥ min_aspect · height
    max_aspect: float = 16.0  # width ≤ max_aspect · height (long thin streaks are swell and sheen)
    min_height_m: float = 1.5
    max_height_m: float = 80.0
    max_length_m: float = 420.0
    near_range_m: float = 1500.0  # nearer than this a vessel needs …
    near_min_contrast: float = 0.15  # … a Weber contrast (mean |residual| / background) ≥ this
    near_peak_z: float = 18.0  # … or a peak |z| ≥ this × roughness (a hull much larger than its contrast)
    near_bipolar_z: float = 6.0  # … or a dark and a bright part, each past this |z| × roughness
    snr_min: float = 8.0  # matched-filter SNR a group needs (× roughness)
    # output
    snr_scale: float = 20.0  # score = 1 − exp(−SNR / (roughness · snr_scale))
    min_score: float = 0.3
    max_detections: int = 50
    mast_share: float = 0.25  # a box ≤ this share of another's width, within its columns, …
    mast_tall: float = 1.5  # … ≥ this × as tall as wide and ending inside it above its bottom: a mast

    def __post_init__(self):
        # settings a frame cannot survive are refused here, not met on every frame of a run
        for fl in dataclasses.fields(self):
            x = getattr(self, fl.name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or math.isnan(x) or x < 0:
                raise ValueError(f"{fl.name} must be a number ≥ 0, got {x!r}")
        for name in ("max_work_width", "blocks", "bg_blocks", "wide_blocks", "noise_blocks", "noise_rows",
                     "max_detections"):
            x = getattr(self, name)
            if x != int(x) or x < 1 or math.isinf(x):
                raise ValueError(f"{name} must be a whole number ≥ 1, got {x!r}")
        for name in ("n_mean_dark", "peak_radius", "link_reach", "gap_reach", "split_whole_px"):  # pixel counts, 0 allowed
            x = getattr(self, name)
            if math.isinf(x) or x != int(x):
                raise ValueError(f"{name} must be a whole number ≥ 0, got {x!r}")
        for name in ("bg_blocks", "noise_blocks", "noise_rows"):  # centred running windows
            if getattr(self, name) % 2 == 0:
                raise ValueError(f"{name} must be odd (a window centred on its block), got {getattr(self, name)!r}")


@dataclass
class _Blob:
    d0: int  # rectified rows (work px), inclusive
    d1: int
    u0: int  # work columns, inclusive
    u1: int
    labels: list = field(default_factory=list)
    dark: bool = True


def _horizon_rows(scene: FrameScene | None, w: int) -> np.ndarray | None:
    """The scene's horizon rows (W,) when it gives a usable one (right length, a finite row), else None."""
    hv = None if scene is None or scene.horizon_v is None else np.asarray(scene.horizon_v, float)
    return None if hv is None or hv.shape != (w,) or not np.any(np.isfinite(hv)) else hv


@functools.lru_cache(maxsize=16)
def _fine_settings(s: ClassicalSettings, w: int, f: int) -> ClassicalSettings:
    """The fine far strip's settings for a frame ``w`` px wide whose band is downscaled by ``f``: the
    strip's rows, downscale ⌈f/2⌉, the work-pixel lengths that stand for scene sizes (merge gap,
    peak radius, link and gap reach) scaled to it, its own smoothing, no strip of its own. Per run, not per frame."""
    ff = math.ceil(f / 2)
    k = f / ff
    return dataclasses.replace(s, max_work_width=math.ceil(w / ff), min_range_m=s.fine_strip_m,
                               above_frac=s.fine_above_frac, fine_strip_m=0.0, smooth_px=s.fine_smooth_px,
                               merge_gap_px=s.merge_gap_px * k, peak_radius=int(round(s.peak_radius * k)),
                               link_reach=int(round(s.link_reach * k)), gap_reach=int(round(s.gap_reach * k)))


def _fill_nan(hv: np.ndarray) -> np.ndarray:
    """Horizon rows with NaN columns filled by linear extrapolation from the valid ones."""
    hv = np.asarray(hv, float)
    ok = np.isfinite(hv)
    if ok.all():
        return hv
    u = np.arange(hv.size, dtype=float)
    if ok.sum() >= 2:
        iu = np.flatnonzero(ok)
        out = np.interp(u, iu, hv[ok])
        # linear extrapolation at the ends (np.interp holds them constant)
        lo, hi = iu[0], iu[-1]
        s_lo = (hv[iu[min(10, iu.size - 1)]] - hv[lo]) / max(iu[min(10, iu.size - 1)] - lo, 1)
        s_hi = (hv[hi] - hv[iu[max(iu.size - 11, 0)]]) / max(hi - iu[max(iu.size - 11, 0)], 1)
        out[:lo] = hv[lo] + s_lo * (u[:lo] - lo)
        out[hi + 1:] = hv[hi] + s_hi * (u[hi + 1:] - hi)
        return out
    return np.full_like(hv, np.nan)


class ClassicalDetector:
    """Sea-surface anomaly detector (module docstring). ``name`` = "classical"; needs no weights.

    ``detect(image, scene)`` is stateless between frames. ``scene.horizon_v`` should be given (from
    the frame's horizon or the camera at the frame's attitude); without it the whole frame is
    searched against a row-wise background and only pixel-size filters apply.
    """

    name = "classical"

    def __init__(self, settings: ClassicalSettings | None = None, **overrides):
        s = settings or ClassicalSettings()
        if overrides:
            s = dataclasses.replace(s, **overrides)
        self.settings = s
        self.last_debug: dict | None = None  # filled when detect(..., debug=True)

    # ------------------------------------------------------------------------------------ band
    def _band(self, h: int, w: int, scene: FrameScene):
        """Full-res horizon rows (W,), rows above / below the horizon, whether a horizon is known."""
        s = self.settings
        hv = _horizon_rows(scene, w)
        if hv is None:
            return np.full(w, -0.5), 0.0, float(h), False
        hv = _fill_nan(hv)
        above = s.above_frac * h
        below = s.below_frac * h
        if scene.range_m is not None:
            uc = np.array([0.25, 0.5, 0.75]) * (w - 1)
            off = np.geomspace(1.0, s.max_below_frac * h, 24)
            vv = np.interp(uc, np.arange(w), hv)[:, None] + off[None, :]
            rng = np.asarray(scene.range_m(np.broadcast_to(uc[:, None], vv.shape), vv), float)
            near = ~(rng > s.min_range_m)  # NaN (outside the lens) counts as near
            idx = np.where(near.any(1), near.argmax(1), off.size - 1)
            below = float(np.max(off[idx])) + 4.0
        below = min(below, s.max_below_frac * h)
        return hv, above, below, True

    # ---------------------------------------------------------------------------------- detect
    def _side_hulls(self, Mw, Bw, kw, Sw_row, wide, Sw, Rs, inside, trim) -> np.ndarray:
        """Pass 1's dark objects at the frame's sides that the replicated wide window misses: a big
        near hull cut by the frame's side fills the replicated end of the window and becomes its own
        background there. Mirrored at the side, the window sees the sea beyond the hull's inner end.
        The sea itself often darkens towards the sides (its sky reflection), which the mirrored
        window calls dark too, and so does real surf (dark water between foam lines), so only
        objects touching the side whose inner end is a sharp vertical edge count
        (``_inner_end_sharpness`` ≥ ``edge_sharpness``): a hull's end, not a gradient or a band
        fading along the row. ``Mw``, ``Bw``: pass 1's wide block medians and background (rows ×
        blocks), ``Sw_row`` its spread per row (rows × 1, before the pixel noise floors it), ``kw``
        its window; ``wide`` makes a block background a residual of
        the band ``Rs``, ``Sw`` the noise per pixel. Returns a mask of the band."""
        s = self.settings
        out = np.zeros(Rs.shape, bool)
        Bws = _running_median(_running_median(Mw, kw, 1, mode="symmetric"), 3, 0)
        # the two windows differ only within half a window of the sides; where the mirrored one is
        # not brighter by the region threshold it finds nothing the replicated one does not (the
        # spread before its floor: a lower threshold, more columns)
        lit = np.flatnonzero(np.any(Bws - Bw > s.k_low_wide * Sw_row, axis=0))
        if lit.size == 0:
            return out
        n, gw = Mw.shape[1], Rs.shape[1]
        rws = wide(Bws)
        zws = np.where(inside, rws / Sw, 0.0)
        for blocks, at_left in ((lit[lit < n // 2], True), (lit[lit >= n - n // 2], False)):
            if blocks.size == 0:
                continue
            # only the columns next to the side where the windows differ (one block more: the
            # background is interpolated between block centres), so the components stay cheap
            c = int(min(gw, math.ceil((blocks.max() + 2 if at_left else n - blocks.min() + 1) * gw / n)))
            sl = slice(0, c) if at_left else slice(gw - c, gw)
            _, lab, st, seeded = _components(zws[:, sl] < -s.k_low_wide, zws[:, sl] < -s.k_high_wide, -rws[:, sl], *trim)
            touch = st[:, 0] == 0 if at_left else st[:, 0] + st[:, 2] >= c
            cand = np.asarray([k for k in seeded if touch[k]], np.int64)
            if cand.size:
                sharp = _inner_end_sharpness(cand, lab, rws[:, sl], Rs[:, sl], at_left)
                out[:, sl] |= np.isin(lab, cand[sharp >= s.edge_sharpness])
        return out

    def detect(self, image: np.ndarray, scene: FrameScene | None = None, *, debug: bool = False) -> list[Detection]:
        """Vessel detections in ``image`` ((H, W) grey or (H, W, 3) BGR, uint8/uint16)."""
        s = self.settings
        scene = scene if scene is not None else FrameScene()
        img = np.asarray(image)
        if img.ndim not in (2, 3):
            raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}")
        h, w = img.shape[:2]
        f = max(1, math.ceil(w / s.max_work_width))
        out = self._detect(img, scene, f, debug)
        if f > 1 and s.fine_strip_m > 0 and scene.range_m is not None and _horizon_rows(scene, w) is not None:
            out = self._with_fine_strip(img, scene, f, out)
        out.sort(key=lambda d: -d.score)
        return out[: s.max_detections]

    def _with_fine_strip(self, img: np.ndarray, scene: FrameScene, f: int, coarse: list[Detection]) -> list[Detection]:
        """``coarse`` (the whole band at downscale ``f``) and the detections of the band's far part
        (from ``fine_above_frac`` × H over the horizon down to where the sea is ``fine_strip_m``
        away) at downscale ⌈f/2⌉ that overlap no coarse box (in area): the small far boats the
        coarse pass has no candidate for (a 3 × 2 px boat at 4 km is a 1.5 × 1 px blob at ×2, under
        the seed threshold after the band's smoothing; its settings: ``_fine_settings``). Where the passes overlap the coarse boxes stand: there the fine pass sees the tops of near
        vessels cut by the strip's bottom, and re-boxing what the coarse pass found was measured to
        lose more than it gains (docs/detector.md)."""
        ff = math.ceil(f / 2)
        fine = ClassicalDetector(_fine_settings(self.settings, img.shape[1], f))
        # no smaller box than a coarse work pixel: the 1-px blobs the fine pass adds are noise
        fd = [d for d in fine._detect(img, scene, ff, False)
              if min(d.box[2] - d.box[0], d.box[3] - d.box[1]) >= f - 1e-6]
        if not fd or not coarse:
            return coarse + fd
        C = np.array([d.box for d in coarse], float)
        F = np.array([d.box for d in fd], float)
        # overlapping in area, not merely sharing an edge: a fine box beside a coarse one is more often
        # a small far boat next to a nearer vessel than a second box of it (boxes sharing an edge, or
        # within one coarse pixel, counted as touching: 1776 and 1775 hits against 1777 of 2005, the
        # same 90 false detections, on 17 fullhd sets)
        overlaps = ((np.minimum(F[:, None, 2], C[None, :, 2]) > np.maximum(F[:, None, 0], C[None, :, 0]))
                    & (np.minimum(F[:, None, 3], C[None, :, 3]) > np.maximum(F[:, None, 1], C[None, :, 1]))).any(axis=1)
        return coarse + [d for d, o in zip(fd, overlaps) if not o]

    def _detect(self, img: np.ndarray, scene: FrameScene, f: int, debug: bool) -> list[Detection]:
        """One pass over the band at downscale ``f`` (steps 1–8 of the module docstring)."""
        s = self.settings
        h, w = img.shape[:2]
        hv, above, below, has_h = self._band(h, w, scene)
        if has_h:
            top = int(max(0, math.floor(np.min(hv) - above)))
            bot = int(min(h, math.ceil(np.max(hv) + below) + 1))
        else:
            top, bot = 0, h
        if bot - top < 4 * f:
            return []
        top -= top % f  # keep the work grid aligned with the full-res grid
        crop = img[top:bot]
        grey = to_grey(crop)
        if f > 1:
            hh = (grey.shape[0] // f) * f
            ww = (w // f) * f
            grey = cv2.resize(grey[:hh, :ww], (ww // f, hh // f), interpolation=cv2.INTER_AREA)
        gh, gw = grey.shape
        # horizon in work coordinates (pixel centres: x_work = (x + 0.5) / f − 0.5)
        uw = np.arange(gw, dtype=float)
        u_full = (uw + 0.5) * f - 0.5
        hv_w = (np.interp(u_full, np.arange(w), hv) - top + 0.5) / f - 0.5
        A = int(math.ceil(above / f)) if has_h else 0
        B = int(math.ceil(below / f)) if has_h else gh - 1
        d = np.arange(-A, B + 1, dtype=np.float32)
        map_y = (hv_w[None, :] + d[:, None]).astype(np.float32)
        map_x = np.broadcast_to(uw[None, :].astype(np.float32), map_y.shape).copy()
        R = cv2.remap(grey, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        inside = (map_y >= -0.5) & (map_y <= gh - 0.5)
        nr = R.shape[0]

        # ---- background and noise on blocks
        nb = max(4, min(s.blocks, gw // 4))
        bw = int(math.ceil(gw / nb))
        pad = nb * bw - gw
        Rp = np.pad(R, ((0, 0), (0, pad)), mode="edge") if pad else R
        Rs = cv2.GaussianBlur(Rp, (0, 0), s.smooth_px) if s.smooth_px > 0 else Rp
        win = min(s.bg_blocks, _odd(nb))
        M = _block_median(Rs, bw)
        up = lambda a: cv2.resize(a.astype(np.float32), (nb * bw, nr), interpolation=cv2.INTER_LINEAR)[:, :gw]
        Rs = Rs[:, :gw]

        def local(Mb, excl=None, masked=None):
            Bl = _running_median(_running_median(Mb, win, 1), 3, 0)
            r = Rs - up(Bl)
            # noise: mean absolute residual (× √(π/2) = σ for Gaussian noise) over blocks of
            # ``noise_rows`` rows (horizontal swell bands vary from row to row), without the pixels
            # of the objects found in pass 1
            ar = np.pad(np.abs(r), ((0, 0), (0, pad)), mode="edge") if pad else np.abs(r)
            ok = np.ones_like(ar) if excl is None else (~excl).astype(np.float32)
            num = _block_sum(ar * ok, bw)
            den = _block_sum(ok, bw)
            if s.noise_rows > 1:
                num, den = _running_sum(num, s.noise_rows), _running_sum(den, s.noise_rows)
            S = 1.2533 * num / np.maximum(den, 1.0)
            if excl is not None:
                masked = masked | (den < 0.3 * bw * s.noise_rows)
            if masked is not None:
                S = _interp_masked(S, masked)
            S = _running_median(_running_median(S, min(s.noise_blocks, _odd(nb)), 1), 5, 0)
            S = np.maximum(S, s.noise_floor)
            sig = up(S)
            z = r / sig
            z[~inside] = 0.0
            return Bl, S, r, sig, z

        # pass 1: local background, and a wide one (robust to objects up to half the frame wide)
        Bl, S, r, sig, z = local(M)
        Mb = M
        Mw = 0.5 * (M[:, 0::2] + M[:, 1::2]) if nb % 2 == 0 else M
        kw = min(_odd(s.wide_blocks // (2 if nb % 2 == 0 else 1)), _odd(Mw.shape[1]))
        Bw = _running_median(_running_median(Mw, kw, 1), 3, 0)
        Sw_row = _running_median(1.4826 * np.median(np.abs(Mw - Bw), axis=1, keepdims=True), 5, 0)
        Sw = up(np.maximum(Sw_row, S))
        wide = lambda B: Rs - up(np.repeat(B, 2, axis=1) if nb % 2 == 0 else B)
        rw = wide(Bw)
        zw = rw / Sw
        zw[~inside] = 0.0
        trim = (s.rel_peak, s.peak_radius, s.rel_peak_global)  # component trimming (step 5)
        _, lab1, _, seeded1 = _components((z < -s.k_low) | (zw < -s.k_low_wide), (z < -s.k_high) | (zw < -s.k_high_wide),
                                          -np.minimum(r, rw), *trim)
        dark = np.isin(lab1, seeded1)
        if s.edge_sharpness > 0:
            dark |= self._side_hulls(Mw, Bw, kw, Sw_row, wide, Sw, Rs, inside, trim)
        if dark.any():
            # pass 2: block statistics without the pixels of the dark objects; blocks mostly covered by
            # them are interpolated along the row from their neighbours
            excl = cv2.dilate(dark.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            excl = np.pad(excl, ((0, 0), (0, pad))) if pad else excl
            masked = excl.reshape(nr, nb, bw).mean(axis=2) > 1.0 - s.mask_fraction
            M2 = _interp_masked(_block_median_masked(Rs if not pad else np.pad(Rs, ((0, 0), (0, pad)), mode="edge"),
                                                     excl, bw, plain=M), masked)
            Bl, S, r, sig, z = local(M2, excl, masked)
            Mb = M2
        # coherent noise: the spread of block-level residuals (swell bands, cloud reflections: texture
        # larger than a block, which the pixel σ does not see and a big faint blob would exploit)
        Sc = 1.4826 * _running_median(_running_median(np.abs(Mb - Bl), min(s.noise_blocks, _odd(nb)), 1), 3, 0)
        Sc = np.maximum(Sc, 0.25 * s.noise_floor)
        sig_c = up(Sc)
        if debug:
            self.last_debug = dict(R=R, Bg=up(Bl), Bw=up(Bw), sig=sig, z=z, zw=zw, f=f, top=top, A=A, hv_w=hv_w,
                                   dark1=dark)

        # ---- hysteresis components, one polarity at a time
        n_d, lab_d, st_d, keep_d = _components(z < -s.k_low, z < -s.k_high, -r, *trim)
        n_b, lab_b, st_b, keep_b = _components(z > s.k_low_bright, z > s.k_high_bright, r, *trim)
        lab = np.where(lab_d > 0, lab_d, np.where(lab_b > 0, lab_b + n_d, 0))
        stats = np.concatenate([st_d, st_b])
        cand = np.concatenate([keep_d, keep_b + n_d]).astype(np.int64)
        cand = cand[cand > 0]
        if cand.size == 0:
            return []
        is_dark = cand < n_d
        # thresholds grow with the sea's roughness: rough sea (waves, glitter) is heavy-tailed, its
        # troughs and crests reach further in σ units than sensor noise does
        ref = max(s.noise_floor, float(np.percentile(S, 10)))
        grad = _gradient(Rs)
        bgi = up(Bl)
        f_c = _features(cand, lab, r, z, sig, sig_c, grad, bgi)
        e_c = np.maximum(1.0, f_c["sigma"] / ref) ** s.rough_exponent
        strong = np.where(is_dark, f_c["z_min"] <= -s.k_high * e_c, f_c["z_max"] >= s.k_high_bright * e_c)
        # … but the roughness factor is for single pixels' heavy tails: a big dark hull in glitter
        # (σ 12 grey levels, z −13 at its darkest, Weber 0.8) is strong by its mean; a trough of
        # rough sea can be as dark, but is a band (wider than ``aspect_mean_dark`` × its height) —
        # not 40 % darker than the sea around it, as a long low hull near the camera is
        strong |= (is_dark & (s.k_mean_dark > 0) & (f_c["n"] >= s.n_mean_dark)
                   & (f_c["mean_abs_r"] >= s.k_mean_dark * f_c["sigma"])
                   & (f_c["weber"] >= s.weber_mean_dark)
                   & ((stats[cand, 2] <= s.aspect_mean_dark * stats[cand, 3])
                      | ((s.weber_band_dark > 0) & (f_c["weber"] >= s.weber_band_dark)
                         & (f_c["mean_abs_r"] >= s.plateau_band_dark * f_c["peak_abs_r"]))))
        coherent = np.abs(f_c["mean_r"]) >= s.k_coherent * f_c["sigma_c"]
        sharp_ok = f_c["sharp"] >= s.min_sharpness
        comp_ok = strong & coherent & sharp_ok
        if debug:
            self.last_debug["components"] = [
                dict(box=_box_of(stats[k]), dark=bool(is_dark[i]), strong=bool(strong[i]), coherent=bool(coherent[i]),
                     sharp=float(f_c["sharp"][i]), z_min=float(f_c["z_min"][i]), z_max=float(f_c["z_max"][i]),
                     sigma=float(f_c["sigma"][i]), mean_abs_r=float(f_c["mean_abs_r"][i]),
                     peak_abs_r=float(f_c["peak_abs_r"][i]), weber=float(f_c["weber"][i]), n=float(f_c["n"][i]))
                for i, k in enumerate(cand)]
        cand = cand[comp_ok]
        if cand.size == 0:
            return []

        # ---- one box per vessel: merge the parts (hull, superstructure, sunlit faces)
        blobs = []
        for k in cand:
            x, y, bwid, bh, _ = stats[k]
            blobs.append(_Blob(int(y), int(y + bh - 1), int(x), int(x + bwid - 1), [int(k)], dark=bool(k < n_d)))
        blobs = _merge(blobs, s.merge_gap_px, s.side_bottom, s.stack_gap,
                       near=_Nearness(lab, zw, s) if s.link_reach > 0 else None)
        lut = np.zeros(n_d + n_b, np.int64)
        for i, bl in enumerate(blobs):
            lut[bl.labels] = i + 1
        group = lut[lab]
        if s.split_step > 0:
            group, blobs = _split_by_bottom(group, blobs, s.split_step, lab=lab, tooth=s.tooth_outer,
                                            whole_px=s.split_whole_px, rejoin=s.rejoin_level)
        if debug:
            self.last_debug.update(lab=lab, group=group)
        gidx = np.arange(1, len(blobs) + 1)
        f_g = _features(gidx, group, r, z, sig, sig_c, grad, bgi)
        vv, uu = np.nonzero(group)
        gi = group[vv, uu]
        v_centre = hv_w[uu] + (vv - A)  # work rows in the crop
        # a work pixel at row v_w covers full-res rows v_w·f − ½ … (v_w + 1)·f − ½ (edges)
        y0 = np.asarray(ndimage.minimum(v_centre, gi, gidx)) * f + top - 0.5
        y1 = (np.asarray(ndimage.maximum(v_centre, gi, gidx)) + 1.0) * f + top - 0.5
        x0 = np.array([b.u0 * f - 0.5 for b in blobs])
        x1 = np.array([(b.u1 + 1) * f - 0.5 for b in blobs])
        uc = 0.5 * (x0 + x1)
        hv_c = np.interp(uc, np.arange(w), hv) if has_h else np.full(len(blobs), -np.inf)
        y_bot_px = y1 - 0.5  # centre row of the lowest pixel
        height, width = y1 - y0, x1 - x0
        reason = np.full(len(blobs), "", dtype=object)
        if has_h:
            reason[~(y_bot_px >= hv_c - s.hull_down_px)] = "above horizon"
        reason[np.array([b.d1 >= nr - 1 for b in blobs]) & (nr > 2)] = "band bottom"
        reason[~(width >= s.min_aspect * height)] = "narrow"
        reason[~(width <= s.max_aspect * np.maximum(height, f))] = "streak"
        ok = reason == ""
        if has_h and scene.px_per_m is not None and ok.any():
            vq = np.maximum(y_bot_px, hv_c + 0.5)
            ppm = np.asarray(scene.px_per_m(uc, vq), float)
            ppm = np.where(np.isfinite(ppm) & (ppm > 0), ppm, np.nan)
            with np.errstate(invalid="ignore"):
                h_lo = np.maximum(height - 2.0 * f, 0) / ppm
                h_hi = (height + 1.0 * f) / ppm
                w_lo = np.maximum(width - 2.0 * f, 0) / ppm
                good = (h_hi >= s.min_height_m) & (h_lo <= s.max_height_m) & (w_lo <= 1.3 * s.max_length_m)
            bad = ok & ~np.where(np.isfinite(ppm), good, True)
            reason[bad] = "size"
            ok &= ~bad
            if scene.range_m is not None and s.near_min_contrast > 0 and ok.any():
                # near the camera there is no haze to speak of: a vessel there stands out clearly
                # (Weber contrast of its mean |residual|); swell bands and cloud reflections do not
                rng = np.asarray(scene.range_m(uc, vq), float)
                # … unless its peak stands out by far more than any sea clutter does (a big hull
                # mostly as bright as the sea, a small boat: their darkest or brightest part is
                # clear; a wave trough or cloud reflection is faint all over)
                e_n = np.maximum(1.0, f_g["sigma"] / ref) ** s.rough_exponent
                peak_z = np.maximum(-f_g["z_min"], f_g["z_max"]) / e_n
                # … or it has both a clearly dark and a clearly bright part (a small boat's hull and
                # its sunlit cabin, Weber 0.03–0.06 as a whole; sea clutter is one or the other)
                bipolar = (s.near_bipolar_z > 0) & (np.minimum(-f_g["z_min"], f_g["z_max"]) / e_n >= s.near_bipolar_z)
                faint = (ok & (rng < s.near_range_m) & (f_g["weber"] < s.near_min_contrast) & (peak_z < s.near_peak_z)
                         & ~bipolar)
                reason[faint] = "faint near"
                ok &= ~faint
        e = np.maximum(1.0, f_g["sigma"] / ref) ** s.rough_exponent
        snr = f_g["snr"]
        reason[ok & (snr < s.snr_min * e)] = "snr"
        ok &= snr >= s.snr_min * e
        score = 1.0 - np.exp(-snr / (e * s.snr_scale))
        at_side = (x0 <= 0.0) | (x1 >= w - 1.0)
        score = np.where(at_side, 0.5 * score, score)
        reason[ok & (score < s.min_score)] = "score"
        ok &= score >= s.min_score
        if ok.sum() > 1:
            k_ = np.flatnonzero(ok)
            part = k_[_inside_another(x0[k_], y0[k_], x1[k_], y1[k_], f, mast_share=s.mast_share, mast_tall=s.mast_tall)]
            reason[part] = "inside another"
            ok[part] = False
        if debug:
            self.last_debug["candidates"] = [
                dict(box=(x0[i], y0[i], x1[i], y1[i]), reason=reason[i], score=float(score[i]),
                     depth=float(y_bot_px[i] - hv_c[i]),
                     **{k: float(v[i]) for k, v in f_g.items()}) for i in range(len(blobs))]
        return [Detection(box=(float(x0[i]), float(max(y0[i], -0.5)), float(x1[i]), float(min(y1[i], h - 0.5))),
                          score=float(score[i]), label="boat") for i in np.flatnonzero(ok)]


def _inside_another(x0, y0, x1, y1, f: float = 1.0, mast_share: float = 0.0, mast_tall: float = 1.5) -> np.ndarray:
    """Which boxes (arrays of their edges, px) lie inside another box of the set — its columns, its
    rows to ``f`` px at the top — and end ≥ 2·``f`` px above its bottom: a part of that vessel (a
    mast, a superstructure, a sunlit face that did not link), not a vessel. (A boat in front of
    a ship ends below it; a far vessel seen above a near one's deck is lost with this — its box
    bottom is the near deck, a wrong range anyway.) With ``mast_share`` > 0, also a box sticking
    up out of another's top that is at most ``mast_share`` of its width and ≥ ``mast_tall`` × as
    tall as wide, ending inside it (below its top, ≥ 2·``f`` above its bottom): a crane, mast or
    funnel standing on a pale hull, whose foot did not link (a far vessel seen over a near deck
    is as wide as tall or wider, and stays). ``f``: the detector's work-pixel size."""
    x0, y0, x1, y1 = (np.asarray(a, float) for a in (x0, y0, x1, y1))
    # [i, j]: box i within box j's columns, ending ≥ 2 f above its bottom …
    part = ((x0[:, None] >= x0[None] - 0.01) & (x1[:, None] <= x1[None] + 0.01)
            & (y1[:, None] <= y1[None] - 2.0 * f))
    # … and starting below its top (to f), or, a mast, sticking up out of it
    rows = y0[:, None] >= y0[None] - f
    if mast_share > 0:
        w = x1 - x0
        mast = (w[:, None] <= mast_share * w[None]) & ((y1 - y0) >= mast_tall * w)[:, None] & (y1[:, None] > y0[None])
        rows |= mast
    inside = part & rows
    np.fill_diagonal(inside, False)
    return inside.any(axis=1)


def _odd(n: int) -> int:
    return n if n % 2 else n - 1


def _block_sum(a: np.ndarray, bw: int) -> np.ndarray:
    """Sum of each row's consecutive blocks of ``bw`` columns: (R, nb·bw) → (R, nb)."""
    r, c = a.shape
    return a.reshape(r, c // bw, bw).sum(axis=2, dtype=np.float32)


def _running_sum(a: np.ndarray, k: int) -> np.ndarray:
    """Sum over ``k`` (odd) consecutive rows, centred, edges replicated."""
    p = k // 2
    ap = np.pad(a, ((p, p), (0, 0)), mode="edge")
    c = np.cumsum(ap, axis=0, dtype=np.float64)
    c = np.vstack([np.zeros((1, a.shape[1])), c])
    return (c[k:] - c[:-k]).astype(np.float32)


def _block_median(a: np.ndarray, bw: int) -> np.ndarray:
    """Median of each row's consecutive blocks of ``bw`` columns: (R, nb·bw) → (R, nb)."""
    r, c = a.shape
    return np.median(a.reshape(r, c // bw, bw), axis=2)


def _block_median_masked(a: np.ndarray, excl: np.ndarray, bw: int, plain: np.ndarray | None = None) -> np.ndarray:
    """Block medians (as ``_block_median``) over the pixels not in ``excl``; a block with no such
    pixel gives its plain median (callers interpolate those blocks). Only the blocks holding an
    excluded pixel are sorted."""
    r, c = a.shape
    v = a.reshape(r, c // bw, bw)
    e = excl.reshape(r, c // bw, bw)
    out = np.median(v, axis=2) if plain is None else plain.copy()
    touched = e.any(axis=2)
    if touched.any():
        vt = np.where(e[touched], np.inf, v[touched]).astype(np.float32)
        n = bw - e[touched].sum(axis=1)
        vt.sort(axis=1)
        lo = np.clip((n - 1) // 2, 0, bw - 1)
        hi = np.clip(n // 2, 0, bw - 1)
        med = 0.5 * (np.take_along_axis(vt, lo[:, None], 1)[:, 0] + np.take_along_axis(vt, hi[:, None], 1)[:, 0])
        out[touched] = np.where(n > 0, med, out[touched])
    return out


def _running_median(a: np.ndarray, k: int, axis: int, mode: str = "edge") -> np.ndarray:
    """Running median of odd length ``k`` along ``axis``, the ends padded by ``np.pad``'s ``mode``
    (edges replicated by default; "symmetric": mirrored)."""
    if k <= 1 or a.shape[axis] == 1:
        return a
    p = k // 2
    pad = [(0, 0), (0, 0)]
    pad[axis] = (p, p)
    ap = np.pad(a, pad, mode=mode)
    if k in (3, 5):  # small windows: an elementwise sorting network is much cheaper than partitioning
        n = a.shape[axis]
        v = [np.take(ap, np.arange(i, i + n), axis=axis) for i in range(k)]
        return _median3(*v) if k == 3 else _median5(*v)
    w = np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(ap, k, axis=axis))
    return np.partition(w, p, axis=-1)[..., p]


def _median3(a, b, c):
    return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))


def _median5(a, b, c, d, e):
    # median of five by a selection network
    f, g = np.minimum(a, b), np.maximum(a, b)
    h, i = np.minimum(c, d), np.maximum(c, d)
    lo = np.maximum(f, h)  # the larger of the two pair minima: not the minimum of the five
    hi = np.minimum(g, i)  # the smaller of the two pair maxima: not the maximum
    return _median3(lo, hi, e)


def _box_of(st) -> tuple[int, int, int, int]:
    x, y, bw, bh = (int(v) for v in st[:4])
    return x, y, x + bw - 1, y + bh - 1


def _gradient(a: np.ndarray) -> np.ndarray:
    """|∇a| per pixel (Sobel, normalised to grey levels per pixel)."""
    gx = cv2.Sobel(a, cv2.CV_32F, 1, 0, ksize=3) * 0.125
    gy = cv2.Sobel(a, cv2.CV_32F, 0, 1, ksize=3) * 0.125
    return np.sqrt(gx * gx + gy * gy)


def _features(index: np.ndarray, lab: np.ndarray, r, z, sig, sig_c, grad, bg) -> dict:
    """Per-label statistics of the labelled pixels (arrays in the order of ``index``).

    z_min, z_max: extreme z; mean_r: mean residual; sigma, sigma_c: mean pixel and coherent noise;
    bg: mean background;
    mean_abs_r, peak_abs_r: mean and largest |r|; weber: mean |r| / background (Weber contrast);
    snr: Σ|r| / (σ √n) (a matched filter's signal-to-noise); sharp: median of |∇I| / |r| over the
    outline pixels (≈ 1/blur for a step edge; small for a soft patch of sea); n: pixel count.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        return _features_(index, lab, r, z, sig, sig_c, grad, bg)


def _features_(index, lab, r, z, sig, sig_c, grad, bg) -> dict:
    # a label may have no pixel left in ``lab``: the dark and the bright components are labelled
    # apart and closed apart, and where they overlap the dark one wins (its statistics are then
    # empty: n = 0, NaN means, not strong)
    sel = np.zeros(max(int(lab.max()), int(np.max(index, initial=0))) + 1, bool)
    sel[index] = True
    m = sel[lab] & (lab > 0)
    vv, uu = np.nonzero(m)
    li = lab[vv, uu]
    rr = r[vv, uu]
    n = np.asarray(ndimage.sum(np.ones_like(rr), li, index))
    out = dict(
        z_min=np.asarray(ndimage.minimum(z[vv, uu], li, index)),
        z_max=np.asarray(ndimage.maximum(z[vv, uu], li, index)),
        mean_r=np.asarray(ndimage.mean(rr, li, index)),
        sigma=np.asarray(ndimage.mean(sig[vv, uu], li, index)),
        sigma_c=np.asarray(ndimage.mean(sig_c[vv, uu], li, index)),
        bg=np.asarray(ndimage.mean(bg[vv, uu], li, index)),
        n=n,
    )
    ar = np.abs(rr)
    out["mean_abs_r"] = np.asarray(ndimage.sum(ar, li, index)) / np.maximum(n, 1)
    out["peak_abs_r"] = np.asarray(ndimage.maximum(ar, li, index))
    out["weber"] = out["mean_abs_r"] / np.maximum(out["bg"], 1.0)  # the background floored at 1 grey level
    out["snr"] = out["mean_abs_r"] * np.sqrt(np.maximum(n, 1)) / out["sigma"]
    inner = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    bnd = m & ~inner
    ratio = grad[bnd] / np.maximum(np.abs(r[bnd]), 1e-3)
    out["sharp"] = np.asarray(ndimage.median(ratio, lab[bnd], index))
    return out


def _inner_end_sharpness(index: np.ndarray, lab: np.ndarray, r: np.ndarray, a: np.ndarray, at_left: bool) -> np.ndarray:
    """Per label of ``index``: the median over its rows of |∂a/∂u| / |r| (Sobel, grey levels per
    px, over the residual) at the row's innermost pixel — its largest column for an object at the
    frame's left side (``at_left``), its smallest at the right. About 1/blur for a hull's end, a
    vertical step; small where a dark band or a brightness gradient fades along the row."""
    gx = np.abs(cv2.Sobel(a, cv2.CV_32F, 1, 0, ksize=3)) * 0.125
    m = np.isin(lab, index)
    rows, cols = np.nonzero(m)
    lb = lab[rows, cols]
    key = lb.astype(np.int64) * (lab.shape[0] + 1) + rows
    order = np.lexsort((cols if at_left else -cols, key))
    last = np.r_[key[order][1:] != key[order][:-1], True]
    sel = order[last]
    ratio = gx[rows[sel], cols[sel]] / np.maximum(np.abs(r[rows[sel], cols[sel]]), 1e-3)
    with np.errstate(invalid="ignore"):
        return np.asarray(ndimage.median(ratio, lb[sel], index), float)


def _components(low: np.ndarray, seeds: np.ndarray, contrast: np.ndarray, alpha: float, radius: int = 0,
                alpha_global: float = 0.0):
    """Hysteresis components of ``low`` (after a 3×3 closing) trimmed to the pixels whose
    ``contrast`` is at least ``alpha`` × their component's peak (``radius`` > 0: × the peak within
    ``radius`` px, and at least ``alpha_global`` × the component's peak), relabelled.

    A faint appendix of a strong object (a swell trough touching a hull) then falls away and a
    box follows the object's half-contrast outline rather than the noise level. Returns
    (n_labels, labels, stats, labels holding a ``seeds`` pixel).
    """
    ker = np.ones((3, 3), np.uint8)
    n, lab = cv2.connectedComponents(cv2.morphologyEx(low.astype(np.uint8), cv2.MORPH_CLOSE, ker), connectivity=8)
    if n > 1:
        # only seeded components matter; their peak contrast sets each one's own threshold
        sel = np.zeros(n, bool)
        sel[lab[seeds & (lab > 0)]] = True
        sel[0] = False
        m = sel[lab]
        if alpha > 0 and m.any():
            c = np.where(m, contrast, 0.0).astype(np.float32)
            pk = np.zeros(n, np.float32)
            np.maximum.at(pk, lab[m], c[m])
            if radius > 0:
                # the peak near each pixel, not only the component's: a very dark hull must not trim
                # away the fainter hull of a vessel touching it (or its own low-contrast bow); a
                # looser share of the component's peak still drops the faint halo around a hull
                peak = cv2.dilate(c, np.ones((2 * radius + 1, 2 * radius + 1), np.uint8))
                low = m & (c >= alpha * peak) & (c >= alpha_global * pk[lab])
            else:
                low = m & (c >= alpha * pk[lab])
        else:
            low = m
        low = cv2.morphologyEx(low.astype(np.uint8), cv2.MORPH_CLOSE, ker)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(low.astype(np.uint8), connectivity=8)
    seeded = np.unique(lab[seeds & (lab > 0)])
    return n, lab, stats, seeded


def _interp_masked(M: np.ndarray, masked: np.ndarray) -> np.ndarray:
    """``M`` with the masked entries of each row replaced by linear interpolation along the row."""
    out = M.copy()
    x = np.arange(M.shape[1])
    for i in np.flatnonzero(masked.any(axis=1)):
        ok = ~masked[i]
        if ok.sum() >= 2:
            out[i, ~ok] = np.interp(x[~ok], x[ok], M[i, ok])
    return out


def _bottom_steps(bottom: np.ndarray, thr: float, span: int = 3, flat: int = 4) -> list[int]:
    """Columns where a bottom outline (rows per column) steps by more than ``thr`` rows: between
    neighbouring columns, or over up to ``span`` columns when the outline lies within one row for
    ``flat`` columns before the step and after it (``flat`` + 1 columns each, the step's ends
    included) — the waterlines of two vessels, blurred over a few columns, not a slanted hull,
    whose outline changes as much everywhere. A cut lies after the steepest column of its step
    (one cut per step: the spans find a step several times, and neighbouring columns' jumps are
    one step). The outline's level (median of 3 columns) must differ by more than ``thr`` across the
    cut, next to it or 3 columns further out on both sides: a notch is not a step."""
    n = bottom.size
    jump = np.abs(np.diff(bottom))  # jump[c]: between columns c and c + 1, a cut at c + 1
    found = set(int(c) for c in np.flatnonzero(jump > thr))
    for k in range(2, span + 1):
        for c in np.flatnonzero(np.abs(bottom[k:] - bottom[:-k]) > thr):
            lo, hi = c - flat, c + k + flat
            if lo < 0 or hi >= n:
                continue
            if np.ptp(bottom[lo:c + 1]) <= 1 and np.ptp(bottom[c + k:hi + 1]) <= 1:
                found.add(int(c + np.argmax(jump[c:c + k])))
    out: list[int] = []
    for c in sorted(found):
        if out and c - out[-1] <= span:
            if jump[c] > jump[out[-1]]:
                out[-1] = c
        else:
            out.append(c)
    # a notch (one column of a hull's bottom row missing where two of its parts meet) is no step:
    # the level, over 3 columns next to the cut or 3 columns further out, must change
    return [c + 1 for c in out if max(_level_change(bottom, c + 1), _level_change(bottom, c + 1, 3)) > thr]


def _level(bottom: np.ndarray, a: int, b: int) -> float:
    """The level of a bottom outline over columns a … b − 1: their median row (the range clipped
    to the outline, never empty)."""
    a = min(max(a, 0), bottom.size - 1)
    return float(np.median(bottom[a:max(min(b, bottom.size), a + 1)]))


def _level_change(bottom: np.ndarray, cut: int, out: int = 0) -> float:
    """|level after − level before| of a bottom outline at a cut before column ``cut``: the levels
    of 3 columns, ``out`` columns away from the cut on either side."""
    return abs(_level(bottom, cut + out, cut + out + 3) - _level(bottom, cut - out - 3, cut - out))


def _split_by_bottom(group: np.ndarray, blobs: list[_Blob], step: float, min_part: float = 0.25,
                     lab: np.ndarray | None = None, tooth: float = 0.0, whole_px: int = 0, rejoin: float = 0.0):
    """Split merged blobs where their bottom outline jumps: two vessels overlapping in the image
    (a far one behind a near one) have waterlines on different rows, while one hull's bottom edge
    is continuous. A jump of more than max(2, ``step`` × blob height) rows (``_bottom_steps``: from
    one column to the next, or over up to 3 columns between level stretches), with at least
    max(4, ``min_part`` × width of the piece it cuts) columns on either side (the biggest jump
    first: a small near boat in front of a long ship is a narrow share of the whole group, not of
    its piece; a jump that does not fit is tried again once other cuts have narrowed its piece),
    cuts a blob at least 12 columns wide there (narrower pieces are more often a superstructure
    standing on a low-contrast hull). With ``whole_px`` > 0 and ``lab``, a jump at a column no
    part crosses (``_whole_parts_cut``: two vessels whose parts only touch), the outline's level
    next to it changing by more than the threshold (not a blurred step), cuts at any piece width
    ≥ ``whole_px`` columns (a superstructure lies within its hull's columns; a narrow piece cut
    through a part is more often one ship's fragment). With ``tooth`` > 0, a stretch between two
    jumps lying lower than the outline on both sides (``_teeth``: a boat in front of a ship) is
    cut out at any width, its rows above the ship's bottom row going to the ship's piece on its
    left. ``lab``: the parts' component labels; ``_pieces_of_parts`` then joins a piece on
    another's waterline to it and keeps a part cut by a piece's edge whole. With ``rejoin`` > 0,
    neighbouring pieces whose waterlines lie within max(1, ``rejoin`` × the group's height) rows
    are joined again (``_rejoin_level``): the step between them was a notch of one hull's outline."""
    out = []
    teeth: dict[int, list] = {}   # group → [(a tooth's first column, the ship's bottom row beside it)]
    level = {}   # group → (its bottom outline, the step threshold)
    for gi, b in enumerate(blobs, start=1):
        sub = group[b.d0:b.d1 + 1, b.u0:b.u1 + 1] == gi
        has = sub.any(axis=0)
        if sub.shape[1] < 12 or has.sum() < 8:
            out.append((gi, b.u0, b.u1))
            continue
        bottom = np.where(has, sub.shape[0] - 1 - np.argmax(sub[::-1], axis=0), -1).astype(float)
        cols = np.flatnonzero(has)
        bottom = np.interp(np.arange(sub.shape[1]), cols, bottom[cols])
        thr = max(2.0, step * sub.shape[0])
        level[gi] = (bottom, thr)
        cuts = _bottom_steps(bottom, thr)
        size = {c: _level_change(bottom, c) for c in cuts}
        edges = [0, sub.shape[1]]
        whole = (_whole_parts_cut(lab[b.d0:b.d1 + 1, b.u0:b.u1 + 1], sub) if whole_px > 0 and lab is not None
                 and cuts else None)
        todo = sorted(cuts, key=lambda c: (size[c], c), reverse=True)
        while todo:   # again after each pass: a cut may fit once another has narrowed its piece
            left = []
            for c in todo:
                k = int(np.searchsorted(edges, c))
                a, z = edges[k - 1], edges[k]
                wmin = max(4, int(np.ceil(min_part * (z - a))))
                if whole is not None and size[c] > thr and whole(c):
                    wmin = min(wmin, whole_px)
                if c - a >= wmin and z - c >= wmin:
                    edges.insert(k, c)
                else:
                    left.append(c)
            if len(left) == len(todo):
                break
            todo = left
        if tooth > 0:
            for c1, c2, ship in _teeth(bottom, cuts, thr, tooth):
                for c in (c1, c2):
                    if c not in edges:
                        edges.insert(int(np.searchsorted(edges, c)), c)
                teeth.setdefault(gi, []).append((b.u0 + c1, b.d0 + ship))
        for a, z in zip(edges[:-1], edges[1:]):
            out.append((gi, b.u0 + a, b.u0 + z - 1))
    if len(out) == len(blobs):
        return group, blobs
    # each group's pixels to its pieces by column, then whole parts moved (``_pieces_of_parts``)
    pieces_of: dict[int, list] = {}
    for g, ua, ub in out:
        pieces_of.setdefault(g, []).append((ua, ub))
    piece_of = np.zeros_like(group)
    piece_group = []
    for gi in range(1, len(blobs) + 1):
        pieces = pieces_of.get(gi, [])
        b = blobs[gi - 1]
        win = (slice(b.d0, b.d1 + 1), slice(b.u0, b.u1 + 1))
        sub = group[win] == gi
        cols = np.arange(b.u0, b.u1 + 1)[None, :]
        pid = np.zeros(sub.shape, np.int64)
        for j, (ua, ub) in enumerate(pieces):
            pid[sub & (cols >= ua) & (cols <= ub)] = j
        rows = np.arange(b.d0, b.d1 + 1)[:, None]
        first = [ua for ua, _ in pieces]
        for ua, ship in teeth.get(gi, []):
            # the boat's columns above the ship's waterline are the ship's hull behind it
            # (a tooth has ≥ 4 columns of the ship on its left: its piece is not the first)
            j = first.index(ua)
            pid[sub & (pid == j) & (rows < ship)] = j - 1
        if len(pieces) > 1 and lab is not None:
            bottom, thr = level[gi]
            lv = np.array([np.median(bottom[ua - b.u0:ub - b.u0 + 1]) for ua, ub in pieces])
            _, part = np.unique(lab[win][sub], return_inverse=True)
            pid[sub] = _pieces_of_parts(pid[sub], part, lv, thr)
        if len(pieces) > 1 and rejoin > 0:
            pid[sub] = _rejoin_level(pid, sub, max(1.0, rejoin * sub.shape[0]))[sub]
        piece_of[win][sub] = (len(piece_group) + 1 + pid)[sub]
        piece_group += [gi] * len(pieces)
    used = np.unique(piece_of[piece_of > 0])   # (a piece may have lost all its pixels)
    remap = np.zeros(len(piece_group) + 1, np.int64)
    remap[used] = np.arange(1, used.size + 1)
    new = remap[piece_of]
    nblobs = []
    for j, sl in zip(used, ndimage.find_objects(new)):
        b = blobs[piece_group[j - 1] - 1]
        nblobs.append(_Blob(sl[0].start, sl[0].stop - 1, sl[1].start, sl[1].stop - 1, list(b.labels), b.dark))
    return new, nblobs


def _rejoin_level(pid: np.ndarray, sub: np.ndarray, tol: float) -> np.ndarray:
    """A group's window: each pixel's piece ``pid`` (where ``sub``) after neighbouring pieces (by
    their first column) whose waterlines — the median over a piece's columns of its lowest row
    there, rows — lie within ``tol`` rows of each other are joined, the closest pair first.

    Two vessels that the split parts lie at different ranges, so their waterlines lie on different
    rows; two pieces on one row are one hull whose outline stepped up and back down (seen: a far
    cargo ship's bridge two columns clear of its hull, its sunlit face reaching down only part of
    the way — a notch 4 columns wide, cut at its edge —, or a ferry's dark bow face beside its white
    house; the second box on the vessel was a false detection: fullhd seed 26, thesis-sd seeds 19
    and 26). The tolerance is the side-by-side link's (one waterline, step 6)."""
    pid = pid.copy()
    while True:
        ids = np.unique(pid[sub])
        if ids.size < 2:
            return pid
        first, lv = [], []
        for j in ids:
            m = sub & (pid == j)
            has = m.any(axis=0)
            low = m.shape[0] - 1 - np.argmax(m[::-1], axis=0)
            first.append(int(np.argmax(has)))
            lv.append(float(np.median(low[has])))
        order = np.argsort(first, kind="stable")
        d = np.abs(np.diff(np.asarray(lv)[order]))
        k = int(np.argmin(d))
        if d[k] > tol:
            return pid
        pid[sub & (pid == ids[order[k + 1]])] = ids[order[k]]


def _whole_parts_cut(lab: np.ndarray, sub: np.ndarray):
    """For a group's window (its parts' labels ``lab``, its pixels ``sub``): a test whether a cut
    before column c leaves every part whole on one side (no part has columns on both sides)."""
    part = lab[sub]
    col = np.nonzero(sub)[1]
    _, inv = np.unique(part, return_inverse=True)
    first = np.full(inv.max() + 1, sub.shape[1])
    last = np.full(inv.max() + 1, -1)
    np.minimum.at(first, inv, col)
    np.maximum.at(last, inv, col)
    return lambda c: bool(np.all((last < c) | (first >= c)))


def _teeth(bottom: np.ndarray, cuts: list[int], thr: float, outer: float, side: int = 4) -> list[tuple]:
    """(first column, column after it, the sides' level — the higher of their two rows) of each
    *tooth* of a bottom outline (rows per column): a stretch ≥ 4 columns wide between two
    neighbouring ``cuts`` (its steps) whose median bottom row lies more than ``thr`` rows below
    the outline's level on both sides (medians of ``side`` columns next to the cuts), those two
    levels within ``thr`` of each other, and each side ≥ max(4, ``outer`` × the stretch's width)
    columns long. That is a boat in front of a ship, its waterline nearer the camera (lower)
    than the ship's on both of its ends, which continue on one row: two vessels at any width (seen:
    fullhd seed 17, a 17 px fishing boat at 1.05 km in front of a 100 px ferry at 1.65 km, narrower
    than the split's minimum share). A hull whose ends rise (bow, stern) has short sides and is
    not cut."""
    n = bottom.size
    out: list[tuple] = []
    cuts = sorted(cuts)
    for c1, c2 in zip(cuts[:-1], cuts[1:]):
        if c2 - c1 < 4 or min(c1, n - c2) < max(4, outer * (c2 - c1)):
            continue
        inner, before, after = _level(bottom, c1, c2), _level(bottom, c1 - side, c1), _level(bottom, c2, c2 + side)
        if inner - before > thr and inner - after > thr and abs(before - after) <= thr:
            out.append((c1, c2, int(min(before, after))))
    return out


def _pieces_of_parts(piece: np.ndarray, part: np.ndarray, level: np.ndarray, thr: float) -> np.ndarray:
    """Pixels of one group (flat), their piece by column (0…P−1) and their part (component, 0…):
    each pixel's piece after two moves.

    1. A piece that is no part's main piece (the one holding the largest share of it), lying on
       the waterline (``level``, its median bottom row, within ``thr``) of the piece where its
       pixels' parts mainly lie, joins that piece: a long ship's end beyond a boat in front of it
       is the ship's.
    2. A part with more than half its pixels in one piece goes there whole, out of every other
       piece that keeps a part of its own: the ship's hull above the boat is the ship's (seen:
       the boat's piece carried it and missed its IoU). When boat and ship are one part, the
       columns decide. (Not mended: when the boat's hull is one part with the ship's and its
       cabin is a part of its own, the hull goes to the ship — the boat's piece keeps its cabin
       alone and the ship's box reaches down to the boat's waterline. Keeping a piece's largest
       part in it mends that case but not fullhd seed 3's near ferry, whose pieces are then
       fragments again: 16 sets pooled recall 87.5 → 87.2 %, false detections 2.7 → 3.2 %.)
    """
    n = len(level)
    if n < 2 or piece.size == 0:
        return piece

    def shares(piece):
        cnt = np.zeros((int(part.max()) + 1, n), np.int64)
        np.add.at(cnt, (part, piece), 1)
        return cnt, np.argmax(cnt, axis=1)

    _, main = shares(piece)
    for p in np.flatnonzero(np.bincount(main, minlength=n) == 0):
        here = piece == p
        if here.any():
            q = int(np.argmax(np.bincount(main[part[here]], minlength=n)))
            if abs(level[q] - level[p]) <= thr:
                piece = np.where(here, q, piece)
    cnt, main = shares(piece)
    most = cnt.max(axis=1) > 0.5 * cnt.sum(axis=1)
    own = np.bincount(main[most], minlength=n) > 0
    move = own[piece] & most[part] & (main[part] != piece)
    return np.where(move, main[part], piece)


def _merge(blobs: list[_Blob], gap: float, side_bottom: float = np.inf, stack_gap: float = 0.0,
           near: "_Nearness | None" = None) -> list[_Blob]:
    """Single-linkage merge of blob parts. First pair by pair on the parts' own boxes (so that a
    merged box does not swallow a vessel behind it): boxes that overlap, parts stacked vertically
    (superstructure on hull: columns overlapping by half the narrower, vertical gap ≤
    max(1, ``stack_gap`` × taller): not across a strip of sea, where a far vessel over a near one's
    deck lies), side by side (``_side_by_side``), or touching corner to corner. Then a
    group standing on another's top within its columns joins it (a superstructure over a hull
    too faint to show). Last, groups side by side on one waterline by the groups' boxes (only
    that rule: its equal bottoms keep a vessel behind out). With ``near``, the links by
    overlapping, stacked, touching or standing boxes also need the parts themselves to be near
    (``_Nearness``): a box is not an outline."""
    n = len(blobs)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n > 1:
        d0 = np.array([b.d0 for b in blobs]); d1 = np.array([b.d1 for b in blobs])
        u0 = np.array([b.u0 for b in blobs]); u1 = np.array([b.u1 for b in blobs])
        hh, ww = d1 - d0 + 1, u1 - u0 + 1
        ov_u = np.minimum(u1[:, None], u1[None]) - np.maximum(u0[:, None], u0[None]) + 1
        ov_d = np.minimum(d1[:, None], d1[None]) - np.maximum(d0[:, None], d0[None]) + 1
        crossing = (ov_u > 0) & (ov_d > 0)
        stacked = (ov_u >= 0.5 * np.minimum(ww[:, None], ww[None])) & (
            -ov_d <= np.maximum(1.0, stack_gap * np.maximum(hh[:, None], hh[None])))
        side = _side_by_side(blobs, gap, side_bottom)
        touching = (-ov_u <= 1) & (-ov_d <= 1)  # corner to corner
        boxed = np.triu(crossing | stacked | touching, 1)
        if near is not None and boxed.any():
            # the rolled hull of a far vessel over a near one's deck has its box touching the near
            # box while sea lies between them in every column (fullhd seed 35)
            boxed[boxed] = [near(blobs[i], blobs[j]) for i, j in zip(*np.nonzero(boxed))]
        link = boxed | np.triu(side, 1)
        for i, j in zip(*np.nonzero(link)):
            ri, rj = find(int(i)), find(int(j))
            if ri != rj:
                parent[rj] = ri
    # second pass: a part standing on a group (its columns inside the group's, touching its top) is
    # that group's superstructure, even when the hull below it has too little contrast to show
    for _ in range(2):
        roots = [find(i) for i in range(n)]
        gb = dict(zip(dict.fromkeys(roots), _grouped(blobs, roots)))   # root → its group (box, labels)
        changed = False
        for ra, A in gb.items():
            for rb, B in gb.items():
                if ra == rb or find(ra) == find(rb):
                    continue
                if (B.u0 >= A.u0 and B.u1 <= A.u1 and B.d1 < A.d0 and A.d0 - B.d1 - 1 <= 1 and B.u1 - B.u0 < A.u1 - A.u0
                        and (near is None or near(A, B))):
                    parent[find(rb)] = find(ra)
                    changed = True
        if not changed:
            break
    out = _grouped(blobs, [find(i) for i in range(n)])
    # third pass: groups side by side on one waterline, by the groups' boxes — a hull whose parts
    # link only through a group (a faint far hull beside its own bridge and a sunlit face: the
    # face's bottom is not the hull's, the bridge's and the face's together is)
    for _ in range(3):
        if len(out) < 2:
            break
        link = np.triu(_side_by_side(out, gap, side_bottom), 1)
        if not link.any():
            break
        parent = list(range(len(out)))
        for i, j in zip(*np.nonzero(link)):
            ri, rj = find(int(i)), find(int(j))
            if ri != rj:
                parent[rj] = ri
        out = _grouped(out, [find(i) for i in range(len(out))])
    return out


@dataclass(frozen=True)
class _Nearness:
    """Whether two blobs (sets of labels in ``lab``, work px) are near enough to be one vessel's
    parts (``ClassicalSettings`` ``s``): a pixel of one within ``link_reach`` px (Chebyshev) of a
    pixel of the other — or, apart, what lies within ``gap_reach`` px of both (neither's pixels) is
    mostly not sea: ≥ ``gap_share`` of it with |``zw``| ≥ ``gap_z``, the wide-window residual, in
    which a pale superstructure that the local background absorbed still stands out. A blob with no
    pixel left in ``lab`` (a light wholly inside a dark hull's closing) is near."""
    lab: np.ndarray
    zw: np.ndarray
    s: ClassicalSettings

    def __call__(self, a: _Blob, b: _Blob) -> bool:
        lab, reach, gap = self.lab, self.s.link_reach, self.s.gap_reach
        # a pixel within gap_reach of both lies in the boxes' intersection grown by gap_reach;
        # the pixels it is near, in that grown by as much again
        g = 2 * max(reach, gap)
        r0, r1 = max(max(a.d0, b.d0) - g, 0), min(min(a.d1, b.d1) + g, lab.shape[0] - 1)
        c0, c1 = max(max(a.u0, b.u0) - g, 0), min(min(a.u1, b.u1) + g, lab.shape[1] - 1)
        if r0 > r1 or c0 > c1:
            return False
        win = lab[r0:r1 + 1, c0:c1 + 1]
        ma, mb = np.isin(win, a.labels), np.isin(win, b.labels)
        if not ma.any() or not mb.any():
            return not (np.isin(lab[a.d0:a.d1 + 1, a.u0:a.u1 + 1], a.labels).any()
                        and np.isin(lab[b.d0:b.d1 + 1, b.u0:b.u1 + 1], b.labels).any())
        grow = lambda m, k: cv2.dilate(m.astype(np.uint8), np.ones((2 * k + 1, 2 * k + 1), np.uint8)).astype(bool)
        if (grow(ma, reach) & mb).any():
            return True
        zone = grow(ma, gap) & grow(mb, gap) & ~ma & ~mb
        return bool(zone.any() and np.mean(np.abs(self.zw[r0:r1 + 1, c0:c1 + 1][zone]) >= self.s.gap_z) >= self.s.gap_share)


def _side_by_side(blobs: list[_Blob], gap: float, side_bottom: float) -> np.ndarray:
    """(n, n) which boxes lie side by side on one waterline: rows overlapping by half the lower,
    at most ``gap`` columns apart, bottoms within max(1, ``side_bottom`` × the taller) rows (two
    vessels next to each other in the image are at different ranges)."""
    d0 = np.array([b.d0 for b in blobs]); d1 = np.array([b.d1 for b in blobs])
    u0 = np.array([b.u0 for b in blobs]); u1 = np.array([b.u1 for b in blobs])
    hh = d1 - d0 + 1
    ov_u = np.minimum(u1[:, None], u1[None]) - np.maximum(u0[:, None], u0[None]) + 1
    ov_d = np.minimum(d1[:, None], d1[None]) - np.maximum(d0[:, None], d0[None]) + 1
    return (ov_d >= 0.5 * np.minimum(hh[:, None], hh[None])) & (-ov_u <= gap) & (
        np.abs(d1[:, None] - d1[None]) <= np.maximum(1.0, side_bottom * np.maximum(hh[:, None], hh[None])))


def _grouped(blobs: list[_Blob], root: list[int]) -> list[_Blob]:
    """One blob per root (its parts' bounding box and labels), in order of first appearance."""
    groups: dict[int, _Blob] = {}
    for b, r in zip(blobs, root):
        g = groups.get(r)
        if g is None:
            groups[r] = _Blob(b.d0, b.d1, b.u0, b.u1, list(b.labels), b.dark)
        else:
            g.d0, g.d1, g.u0, g.u1 = min(g.d0, b.d0), max(g.d1, b.d1), min(g.u0, b.u0), max(g.u1, b.u1)
            g.labels.extend(b.labels)
            g.dark = g.dark or b.dark
    return list(groups.values())


# ------------------------------------------------------------------------------- evaluation

def box_iou(a, b) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def match_truth(boxes, targets, *, iou_min: float = 0.3, max_range_m: float = 5000.0,
                min_box_px: float = 0.0, min_transmittance: float = 0.0, min_contrast_snr: float = 0.0) -> dict:
    """Score one frame's detection boxes against its truth targets (truth.json ``targets``).

    A detection and a target *match* when IoU ≥ ``iou_min``, or when the target's waterline point
    (u, v) (the middle of its box's bottom when (u, v) is null, hull-down) lies inside the detection
    box grown by 1 px, the boxes overlap and the detection box is
    at most 3 px + 3× the target's box in width and height (tiny far boxes, where one pixel changes
    the IoU a lot). Pairs are assigned one-to-one, best IoU first, over every target
    that has a box (also far or occluded ones). The *evaluated* targets are those with
    ``visible`` true, a box, ``range_m`` < ``max_range_m``, box height and width ≥ ``min_box_px``
    and ``transmittance`` ≥ ``min_transmittance`` and ``contrast_snr`` (the simulator's detectability
    d′; a target without one counts as seen) ≥ ``min_contrast_snr``. A detection matched to a target outside the
    evaluated set is neutral; an unmatched detection is a false positive (so a second detection of
    one vessel counts as an FP).

    Returns dict(n_eval, tp, fp, n_det, neutral, missed=[target indices], fp_boxes=[...]).
    """
    boxes = [tuple(map(float, b)) for b in boxes]
    cands = [j for j, t in enumerate(targets) if t.get("box") is not None]
    pairs = []
    for i, b in enumerate(boxes):
        for j in cands:
            t = targets[j]
            iou = box_iou(b, t["box"])
            ok = iou >= iou_min
            if not ok and iou > 0:
                tb = t["box"]
                pu, pv = ((t["u"], t["v"]) if t.get("u") is not None and t.get("v") is not None
                          else (0.5 * (tb[0] + tb[2]), tb[3]))
                ok = (b[0] - 1 <= pu <= b[2] + 1 and b[1] - 1 <= pv <= b[3] + 1
                      and b[2] - b[0] <= 3 * (tb[2] - tb[0]) + 3 and b[3] - b[1] <= 3 * (tb[3] - tb[1]) + 3)
            if ok:
                pairs.append((iou, i, j))
    pairs.sort(reverse=True)
    det_to, tgt_to = {}, {}
    for iou, i, j in pairs:
        if i in det_to or j in tgt_to:
            continue
        det_to[i], tgt_to[j] = j, i

    def evaluated(t):
        b = t.get("box")
        if not t.get("visible") or b is None or not (t.get("range_m") or np.inf) < max_range_m:
            return False
        if min(b[2] - b[0], b[3] - b[1]) < min_box_px:
            return False
        if min_contrast_snr > 0 and (t.get("contrast_snr") if t.get("contrast_snr") is not None else np.inf) < min_contrast_snr:
            return False
        return (t.get("transmittance") if t.get("transmittance") is not None else 1.0) >= min_transmittance

    ev = [j for j, t in enumerate(targets) if evaluated(t)]
    tp = sum(1 for j in ev if j in tgt_to)
    neutral = sum(1 for i, j in det_to.items() if j not in ev)
    fp_idx = [i for i in range(len(boxes)) if i not in det_to]
    return dict(n_eval=len(ev), tp=tp, fp=len(fp_idx), n_det=len(boxes), neutral=neutral,
                missed=[j for j in ev if j not in tgt_to], fp_boxes=[boxes[i] for i in fp_idx],
                matches={j: boxes[i] for j, i in tgt_to.items()})
