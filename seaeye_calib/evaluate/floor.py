"""The pixel floor of range accuracy: how much the range moves when the waterline moves ±Δv rows.

For a sea point at range s and relative bearing b, seen by ``camera`` at a given ship attitude:
q = range_bearing_to_pixel(s, b); s₋ = range of q + (0, +Δv) (one step down the image: nearer),
s₊ = range of q − (0, Δv) (up: farther; +inf once it reaches the horizon). Then

    near = (s₋ − s) / s  (≤ 0),   far = (s₊ − s) / s  (≥ 0, +inf beyond the horizon),
    floor = max(|near|, far)

— the relative range error a waterline found only to within ±Δv px cannot get below. Far from the
camera the far side is the larger (the range grows faster than linearly towards the horizon).
Conventions: docs/conventions.md; the maths: docs/evaluate.md.
"""

from __future__ import annotations

import numpy as np


def as_camera(camera):
    """A ``geometry.Camera`` from a Camera or a ``camera_file.CameraFile``."""
    return getattr(camera, "camera", camera)


def floor_relative_error(camera, range_m, rel_bearing_deg, dv_px, *, ship_pitch_deg=0.0, ship_roll_deg=0.0,
                         sides: bool = False):
    """Relative range change caused by moving the waterline pixel ±``dv_px`` image rows.

    SYNOPSIS
        f = floor_relative_error(cam, [1000.0, 5000.0], 0.0, 1.0)          # (2,): max(|near|, far)
        near, far = floor_relative_error(cam, 1000.0, 10.0, 0.3, sides=True)

    ARGUMENTS
        camera: a ``geometry.Camera`` (e.g. ``camera_from_dict(truth["camera"]).camera``; a
            ``CameraFile`` is taken too)
        range_m, rel_bearing_deg, dv_px: array-likes, broadcast together; dv_px > 0
        ship_pitch_deg, ship_roll_deg: the ship's attitude (docs/conventions.md); default level
        sides: return (near, far) signed instead of max(|near|, far)

    RETURNED VALUE
        float64 numpy array(s) of the broadcast shape: relative errors (0.05 = 5 %). ``far`` (and so
        the maximum) is +inf where Δv rows up reach the horizon; NaN where the point itself cannot be
        seen (beyond the horizon, behind the camera, outside the lens's valid region).
    """
    import jax.numpy as jnp

    from seaeye_calib.geometry.camera import range_bearing_to_pixel, uv_to_range_bearing

    camera = as_camera(camera)
    s, b, dv = np.broadcast_arrays(np.asarray(range_m, float), np.asarray(rel_bearing_deg, float),
                                   np.asarray(dv_px, float))
    if np.any(dv <= 0):
        raise ValueError(f"dv_px must be > 0, got {np.min(dv)}")
    sp, sr = np.deg2rad(ship_pitch_deg), np.deg2rad(ship_roll_deg)
    q = np.asarray(range_bearing_to_pixel(camera, jnp.asarray(s), jnp.asarray(np.deg2rad(b)), sp, sr))
    u, v = q[..., 0], q[..., 1]
    uu = np.stack([u, u])
    vv = np.stack([v + dv, v - dv])
    s2, _ = uv_to_range_bearing(camera, jnp.asarray(uu), jnp.asarray(vv), sp, sr)
    s2 = np.asarray(s2)
    with np.errstate(invalid="ignore", divide="ignore"):
        near = (s2[0] - s) / s
        far = (s2[1] - s) / s
    bad = ~np.isfinite(v)
    near = np.where(bad, np.nan, near)
    far = np.where(bad, np.nan, far)
    if sides:
        return near, far
    return np.where(bad, np.nan, np.maximum(np.abs(near), far))
