"""Where a known camera's horizon can be: the search band for ``detect_horizon(…, camera=…)``.

The exact horizon of the camera (``geometry.horizon_v_at_u``: the dip cone through the lens) is
evaluated for the corners of the ship-attitude box |pitch| ≤ P, |roll| ≤ R (and level); the band
per column is the span of those curves plus a margin. Bands are cached per camera and frame size,
so that a runner calling the detector on every frame pays for the geometry once.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import numpy as np

from seaeye_calib.geometry.camera import horizon_v_at_u

_hv = eqx.filter_jit(horizon_v_at_u)
_cache: dict = {}


def _key(camera, *rest):
    return (camera.lensmodel, tuple(camera.imagersize), tuple(np.asarray(camera.intrinsics, float).round(9)),
            float(camera.height_m), float(camera.pitch_rad), float(camera.roll_rad), float(camera.yaw_rad),
            float(camera.r_eff_m)) + rest


def horizon_band(camera, wc: int, hc: int, scale, max_pitch_deg: float, max_roll_deg: float,
                 margin_px: float = 3.0):
    """(v_min, v_max) (each (wc,), coarse pixels) where ``camera``'s horizon can cross each coarse
    column, or None when it cannot be in the frame at all.

    ``scale`` = (s_u, s_v): full-resolution pixels per coarse pixel. Raises ValueError when the
    camera's imager size is not the frame's size.
    """
    s_u, s_v = scale
    w_full, h_full = int(round(wc * s_u)), int(round(hc * s_v))
    if tuple(camera.imagersize) != (w_full, h_full):
        raise ValueError(f"the camera is for {camera.imagersize[0]}×{camera.imagersize[1]} frames, "
                         f"this frame is {w_full}×{h_full}")
    key = _key(camera, wc, hc, round(max_pitch_deg, 6), round(max_roll_deg, 6))
    if key in _cache:
        return _cache[key]
    u = (np.arange(wc) + 0.5) * s_u - 0.5
    P, R = np.deg2rad(max_pitch_deg), np.deg2rad(max_roll_deg)
    curves = []
    for p, r in itertools.product((-P, 0.0, P), (-R, 0.0, R)):
        # arrays, not floats: filter_jit makes Python floats static, one compilation per corner
        curves.append(np.asarray(_hv(camera, u, np.float64(p), np.float64(r))))
    V = np.array(curves)
    undefined = np.all(np.isnan(V), axis=0)
    Vf = np.where(undefined[None], 0.0, V)
    lo = (np.nanmin(Vf, axis=0) + 0.5) / s_v - 0.5 - margin_px
    hi = (np.nanmax(Vf, axis=0) + 0.5) / s_v - 0.5 + margin_px
    lo = np.where(undefined, np.inf, lo)
    hi = np.where(undefined, -np.inf, hi)
    visible = (hi >= 0) & (lo <= hc - 1)
    band = (lo, hi) if np.count_nonzero(visible) >= 0.25 * wc else None
    if len(_cache) > 16:
        _cache.clear()
    _cache[key] = band
    return band
