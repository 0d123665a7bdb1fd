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

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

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
        draws = r.draw_vessels(img, a_sea, fr, views, hv) if vessels else [VesselDraw(None, None, (0, 0))] * len(views)
        occluded = _occlusion(views, draws)
        lin = img.copy() if keep_linear else None
        out = r.camera(img, rng_for(scn.options.seed, S_FRAME_NOISE, i), read_noise=p.read_noise,
                       shot_noise=p.shot_noise, vignetting=p.vignetting, gamma=p.gamma,
                       noise=scn.options.sensor_noise)
        inside = np.isfinite(hv) & (hv >= -0.5) & (hv <= self.h - 0.5)
        visible = bool(np.any(inside)) and contrast > CONTRAST_THRESHOLD
        return RenderedFrame(i, fr, out, hv, visible, contrast, views, draws, occluded, lin)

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


def slim(rf: RenderedFrame, *, keep_image: bool) -> RenderedFrame:
    """A copy light enough to send between processes: no faces, coverage maps or track references."""
    views = [replace(v, placed=None, faces=[]) for v in rf.views]
    draws = [VesselDraw(d.box, None, d.origin) for d in rf.draws]
    return replace(rf, image_bgr=rf.image_bgr if keep_image else None, views=views, draws=draws, image_linear=None)


def _occlusion(views: list[VesselView], draws: list[VesselDraw]) -> list[bool]:
    """True where a vessel's waterline pixel lies under a nearer vessel's silhouette (coverage ≥ ½)."""
    out = []
    for k, v in enumerate(views):
        q = v.w_px
        hidden = False
        if q is not None and np.all(np.isfinite(q)):
            uu, vv = int(round(q[0])), int(round(q[1]))
            for j, (vj, dj) in enumerate(zip(views, draws)):
                if j == k or dj.alpha is None or vj.centre_range_m >= v.centre_range_m:
                    continue
                u0, v0 = dj.origin
                hh, ww = dj.alpha.shape
                if u0 <= uu < u0 + ww and v0 <= vv < v0 + hh and dj.alpha[vv - v0, uu - u0] >= 0.5:
                    hidden = True
                    break
        out.append(hidden)
    return out


def truth_pixels(scn: Scenario, ranges_m: np.ndarray, bearings_deg: np.ndarray) -> np.ndarray:
    """Waterline pixels (F, T, 2) from the geometry core: NaN where not visible (beyond the horizon)."""
    pr = np.radians([scn.frame(i).pitch_deg for i in range(scn.n_frames)])[:, None]
    rr = np.radians([scn.frame(i).roll_deg for i in range(scn.n_frames)])[:, None]
    q = jax.jit(range_bearing_to_pixel)(scn.camera, jnp.asarray(ranges_m), jnp.asarray(np.radians(bearings_deg)),
                                        jnp.asarray(pr), jnp.asarray(rr))
    return np.asarray(q, float)
