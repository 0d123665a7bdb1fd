"""Render a frame by inverse mapping: every output pixel asks what its ray sees.

For each pixel of the (distorted) image, the true lens gives its ray (``lens.unproject``, once per
dataset); the frame's ``R_level_cam`` turns it into the level frame; its depression against the dip
decides sky or sea; the sea distance comes from ``range_of_depression`` (DESIGN §4). Lens distortion
is therefore exact — it is the same map as the camera model's, not a separate remap — and the
horizon lies exactly on the projected dip cone for the frame's attitude.

Anti-aliasing. The horizon is anti-aliased analytically: the pixel's signed distance to the dip
line, (δ − δ_dip) / |∇δ| in pixels, and the exact box-filter area of a straight edge
(``raster.edge_coverage``). Vessels are supersampled (``raster``). Sea texture is band-limited:
each wave component is attenuated by the pixel's ground footprint along its direction, and the
slope variance it loses is handed to the sun-glitter distribution — so waves fade and glitter
spreads with distance instead of aliasing.

Radiometry (linear RGB, 1 = white at full exposure). Sky: horizon-to-zenith gradient, sun glow,
clouds on a layer at 1500 m (faded towards the horizon). Sea: Fresnel (Schlick, n = 1.33) mix of the
sky reflected by the wave facet and the water body, plus Cox–Munk-like glitter. Vessels: albedo ×
(sun · Lambert + sky ambient). Air: Koschmieder haze, L = L₀·T + L_air·(1 − T), T = exp(−3.912 s/V).
Camera: optical blur, vignetting, shot + read noise, response L^(1/γ), 8-bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from seaeye_calib.sim import npgeom
from seaeye_calib.sim.raster import edge_coverage, polygon_labels, to_samples
from seaeye_calib.sim.sea import Sea
from seaeye_calib.sim.sky import Sky

_BANK_PAD = 97  # noise bank margin: 97² offsets × 6 channel orders × 4 flips


@dataclass
class VesselDraw:
    """What the renderer found out about one vessel in one frame."""

    box: list[float] | None  # [u0, v0, u1, v1] of the visible silhouette, clipped to the image
    alpha: np.ndarray | None  # coverage in its region (after the horizon clip)
    origin: tuple[int, int]  # (u0, v0) of ``alpha``
    # the vessel's own change of the linear image in that region (H, W, 3), as nearer vessels drawn
    # over it leave it: what the frame would lose without this vessel
    delta: np.ndarray | None = None


class Renderer:
    """Per-dataset state of the renderer: pixel rays, sky and sea, sensor."""

    def __init__(self, *, v_cam: np.ndarray, intrinsics: np.ndarray, imagersize, height_m: float,
                 r_eff_m: float, weather, rng: np.random.Generator, blur_sigma_px: float):
        self.w, self.h = imagersize
        self.vc = [np.ascontiguousarray(v_cam[..., i]) for i in range(3)]
        self.intr = np.asarray(intrinsics, float)
        self.dip = npgeom.dip_rad(height_m, r_eff_m)
        self.blur = blur_sigma_px
        self.sky = Sky(weather, rng)
        self._bank_seed = int(rng.integers(0, 2 ** 63))
        self.sea = Sea(weather, rng, self.sky, height_m=height_m, r_eff_m=r_eff_m, blur_sigma_px=blur_sigma_px)

    def background(self, fr):
        """Sky, sea and horizon of frame ``fr``: (image (H, W, 3) linear, sea coverage (H, W))."""
        R = fr.R
        vx = R[0, 0] * self.vc[0] + R[0, 1] * self.vc[1] + R[0, 2] * self.vc[2]
        vy = R[1, 0] * self.vc[0] + R[1, 1] * self.vc[1] + R[1, 2] * self.vc[2]
        vz = R[2, 0] * self.vc[0] + R[2, 1] * self.vc[1] + R[2, 2] * self.vc[2]
        dep = np.arctan2(vz, np.hypot(vx, vy))
        az = np.arctan2(vy, vx)
        gv, gu = np.gradient(dep)
        gn = np.hypot(gu, gv)
        d_px = (dep - self.dip) / gn
        a_sea = (d_px > 0).astype(np.float64)
        near = np.abs(d_px) < 1.5
        a_sea[near] = edge_coverage(d_px[near], gu[near] / gn[near], gv[near] / gn[near])
        img = np.empty((self.h, self.w, 3), np.float32)
        az_true = az + np.radians(fr.heading_deg)

        sky_m = d_px < 1.5
        img[sky_m] = self.sky.radiance(-dep[sky_m], az_true[sky_m], fr.E_m, fr.N_m)
        sea_m = d_px > -1.5
        sea = self.sea.radiance(fr, dep, az_true, sea_m)
        band_in_sea = np.abs(d_px[sea_m]) < 1.5
        sea[band_in_sea] = self.sea.band_radiance(fr, dep, gn, az_true, sea_m & (np.abs(d_px) < 1.5))
        both = sky_m & sea_m
        a = a_sea[both][:, None].astype(np.float32)
        mixed = img[both] * (1 - a) + sea[both[sea_m]] * a
        img[sea_m & ~sky_m] = sea[(~sky_m)[sea_m]]
        img[both] = mixed
        return img, a_sea

    def draw_vessels(self, img, a_sea, fr, views, horizon_v_per_u, *, keep_delta: bool = False) -> list[VesselDraw]:
        """Composite the vessels far → near over ``img``; return their boxes and coverage (and, with
        ``keep_delta``, each one's own change of the image, ``VesselDraw.delta``)."""
        out: list[VesselDraw | None] = [None] * len(views)
        order = sorted(range(len(views)), key=lambda k: -views[k].centre_range_m)
        sun = self.sky.sun_dir_level(fr.heading_deg)
        for k in order:
            vw = views[k]
            if not vw.faces:
                out[k] = VesselDraw(None, None, (0, 0))
                continue
            allq = np.concatenate([f.poly_px for f in vw.faces])
            u0 = int(np.clip(np.floor(allq[:, 0].min() + 0.5), 0, self.w))
            u1 = int(np.clip(np.floor(allq[:, 0].max() + 0.5) + 1, 0, self.w))
            v0 = int(np.clip(np.floor(allq[:, 1].min() + 0.5), 0, self.h))
            v1 = int(np.clip(np.floor(allq[:, 1].max() + 0.5) + 1, 0, self.h))
            if u1 <= u0 or v1 <= v0:
                out[k] = VesselDraw(None, None, (0, 0))
                continue
            area = (u1 - u0) * (v1 - v0)
            S = 16 if area < 400 else (8 if area < 6000 else 4)
            hs, ws = (v1 - v0) * S, (u1 - u0) * S
            T = np.float32(vw.transmittance)
            air = self.sky.air_light(np.radians(vw.azimuth_deg))[0]
            palette = np.zeros((len(vw.faces) + 1, 3), np.float32)
            for j, f in enumerate(vw.faces):
                n = f.normal_level
                lam = max(0.0, float(np.dot(n, sun)))
                col = np.asarray(f.albedo, np.float32) * (self.sky.e_sun * lam + self.sky.e_amb * (0.55 - 0.45 * n[2]))
                palette[j + 1] = col * T + air * (1 - T)
            label = polygon_labels([to_samples(f.poly_px, u0, v0, S) for f in vw.faces], (hs, ws))
            buf = palette[label]
            cov = label > 0
            alpha = cov.reshape(v1 - v0, S, u1 - u0, S).mean(axis=(1, 3)).astype(np.float32)
            colr = buf.reshape(v1 - v0, S, u1 - u0, S, 3).mean(axis=(1, 3))
            if vw.hull_down:
                keep = (1.0 - a_sea[v0:v1, u0:u1]).astype(np.float32)
                alpha = alpha * keep
                colr = colr * keep[..., None]
            reg = img[v0:v1, u0:u1]
            new = reg * (1 - alpha[..., None]) + colr
            # what lies behind (farther vessels' changes too) keeps (1 − α) of itself
            for d in out if keep_delta else ():
                if d is not None and d.delta is not None:
                    (du, dv), (dh, dw) = d.origin, d.delta.shape[:2]
                    a0, a1, b0, b1 = max(u0, du), min(u1, du + dw), max(v0, dv), min(v1, dv + dh)
                    if a0 < a1 and b0 < b1:
                        d.delta[b0 - dv:b1 - dv, a0 - du:a1 - du] *= 1 - alpha[b0 - v0:b1 - v0, a0 - u0:a1 - u0, None]
            delta = (new - reg).astype(np.float32) if keep_delta else None
            img[v0:v1, u0:u1] = new
            box = _box(allq, vw.hull_down, horizon_v_per_u, self.w, self.h)
            out[k] = VesselDraw(box, alpha, (u0, v0), delta)
        return out

    def camera_clean(self, img, origin: tuple[int, int] = (0, 0), *, vignetting: float, gamma: float) -> np.ndarray:
        """``camera`` without noise or rounding, of a crop of the linear frame whose top-left pixel is
        ``origin`` (u, v) in the frame: float32 BGR 0…255. A crop's blur is exact where it lies
        4σ inside the crop's edges (reflected beyond)."""
        if self.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur, borderType=cv2.BORDER_REFLECT)
        if vignetting > 0:
            h, w = img.shape[:2]
            yy, xx = np.mgrid[origin[1]:origin[1] + h, origin[0]:origin[0] + w].astype(np.float32)
            r2 = ((xx - self.intr[2]) / (self.w / 2)) ** 2 + ((yy - self.intr[3]) / (self.h / 2)) ** 2
            img = img * (1.0 - 0.5 * vignetting * r2)[..., None].astype(np.float32)
        return np.ascontiguousarray((255.0 * np.clip(img, 0.0, 1.0) ** np.float32(1.0 / gamma))[..., ::-1])

    def _noise(self, rng: np.random.Generator) -> np.ndarray:
        """Unit Gaussian noise (H, W, 3) for one frame: a window of a per-dataset noise bank at an
        offset and channel order drawn from the frame's stream (drawing 6 M normals per full-HD frame
        would cost more than the rest of the camera)."""
        if not hasattr(self, "_bank"):
            self._bank = np.random.default_rng(self._bank_seed).standard_normal(
                (self.h + _BANK_PAD, self.w + _BANK_PAD, 3), dtype=np.float32)
        dy, dx = (int(x) for x in rng.integers(0, _BANK_PAD, size=2))
        perm = rng.permutation(3)
        win = self._bank[dy:dy + self.h, dx:dx + self.w]
        flip = rng.integers(0, 2, size=2)
        win = win[::-1] if flip[0] else win
        win = win[:, ::-1] if flip[1] else win
        return win[..., perm]

    def camera(self, img, rng: np.random.Generator, *, read_noise: float, shot_noise: float,
               vignetting: float, gamma: float, noise: bool = True) -> np.ndarray:
        """Optics and sensor: linear (H, W, 3) RGB → 8-bit BGR."""
        if self.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur, borderType=cv2.BORDER_REFLECT)
        if vignetting > 0:
            if getattr(self, "_vig_key", None) != vignetting:
                yy, xx = np.mgrid[0:self.h, 0:self.w].astype(np.float32)
                r2 = ((xx - self.intr[2]) / (self.w / 2)) ** 2 + ((yy - self.intr[3]) / (self.h / 2)) ** 2
                self._vig = (1.0 - 0.5 * vignetting * r2)[..., None].astype(np.float32)
                self._vig_key = vignetting
            img = img * self._vig
        if noise:
            sig = np.sqrt(np.float32(read_noise ** 2) + np.float32(shot_noise) * np.maximum(img, 0.0))
            img = img + sig * self._noise(rng)
        # response L^(1/γ) through a 16-bit table (exact to < 0.01 DN before rounding)
        if getattr(self, "_gamma_key", None) != gamma:
            x = (np.arange(65536) + 0.5) / 65536.0
            self._lut = np.floor(255.0 * x ** (1.0 / gamma) + 0.5).astype(np.uint8)
            self._gamma_key = gamma
        idx = (np.clip(img, 0.0, 1.0 - 1e-7) * 65536.0).astype(np.uint16)
        return np.ascontiguousarray(self._lut[idx][..., ::-1])


