"""Procedural sea scenes with an exact horizon, for testing and benchmarking the horizon detector.

Deliberately independent of ``seaeye_calib.sim`` (a second renderer, so that the detector is not
tuned to one): textures are spectral sums of random plane waves (no noise lattices), clouds live on
a plane at altitude seen in perspective, the sea carries a directional wave spectrum shaded by its
slope and anti-aliased by the pixel footprint, and haze mixes both towards one horizon colour with
the range. The sky/sea boundary is the geometry core's exact horizon (``horizon_v_at_u``: the
projected dip cone, lens distortion included), area-sampled over 8 sub-columns per pixel.

Styles (``STYLES``): ``clear``, ``clouds`` (strong-edged clouds and a dark cloud bank just above the
horizon), ``glitter`` (sun path reaching the horizon), ``boats`` (hulls and buoys on the horizon),
``occluded`` (mast, stays and bow), ``haze`` (low contrast), ``ir`` (thermal look: dark sky, bright
haze ramp and surf bands below the horizon, like the real IR frames), and three with no sea horizon
that a detector must refuse: ``fog``, ``land`` (hills and buildings hide the horizon), ``deck``
(the camera looks at the own ship's deck).

SYNOPSIS
    scene = render_scene("clouds", seed=3, size=(704, 576), roll_deg=8.0)
    scene.image            # (H, W, 3) uint8 BGR (grey (H, W) for "ir")
    scene.horizon_v        # (W,) exact horizon row per integer column (NaN where not in the image)
    scene.visible          # (W,) True where the sea horizon is really seen (not hidden by a boat…)
    scene.has_horizon      # False for fog / land / deck
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import equinox as eqx
import numpy as np

from seaeye_calib.geometry import Camera, earth
from seaeye_calib.geometry.camera import horizon_v_at_u, pixel_to_azimuth_depression

STYLES = ("clear", "clouds", "glitter", "boats", "occluded", "haze", "ir", "fog", "land", "deck")
NO_HORIZON_STYLES = ("fog", "land", "deck")

_hv_jit = eqx.filter_jit(horizon_v_at_u)
_pad_jit = eqx.filter_jit(pixel_to_azimuth_depression)


@dataclass
class Scene:
    """A rendered frame and its truth."""

    image: np.ndarray
    horizon_v: np.ndarray
    visible: np.ndarray
    has_horizon: bool
    style: str
    camera: Camera
    ship_pitch_rad: float
    ship_roll_rad: float
    info: dict = field(default_factory=dict)


def scene_camera(size=(704, 576), *, pitch_deg=-12.0, k1=-0.12, height_m=30.0) -> Camera:
    """A camera for scenes: 82°×60° field for 704×576 (the thesis camera), 90°×59° otherwise."""
    w, h = size
    if (w, h) == (704, 576):
        fx, fy = 405.0, 499.0
    else:
        fx = fy = 0.5 * w / np.tan(np.deg2rad(45.0))
    return Camera.make("LENSMODEL_OPENCV5", [fx, fy, (w - 1) / 2, (h - 1) / 2, k1, 0.2 * k1 ** 2, 0.0, 0.0, 0.0],
                       (w, h), height_m=height_m, pitch_deg=pitch_deg)


# ------------------------------------------------------------------------------------ textures

def _plane_waves(rng, n, lam_min, lam_max, beta=1.0, directions=None):
    """Random plane-wave components: wavenumbers (n,), directions (n,), amplitudes, phases."""
    lam = np.exp(rng.uniform(np.log(lam_min), np.log(lam_max), n))
    k = 2 * np.pi / lam
    psi = rng.uniform(0, 2 * np.pi, n) if directions is None else directions(n)
    amp = lam ** beta
    amp = amp / np.sqrt(np.sum(amp ** 2))
    return k, psi, amp, rng.uniform(0, 2 * np.pi, n)


def _field(x, y, comps, footprint=None, mask=None):
    """Sum of plane waves at points (x, y); components finer than the footprint are faded out.

    With ``mask``, only the masked points are evaluated (the rest are 0)."""
    k, psi, amp, ph = comps
    if mask is not None:
        out = np.zeros(x.shape)
        if footprint is not None:
            footprint = footprint[mask]
        out[mask] = _field(x[mask], y[mask], comps, footprint)
        return out
    out = np.zeros_like(x, dtype=float)
    if out.size == 0:
        return out
    for kk, pp, aa, hh in zip(k, psi, amp, ph):
        a = aa if footprint is None else aa * np.exp(-0.5 * (kk * footprint) ** 2)
        if footprint is not None and np.max(a) < 1e-3 * aa:
            continue
        out += a * np.cos(kk * (x * np.cos(pp) + y * np.sin(pp)) + hh)
    return out


def _noise1d(rng, n, length, lam_min, lam_max, beta=1.2):
    """1-D fractal profile of unit std over ``length`` samples."""
    k, _, amp, ph = _plane_waves(rng, n, lam_min, lam_max, beta)
    t = np.arange(length, dtype=float)
    p = sum(a * np.cos(kk * t + h) for kk, a, h in zip(k, amp, ph))
    return p / (np.std(p) + 1e-12)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _poly_alpha(size, polys, ss=4):
    """Anti-aliased coverage (H, W) of filled polygons, by 4× supersampling."""
    w, h = size
    m = np.zeros((h * ss, w * ss), np.uint8)
    for p in polys:
        q = np.round((np.asarray(p, float) + 0.5) * ss - 0.5).astype(np.int32)
        cv2.fillPoly(m, [q], 255)
    return cv2.resize(m.astype(np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)


# --------------------------------------------------------------------------------------- render

@functools.lru_cache(maxsize=8)
def _grid(w, h):
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return np.stack([uu, vv], -1)


def render_scene(style: str = "clear", *, seed: int = 0, size=(704, 576), roll_deg: float | None = None,
                 pitch_deg: float | None = None, camera: Camera | None = None, noise: float | None = None,
                 jpeg_quality: int | None = None) -> Scene:
    """Render one frame of ``style`` (see module docstring); all randomness comes from ``seed``."""
    if style not in STYLES:
        raise ValueError(f"unknown scene style {style!r}; expected one of {', '.join(STYLES)}")
    rng = np.random.default_rng([seed, STYLES.index(style)])
    w, h = size
    if camera is None:
        mount_pitch = -15.0 if style == "deck" else rng.uniform(-16.0, -6.0)
        camera = scene_camera(size, pitch_deg=mount_pitch, k1=rng.uniform(-0.18, 0.0))
    if style == "deck":
        camera = eqx.tree_at(lambda c: c.pitch_rad, camera, np.deg2rad(-70.0))
    roll = np.deg2rad(rng.uniform(-15, 15) if roll_deg is None else roll_deg)
    pitch = np.deg2rad(rng.uniform(-2.5, 2.5) if pitch_deg is None else pitch_deg)
    fy = float(camera.intrinsics[1])
    cam_h = float(camera.height_m)

    # exact horizon, area-sampled over 8 sub-columns per pixel
    us = (np.arange(w * 8) + 0.5) / 8 - 0.5
    hv_sub = np.asarray(_hv_jit(camera, us, pitch, roll)).reshape(w, 8)
    hv = np.asarray(_hv_jit(camera, np.arange(w, dtype=float), pitch, roll))
    rows = np.arange(h, dtype=float)[:, None, None]
    sea = np.nanmean(np.clip(rows + 0.5 - np.where(np.isnan(hv_sub), -1e9, hv_sub)[None], 0, 1), axis=2)
    az, dep = (np.asarray(a) for a in _pad_jit(camera, _grid(w, h), pitch, roll))
    az = np.nan_to_num(az)
    dep = np.nan_to_num(dep)
    dip = float(earth.dip_rad(cam_h, float(camera.r_eff_m)))
    elev = np.maximum(-dep, 0.0) + 1e-6

    ir = style == "ir"
    vis_km = {"haze": rng.uniform(9, 14), "fog": rng.uniform(0.8, 1.5), "ir": 18.0}.get(style, rng.uniform(25, 60))
    # colours (B, G, R) / grey levels
    if ir:
        haze_c = np.array([rng.uniform(140, 160)] * 3)
        zen_c = haze_c - rng.uniform(25, 40)
        sea_c = haze_c + rng.uniform(6, 14)
    else:
        haze_c = np.array([215, 205, 195]) + rng.uniform(-20, 15)
        zen_c = np.array([200, 140, 90]) + rng.uniform(-25, 25, 3)
        sea_c = np.array([110, 85, 40]) + rng.uniform(-25, 25, 3)
    # sky: brightness falls from the horizon haze towards the zenith
    sky_t = 1 - np.exp(-elev / np.deg2rad(12.0))
    sky = haze_c[None, None] * (1 - sky_t[..., None]) + zen_c[None, None] * sky_t[..., None]
    if ir:  # thermal haze ramp just above the horizon (the real frames' brightening band)
        ramp = np.exp(-elev / np.deg2rad(rng.uniform(1.5, 3.0)))
        sky -= (1 - ramp[..., None]) * 6.0
    cloud_a = np.zeros((h, w))
    if style in ("clouds", "glitter", "boats", "occluded", "land", "ir") or rng.uniform() < 0.3:
        hc = rng.uniform(800, 2500)
        d = np.minimum(hc / np.tan(elev), 60_000.0)
        x, y = d * np.cos(az), d * np.sin(az)
        fp = d / np.maximum(np.tan(elev), 1e-3) / fy * 2 + d / fy
        comps = _plane_waves(rng, 36, 200.0, 12_000.0, beta=1.1)
        skym = sea < 1.0
        n = _field(x, y, comps, fp, skym)
        n /= np.std(n[skym]) + 1e-9 if np.any(skym) else 1.0
        cover = rng.uniform(-0.4, 0.9) if style != "clouds" else rng.uniform(-0.2, 0.4)
        edge = 0.08 if style == "clouds" else 0.3
        cloud_a = _smoothstep((n - cover) / edge) * np.exp(-d / 40_000.0)
        cloud_c = np.where(n[..., None] > cover + 0.8, np.array([250, 250, 250.0]), np.array([120, 120, 125.0]))
        if ir:
            cloud_c = np.full(3, float(zen_c[0] + 12))[None, None] + 0 * cloud_c
        sky = sky * (1 - cloud_a[..., None]) + cloud_c * cloud_a[..., None]
    # sea: range, directional wave slopes anti-aliased by the pixel footprint, haze towards the horizon
    r_eff = float(camera.r_eff_m)
    s = np.asarray(earth.range_of_depression(np.maximum(dep, dip * 1.000001), cam_h, r_eff))
    s = np.minimum(s, 1e6)
    x, y = s * np.cos(az), s * np.sin(az)
    fp = s * s / (cam_h * fy) + s / fy
    wdir = rng.uniform(0, 2 * np.pi)
    comps = _plane_waves(rng, 40, 1.5, 90.0, beta=1.0, directions=lambda k: wdir + rng.normal(0, 0.6, k))
    k, psi, amp, ph = comps
    seam = sea > 0.0
    slope = _field(x, y, (k, psi, amp * k, ph), fp * 1.5, seam)
    slope /= np.std(slope[sea > 0.5]) + 1e-9 if np.any(sea > 0.5) else 1.0
    sea_col = sea_c[None, None] + (18.0 if not ir else 6.0) * slope[..., None]
    if ir or rng.uniform() < 0.4:  # foam / surf bands (waves travelling towards the camera)
        kb, _, _, _ = _plane_waves(rng, 1, 60.0, 160.0)
        band = np.cos(kb[0] * x + 1.5 * _field(x, y, _plane_waves(rng, 8, 80, 900), fp, seam))
        foam = _smoothstep((band - 0.85) / 0.1) * np.exp(-0.5 * (kb[0] * fp) ** 2)
        sea_col += (rng.uniform(15, 30) if ir else 60.0) * foam[..., None]
    if style == "glitter":
        az_sun = rng.uniform(-0.3, 0.3) + float(camera.yaw_rad)
        width = rng.uniform(0.03, 0.08)
        dens = np.exp(-0.5 * ((az - az_sun) / width) ** 2) * np.exp(-s / 15_000.0 * 0.2)
        spark = rng.uniform(size=(h, w)) < 0.25 * dens
        glow = 70.0 * np.exp(-0.5 * ((az - az_sun) / (0.6 * width)) ** 2)
        sea_col = sea_col + glow[..., None] + 200.0 * spark[..., None]
    trans = np.exp(-s / (vis_km * 1000.0))
    sea_col = sea_col * trans[..., None] + haze_c[None, None] * (1 - trans[..., None])
    # the sky/sea boundary is mixed in linear light (display value = 255 L^(1/γ), γ = 2.2 for the
    # visible styles; thermal images are linear)
    gam = 1.0 if ir else 2.2
    lin = lambda c: (np.clip(c, 0, None) / 255.0) ** gam
    img = 255.0 * (lin(sky) * (1 - sea[..., None]) + lin(sea_col) * sea[..., None]) ** (1 / gam)
    if style == "fog":  # the haze also hides the low sky: no sky/sea boundary anywhere near the horizon
        fogsky = np.exp(-elev / np.deg2rad(rng.uniform(3, 6)))
        img = img * (1 - fogsky[..., None]) + haze_c[None, None] * fogsky[..., None]

    visible = np.isfinite(hv) & (hv > -0.5) & (hv < h - 0.5)
    has_horizon = style not in NO_HORIZON_STYLES
    info = {"visibility_km": vis_km}

    def paint(alpha, colour):
        nonlocal img
        img = img * (1 - alpha[..., None]) + np.asarray(colour, float)[None, None] * alpha[..., None]

    hvf = np.where(np.isfinite(hv), hv, h / 2)
    if style in ("boats", "ir", "clouds"):  # vessels and buoys on the horizon
        nb = rng.integers(2, 6) if style == "boats" else rng.integers(0, 2)
        for _ in range(nb):
            u0 = rng.uniform(0, w - 10)
            length = rng.uniform(8, 0.08 * w)
            ub = np.array([u0, u0 + length])
            if ub[1] >= w:
                continue
            vw = np.interp(ub, np.arange(w), hvf) + rng.uniform(0.5, 5.0)
            hh = rng.uniform(2, 7)
            hull = [[ub[0], vw[0] - hh], [ub[1], vw[1] - hh], [ub[1] - 0.1 * length, vw[1]], [ub[0] + 0.05 * length, vw[0]]]
            ss = rng.uniform(0.3, 0.6) * length
            us0 = u0 + rng.uniform(0.1, 0.4) * length
            top = vw.min() - hh - rng.uniform(3, 14)
            sup = [[us0, vw.min() - hh + 0.5], [us0, top], [us0 + ss, top], [us0 + ss, vw.min() - hh + 0.5]]
            paint(_poly_alpha(size, [hull, sup]), (200.0,) * 3 if ir else rng.uniform(30, 90, 3))
            visible[max(0, int(u0) - 1):int(u0 + length) + 2] = False
        for _ in range(rng.integers(0, 4) if style == "boats" else 0):  # buoys
            ub = rng.uniform(5, w - 5)
            vb = np.interp(ub, np.arange(w), hvf) + rng.uniform(-1, 4)
            r = rng.uniform(1.5, 4)
            c = [[ub + r * np.cos(t), vb + 1.4 * r * np.sin(t) - r] for t in np.linspace(0, 2 * np.pi, 16)]
            paint(_poly_alpha(size, [c]), (30, 60, 220))
            visible[max(0, int(ub - r) - 1):int(ub + r) + 2] &= ~(vb - 2.4 * r < np.interp(ub, np.arange(w), hvf))
    if style == "clouds" and rng.uniform() < 0.8:  # dark, strong-edged cloud bank just above the horizon
        base = hvf - rng.uniform(6, 0.08 * h) - 3.0 * _noise1d(rng, 12, w, 8, w)
        top = base - rng.uniform(15, 60) - 8 * _noise1d(rng, 12, w, 8, w)
        vgrid = np.arange(h, dtype=float)[:, None]
        a = np.clip(vgrid + 0.5 - top[None], 0, 1) * np.clip(base[None] - vgrid + 0.5, 0, 1)
        paint(a, np.array([95, 95, 100.0]) + rng.uniform(-20, 20))
        info["cloud_bank_base_v"] = base
    if style == "occluded":
        um = rng.uniform(0.05, 0.9) * w
        wm = rng.uniform(0.015, 0.04) * w
        paint(_poly_alpha(size, [[[um, -1], [um + wm, -1], [um + wm, h], [um, h]]]), (40, 40, 45))
        visible[int(um) - 1:int(um + wm) + 2] = False
        for end in (rng.uniform(0, 0.3) * w, rng.uniform(0.7, 1.0) * w):  # stays from the mast head
            p0, p1 = np.array([um + wm / 2, -1.0]), np.array([end, h + 1.0])
            t = np.linspace(0, 1, 200)
            line = p0[None] + t[:, None] * (p1 - p0)[None]
            nrm = np.array([-(p1 - p0)[1], (p1 - p0)[0]]) / np.linalg.norm(p1 - p0) * 1.0
            poly = np.concatenate([line[[0, -1]] + nrm, line[[-1, 0]] - nrm])
            paint(_poly_alpha(size, [poly]), (50, 50, 50))
            lv = np.interp(line[:, 0], np.arange(w), hvf)
            cross = int(np.clip(line[np.argmin(np.abs(line[:, 1] - lv)), 0], 0, w - 1))
            visible[max(0, cross - 3):cross + 4] = False
        bc = rng.uniform(0.35, 0.65) * w
        bw = rng.uniform(0.15, 0.35) * w
        apex = np.interp(bc, np.arange(w), hvf) + rng.uniform(-25, 40)
        bow = [[bc - bw, h + 1], [bc - 0.1 * bw, apex + 4], [bc, apex], [bc + 0.1 * bw, apex + 4], [bc + bw, h + 1]]
        paint(_poly_alpha(size, [bow]), (70, 72, 78))
        bow_top = np.interp(np.arange(w), [bc - bw, bc - 0.1 * bw, bc, bc + 0.1 * bw, bc + bw],
                            [h + 1, apex + 4, apex, apex + 4, h + 1], left=h + 1, right=h + 1)
        visible &= bow_top > hvf + 2
    if style == "land":  # hills and a town hide the horizon; an irregular shoreline in front
        sky_v = hvf - np.abs(rng.uniform(8, 0.12 * h) + 0.04 * h * _noise1d(rng, 16, w, 10, 2 * w))
        for _ in range(rng.integers(3, 9)):
            b0 = int(rng.uniform(0, w - 20))
            b1 = b0 + int(rng.uniform(6, 40))
            sky_v[b0:b1] = np.minimum(sky_v[b0:b1], sky_v[b0:b1].min() - rng.uniform(3, 25))
        shore = hvf + rng.uniform(2, 10) + 3.0 * np.abs(_noise1d(rng, 12, w, 10, w))
        vgrid = np.arange(h, dtype=float)[:, None]
        a = np.clip(vgrid + 0.5 - sky_v[None], 0, 1) * np.clip(shore[None] - vgrid + 0.5, 0, 1)
        gu, gv = _grid(w, h)[..., 0], _grid(w, h)[..., 1]
        tex = _field(gu, gv, _plane_waves(rng, 16, 2.0, 60.0))
        tex = 1 + 0.15 * tex / (np.std(tex) + 1e-9)
        land_c = np.array([70, 95, 80.0]) * tex[..., None]
        img = img * (1 - a[..., None]) + land_c * a[..., None]
        visible[:] = False
    if style == "deck":  # painted steel deck, plank seams towards a vanishing point, hatches, ropes
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        vp = np.array([w / 2 + rng.uniform(-0.2, 0.2) * w, -rng.uniform(0.3, 1.0) * h])
        ang = np.arctan2(uu - vp[0], vv - vp[1])
        seams = np.abs(np.sin(ang * rng.uniform(60, 120))) ** 40
        img = np.array([105, 115, 120.0])[None, None] * (1 - 0.25 * seams[..., None])
        tex = _field(uu, vv, _plane_waves(rng, 16, 3.0, 400.0))
        img = img * (1 + 0.06 * tex / (np.std(tex) + 1e-9))[..., None]
        for _ in range(rng.integers(2, 5)):
            cx, cy = rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h
            hw, hh2 = rng.uniform(0.05, 0.25) * w, rng.uniform(0.03, 0.12) * h
            paint(_poly_alpha(size, [[[cx - hw, cy - hh2], [cx + hw, cy - hh2], [cx + 1.1 * hw, cy + hh2],
                                      [cx - 1.1 * hw, cy + hh2]]]), rng.uniform(40, 200, 3))
        t = np.linspace(0, 2 * np.pi, 60)
        for _ in range(rng.integers(1, 3)):
            cx, cy, r = rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h, rng.uniform(15, 50)
            for rr in np.linspace(r * 0.5, r, 5):
                ring = np.stack([cx + rr * np.cos(t), cy + 0.6 * rr * np.sin(t)], -1).astype(np.int32)
                cv2.polylines(img, [ring], True, (60, 160, 200), 2, cv2.LINE_AA)
        visible[:] = False

    # optics and sensor: vignetting, blur, noise, quantisation (and JPEG when asked)
    rr = ((np.arange(w) - w / 2)[None] ** 2 + (np.arange(h) - h / 2)[:, None] ** 2) / (0.25 * (w * w + h * h))
    img = lin(img) * (1 - 0.12 * rr)[..., None]  # optics work in linear light
    img = 255.0 * cv2.GaussianBlur(img.astype(np.float32), (0, 0), rng.uniform(0.5, 0.9)) ** (1 / gam)
    sigma_n = (rng.uniform(0.5, 1.2) if ir else rng.uniform(1.0, 3.0)) if noise is None else noise
    img = img + rng.normal(0, sigma_n, img.shape).astype(np.float32)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if ir:
        img = img[..., 0].copy()
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    info.update(noise=sigma_n)
    return Scene(image=img, horizon_v=hv, visible=visible & has_horizon, has_horizon=has_horizon, style=style,
                 camera=camera, ship_pitch_rad=float(pitch), ship_roll_rad=float(roll), info=info)
