"""Render the frames of a scenario, with their per-frame truth, in memory.

``FrameRenderer(scn).render(i)`` gives one frame's 8-bit image (BGR, as OpenCV writes it) and what
is true in it: the horizon row of every column (``geometry.horizon_v_at_u``, Newton-exact), each
vessel's drawn box, whether its waterline point is hidden by a nearer vessel, and whether the
horizon can be seen at all (Weber contrast between the sea just below it and the sky just above it
above 2 %, the Koschmieder threshold — not in dense fog or in the fog bank of
``SimOptions.no_horizon_frames``). The truth pixels of the waterline points come from the geometry
core in one batch (``truth_pixels``), and are checked against the renderer's own projection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from seaeye_calib.geometry import horizon_v_at_u, lens, range_bearing_to_pixel
from seaeye_calib.sim.render import Renderer, VesselDraw
from seaeye_calib.sim.scenario import S_FRAME_NOISE, S_RENDER, FrameState, Scenario, rng_for
from seaeye_calib.sim.scene import VesselView

CONTRAST_THRESHOLD = 0.02


@dataclass
class RenderedFrame:
    index: int
    state: FrameState
    image_bgr: np.ndarray  # (H, W, 3) uint8
    horizon_v: np.ndarray  # (W,) true horizon row per column (NaN where not there)
    horizon_visible: bool
    horizon_contrast: float
    views: list[VesselView]
    draws: list[VesselDraw]
    occluded: list[bool]
    image_linear: np.ndarray | None = None  # (H, W, 3) float32 linear RGB before the camera, on request
    contrast_snr: list[float | None] | None = None  # per vessel: ``detectability`` (None: nothing drawn)
    unhidden_share: list[float | None] | None = None  # per vessel: share of its silhouette no nearer vessel hides


def pixel_rays(cam) -> np.ndarray:
    """Unit camera-frame ray of every pixel (H, W, 3), through the true lens."""
    w, h = cam.imagersize
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    q = np.stack([uu, vv], axis=-1)
    v = np.asarray(jax.jit(lambda q_: lens.unproject(q_, cam.lensmodel, cam.intrinsics))(q))
    if not np.all(np.isfinite(v)):
        raise ValueError("the simulated lens has no valid ray for some pixels (distortion folds inside the image)")
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class FrameRenderer:
    """Renders the frames of one scenario (state shared between frames).

    ``rays`` (from ``pixel_rays``) may be handed in, e.g. to a worker process, which then needs no JAX
    as long as ``render`` is given each frame's horizon rows.
    """

    def __init__(self, scn: Scenario, rays: np.ndarray | None = None):
        self.scn = scn
        cam = scn.camera
        self.w, self.h = cam.imagersize
        self.rays = pixel_rays(cam) if rays is None else rays
        corners = self.rays[[0, 0, -1, -1], [0, -1, 0, -1]]
        r_corner = float(np.max(np.hypot(corners[:, 0] / corners[:, 2], corners[:, 1] / corners[:, 2])))
        scn.clip_r = 1.1 * r_corner
        p = scn.preset
        self.renderer = Renderer(v_cam=self.rays, intrinsics=scn.intrinsics, imagersize=(self.w, self.h),
                                 height_m=scn.height_m, r_eff_m=scn.r_eff_m, weather=scn.weather,
                                 rng=rng_for(scn.options.seed, S_RENDER), blur_sigma_px=p.blur_sigma_px)
        self._horizon = None

    def horizon_rows(self, fr: FrameState) -> np.ndarray:
        """True horizon row of every image column in frame ``fr`` (geometry core, Newton-exact)."""
        if self._horizon is None:
            cam = self.scn.camera
            u_all = jnp.arange(self.w, dtype=float)
            self._horizon = jax.jit(lambda pr, rr: horizon_v_at_u(cam, u_all, pr, rr))
        # jnp scalars: the jitted function is traced once (NumPy scalars would retrace each call)
        return np.asarray(self._horizon(jnp.asarray(np.radians(fr.pitch_deg)), jnp.asarray(np.radians(fr.roll_deg))),
                          float)

    def render(self, i: int, *, vessels: bool = True, keep_linear: bool = False,
               horizon_v: np.ndarray | None = None) -> RenderedFrame:
        """Frame ``i``. ``vessels=False`` renders the same frame without any vessel (same sky, sea and
        sensor noise: the background a vessel is drawn over); ``keep_linear`` also returns the linear
        radiance image before optics and sensor; ``horizon_v`` the frame's ``horizon_rows`` if known."""
        scn, r, p = self.scn, self.renderer, self.scn.preset
        fr = scn.frame(i)
        views = scn.views(fr, faces=vessels)
        hv = self.horizon_rows(fr) if horizon_v is None else horizon_v
        img, a_sea = r.background(fr)
        contrast = self._contrast(img, hv)
        dprime = vessels and scn.options.detectability
        bg = img.copy() if dprime else None
        draws = (r.draw_vessels(img, a_sea, fr, views, hv, keep_delta=dprime) if vessels
                 else [VesselDraw(None, None, (0, 0))] * len(views))
        occluded, unhidden = _occlusion(views, draws)
        lin = img.copy() if keep_linear else None
        sensor = dict(read_noise=p.read_noise, shot_noise=p.shot_noise, vignetting=p.vignetting, gamma=p.gamma)
        out = r.camera(img, rng_for(scn.options.seed, S_FRAME_NOISE, i), noise=scn.options.sensor_noise, **sensor)
        snr = None
        if dprime:
            # the frame without vessels with the very same sensor noise, and without noise; each
            # vessel's own signature: the frame with it less the frame without it, noise-free
            bg_out = r.camera(bg, rng_for(scn.options.seed, S_FRAME_NOISE, i), noise=scn.options.sensor_noise, **sensor)
            bg_clean = _grey(r.camera_clean(bg, vignetting=p.vignetting, gamma=p.gamma))
            sigs = [None if d.delta is None else _signature(r, img, d, p) for d in draws]
            snr = detectability(sigs, bg_clean, _grey(bg_out), hv)
        inside = np.isfinite(hv) & (hv >= -0.5) & (hv <= self.h - 0.5)
        visible = bool(np.any(inside)) and contrast > CONTRAST_THRESHOLD
        return RenderedFrame(i, fr, out, hv, visible, contrast, views, draws, occluded, lin, snr, unhidden)

    def _contrast(self, img, hv) -> float:
        """Median Weber contrast (luminance) between rows v_h + 2 and v_h − 2 across the image."""
        cols = np.linspace(0.05 * self.w, 0.95 * self.w, 15).astype(int)
        c = []
        for u in cols:
            v = hv[u]
            if not np.isfinite(v) or v < 3 or v > self.h - 4:
                continue
            y = img[[int(round(v - 2.5)), int(round(v + 2.5))], u] @ np.array([0.2126, 0.7152, 0.0722], np.float32)
            c.append(abs(float(y[1] - y[0])) / max(float(y[0]), 1e-6))
        return float(np.median(c)) if c else 0.0