def _box(allq, hull_down, horizon_v_per_u, w, h):
    """[u0, v0, u1, v1] of the drawn silhouette (pixel coordinates), clipped to the image."""
    q = allq
    if hull_down:
        uu = np.clip(q[:, 0], 0, w - 1)
        vh = np.interp(uu, np.arange(w), horizon_v_per_u, left=np.nan, right=np.nan)
        vis = np.isfinite(vh) & (q[:, 1] <= vh)
        if not np.any(vis):
            return None
        qv = q[vis]
        x0, x1 = qv[:, 0].min(), qv[:, 0].max()
        cols = (np.arange(w) >= x0 - 0.5) & (np.arange(w) <= x1 + 0.5) & np.isfinite(horizon_v_per_u)
        y1 = min(q[:, 1].max(), np.nanmax(horizon_v_per_u[cols])) if np.any(cols) else q[:, 1].max()
        box = [x0, qv[:, 1].min(), x1, y1]
    else:
        box = [q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max()]
    x0, y0, x1, y1 = (float(b) for b in box)
    x0, x1 = max(x0, -0.5), min(x1, w - 0.5)
    y0, y1 = max(y0, -0.5), min(y1, h - 0.5)
    if x1 <= x0 or y1 <= y0:
        return None
    return [x0, y0, x1, y1]
