"""The thesis's flat-sea pinhole model (``thesis-flat``), kept for side-by-side comparisons.

Seed §3.4.3, eq. 6–14: the sea is a plane, the camera a pinhole whose focal lengths come from the
datasheet field of view, f_v = (H/2) / tan(vfov/2) (eq. 14) and f_h = (W/2) / tan(hfov/2). For a
pixel with normalised coordinates (x, y) (from the pinhole, or — as the thesis did after OpenCV
rectification — from the calibrated lens) the ray is α = atan x to the side and β = −θ + atan y
below the horizontal; the range is d = h / tan β (eq. 6) along the centre line and d / cos α
sideways. The bearing is the ray's horizontal angle α plus the mount yaw. Rays with β ≤ 0 never
meet the plane: range +inf.

The horizon correction (seed §3.4.3, Figure 16): the pitch is re-set so that the detected horizon
row maps to the horizon distance of a 6371 km sphere (no refraction, as in the thesis:
s_h ≈ 19.55 km at h = 30 m).

Its known error (DESIGN §4): for the true depression of a sea point at 1/3/5/10 km (h = 30 m,
k = 0.13), d = h / tan δ gives 998 / 2 940 / 4 731 / 8 146 m.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from seaeye_calib.geometry import earth, lens


class ThesisFlat(eqx.Module):
    """Flat-sea pinhole camera of the thesis.

    ``lensmodel``/``intrinsics`` are used only to rectify pixels (None: the FOV pinhole centred on
    the image, as with an uncalibrated camera).
    """

    height_m: float
    pitch_rad: float
    yaw_rad: float
    f_h_px: float
    f_v_px: float
    imagersize: tuple[int, int] = eqx.field(static=True)
    lensmodel: str | None = eqx.field(static=True, default=None)
    intrinsics: jnp.ndarray | None = None

    @staticmethod
    def from_fov(imagersize, hfov_deg, vfov_deg, height_m, pitch_deg, yaw_deg=0.0, lensmodel=None,
                 intrinsics=None) -> "ThesisFlat":
        w, h = imagersize
        return ThesisFlat(height_m=float(height_m), pitch_rad=float(jnp.deg2rad(pitch_deg)),
                          yaw_rad=float(jnp.deg2rad(yaw_deg)),
                          f_h_px=float((w / 2) / jnp.tan(jnp.deg2rad(hfov_deg) / 2)),
                          f_v_px=float((h / 2) / jnp.tan(jnp.deg2rad(vfov_deg) / 2)),
                          imagersize=(int(w), int(h)), lensmodel=lensmodel,
                          intrinsics=None if intrinsics is None else jnp.asarray(intrinsics, float))


def normalized(model: ThesisFlat, q_px):
    """Normalised (x, y) of pixels: rectified by the lens when the model has one."""
    q = jnp.asarray(q_px, float)
    if model.lensmodel is not None:
        return lens.unproject(q, model.lensmodel, model.intrinsics)[..., :2]
    w, h = model.imagersize
    return jnp.stack([(q[..., 0] - (w - 1) / 2) / model.f_h_px, (q[..., 1] - (h - 1) / 2) / model.f_v_px], -1)


def pixel_to_range_bearing(model: ThesisFlat, q_px):
    """Flat-sea range (m, +inf above the horizontal) and bearing (rad) of each pixel."""
    xy = normalized(model, q_px)
    alpha = jnp.arctan(xy[..., 0])
    beta = -model.pitch_rad + jnp.arctan(xy[..., 1])
    d = jnp.where(beta > 0.0, model.height_m / jnp.tan(jnp.where(beta > 0.0, beta, 1.0)), jnp.inf)
    return d / jnp.cos(alpha), model.yaw_rad + alpha


def with_horizon_correction(model: ThesisFlat, horizon_q_px) -> ThesisFlat:
    """Re-set the pitch so that the detected horizon pixel maps to the horizon distance.

    ``horizon_q_px``: (2,) a horizon pixel near the centre column (the thesis used the horizon row).
    The horizon distance is that of the geometric sphere, R = 6 371 km, no refraction.
    """
    y_h = normalized(model, jnp.asarray(horizon_q_px, float))[..., 1]
    s_h = earth.horizon_distance_m(model.height_m, earth.EARTH_RADIUS_M)
    pitch = jnp.arctan(y_h) - jnp.arctan(model.height_m / s_h)
    return eqx.tree_at(lambda m: m.pitch_rad, model, float(pitch))