def _grey(bgr: np.ndarray) -> np.ndarray:
    """Grey levels (float32) of a BGR image, as the detectors see them (OpenCV's BGR2GRAY, BT.601)."""
    return cv2.cvtColor(np.ascontiguousarray(bgr, dtype=np.float32), cv2.COLOR_BGR2GRAY)


def _signature(r: Renderer, img: np.ndarray, d: VesselDraw, p) -> tuple[np.ndarray, int, int]:
    """(grey-level change, row, column of its top-left pixel): what the noise-free 8-bit frame would
    lose without the vessel of ``d`` — the final linear frame ``img`` with and without its ``delta``,
    each through the optics and response, over its region grown by the blur's reach."""
    h, w = img.shape[:2]
    pad = int(math.ceil(4.0 * r.blur)) + 1
    (u0, v0), (dh, dw) = d.origin, d.delta.shape[:2]
    a0, b0, a1, b1 = max(u0 - pad, 0), max(v0 - pad, 0), min(u0 + dw + pad, w), min(v0 + dh + pad, h)
    crop = img[b0:b1, a0:a1]
    without = crop.copy()
    without[v0 - b0:v0 - b0 + dh, u0 - a0:u0 - a0 + dw] -= d.delta
    cam = lambda x: _grey(r.camera_clean(x, (a0, b0), vignetting=p.vignetting, gamma=p.gamma))
    return cam(crop) - cam(without), b0, a0


def detectability(signatures: list, bg_clean: np.ndarray, bg_noisy: np.ndarray, horizon_v: np.ndarray, *,
                  shifts: int = 12) -> list[float | None]:
    """Per vessel: how far its drawn image stands out from the sea around it — the SNR d′ of an
    ideal matched filter that knows the vessel's signature and where it is.

    ``signatures``: per vessel, None (not drawn) or (Δ, row, column): the grey levels the frame
    would lose without it, noise-free (``_signature``; behind a nearer vessel, what is left of it
    is what shows). Δ is high-passed by its mean over a window of twice its region's size either
    way (an observer compares an object with its surroundings: the sea's brightness drifting along
    the row is no noise); that is the template s, and its response to the vessel is ‖s‖². The
    noise has two independent parts: the sensor's, the response to ``bg_noisy`` − ``bg_clean``
    (the frame without vessels with the real frame's noise, less the same without noise); and the
    sea's own texture at that range and scale (waves, glitter), the spread of the responses to the
    high-passed ``bg_clean`` slid along the horizon (``horizon_v``, rows per column; sub-pixel, so
    that its step and gradient are common to all positions and drop out with their mean) to
    ``shifts`` positions each side, a region width + 1 px apart. d′ = ‖s‖² / √(var_sensor +
    var_texture), grey levels on both sides. Rose's criterion: an object is seen reliably when
    d′ ≥ 5. None for a vessel not drawn; 0 for one wholly hidden."""
    h, w = bg_clean.shape
    noise = (bg_noisy.astype(np.float32) - bg_clean).astype(np.float32)
    out: list[float | None] = []
    for sig in signatures:
        if sig is None:
            out.append(None)
            continue
        delta, r0, c0 = sig
        bh, bw = delta.shape
        r1, c1 = r0 + bh, c0 + bw
        offs = [j * (bw + 1) for j in range(-shifts, shifts + 1) if j and 0 <= c0 + j * (bw + 1) and c1 + j * (bw + 1) <= w]
        if len(offs) < 6:   # a region too wide for that many apart: overlapping positions
            offs = [o for o in range(-c0, w - c1 + 1, max(1, (w - bw) // (2 * shifts))) if o]
        mid = (c0 + c1) // 2
        dv = np.array([horizon_v[min(max(mid + o, 0), w - 1)] - horizon_v[mid] for o in offs], float)
        dv = np.where(np.isfinite(dv), dv, 0.0)
        pad = int(math.ceil(np.max(np.abs(dv), initial=0.0))) + 1
        # the region's rows, its height either side for the window, and the horizon's slide
        s0, s1 = max(r0 - bh - pad, 0), min(r1 + bh + pad, h)
        ksize = (2 * bw + 1, 2 * bh + 1)
        hp = lambda a: a - cv2.blur(a, ksize, borderType=cv2.BORDER_REFLECT)
        full = np.zeros((s1 - s0, w), np.float32)
        full[r0 - s0:r1 - s0, c0:c1] = delta
        t = hp(full)[r0 - s0:r1 - s0, c0:c1]
        energy = float(np.sum(t.astype(np.float64) ** 2))
        if energy == 0.0:
            out.append(0.0)
            continue
        tex = hp(np.ascontiguousarray(bg_clean[s0:s1]))
        r_tex, r_n = [], []
        for o, dvo in zip(offs, dv):
            i = int(math.floor(dvo))
            a, b = r0 - s0 + i, r1 - s0 + i
            if a < 0 or b + 1 > s1 - s0:
                continue
            cols = slice(c0 + o, c1 + o)
            # cubic-spline sub-pixel shift: at a sharp horizon step a linear one is off by more
            # than the sensor noise
            patch = ndimage.shift(tex[:, cols], (-dvo, 0.0), order=3, mode="nearest")[r0 - s0:r1 - s0]
            r_tex.append(float(np.sum(t * patch)))
            r_n.append(float(np.sum(t * noise[s0 + a:s0 + b, cols])))
        var = (np.var(r_tex) + np.var(r_n)) if len(r_tex) >= 2 else 0.0
        out.append(energy / math.sqrt(var) if var > 0 else math.inf)
    return out


def slim(rf: RenderedFrame, *, keep_image: bool) -> RenderedFrame:
    """A copy light enough to send between processes: no faces, coverage maps or track references."""
    views = [replace(v, placed=None, faces=[]) for v in rf.views]
    draws = [VesselDraw(d.box, None, d.origin, None) for d in rf.draws]
    return replace(rf, image_bgr=rf.image_bgr if keep_image else None, views=views, draws=draws, image_linear=None)


def _occlusion(views: list[VesselView], draws: list[VesselDraw]) -> tuple[list[bool], list[float | None]]:
    """Per vessel: whether its waterline pixel lies under a nearer vessel's silhouette (coverage ≥ ½),
    and the share of its drawn silhouette (coverage-weighted) that no nearer vessel covers (None:
    nothing drawn). Coverages compose as in the renderer's back-to-front painting: behind vessels
    with coverages a₁, a₂ … a pixel keeps (1 − a₁)(1 − a₂)… of its own."""
    hidden_at_w, share = [], []
    for k, (v, dk) in enumerate(zip(views, draws)):
        q = v.w_px
        w_pix = (int(round(q[0])), int(round(q[1]))) if q is not None and np.all(np.isfinite(q)) else None
        hidden = False
        keep = None if dk.alpha is None else np.ones_like(dk.alpha, dtype=float)
        if keep is not None:
            (ku, kv), (kh, kw) = dk.origin, dk.alpha.shape
        for j, (vj, dj) in enumerate(zip(views, draws)):
            if j == k or dj.alpha is None or vj.centre_range_m >= v.centre_range_m:
                continue
            u0, v0 = dj.origin
            hh, ww = dj.alpha.shape
            if not hidden and w_pix is not None:
                uu, vv = w_pix
                hidden = bool(u0 <= uu < u0 + ww and v0 <= vv < v0 + hh and dj.alpha[vv - v0, uu - u0] >= 0.5)
            if keep is not None:
                a0, a1 = max(u0, ku), min(u0 + ww, ku + kw)
                b0, b1 = max(v0, kv), min(v0 + hh, kv + kh)
                if a0 < a1 and b0 < b1:
                    keep[b0 - kv:b1 - kv, a0 - ku:a1 - ku] *= 1.0 - dj.alpha[b0 - v0:b1 - v0, a0 - u0:a1 - u0]
        hidden_at_w.append(hidden)
        tot = None if dk.alpha is None else float(dk.alpha.sum())
        share.append(None if not tot else float((dk.alpha * keep).sum()) / tot)
    return hidden_at_w, share


def truth_pixels(scn: Scenario, ranges_m: np.ndarray, bearings_deg: np.ndarray) -> np.ndarray:
    """Waterline pixels (F, T, 2) from the geometry core: NaN where not visible (beyond the horizon)."""
    pr = np.radians([scn.frame(i).pitch_deg for i in range(scn.n_frames)])[:, None]
    rr = np.radians([scn.frame(i).roll_deg for i in range(scn.n_frames)])[:, None]
    q = jax.jit(range_bearing_to_pixel)(scn.camera, jnp.asarray(ranges_m), jnp.asarray(np.radians(bearings_deg)),
                                        jnp.asarray(pr), jnp.asarray(rr))
    return np.asarray(q, float)
