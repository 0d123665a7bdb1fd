"""The ship camera: lens + mount + sea, and the maps pixel ↔ (range, relative bearing).

``Camera`` is an immutable equinox Module (a JAX pytree): its array fields can be traced and
differentiated, which is how ``calibrate`` fits it and how ``export`` propagates its covariance.

Conventions (docs/conventions.md): pixel (u, v) with (0, 0) the centre of the top-left pixel; range
= surface distance along the (effective) sea sphere from the point below the camera, metres;
relative bearing = azimuth in the level frame, clockwise from the bow, radians in (−π, π]. The
per-frame ship attitude (``ship_pitch_rad``, ``ship_roll_rad``) is the ship's rotation from level
about its own axes, on top of the fixed mount (geometry/rotation.py). All functions broadcast the
pixel / range arrays against the attitude arrays.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from seaeye_calib.geometry import earth, lens, rotation


class Camera(eqx.Module):
    """A ship camera at its nominal attitude.

    Fields: ``lensmodel`` (mrcal name, static), ``imagersize`` (W, H) in pixels (static),
    ``intrinsics`` (mrcal order), ``height_m`` above the sea, mount ``yaw_rad`` / ``pitch_rad`` /
    ``roll_rad`` (rotation.py conventions), ``earth_radius_m`` and ``refraction_k`` (earth.py).
    """

    intrinsics: Float[Array, " n"]
    height_m: Float[Array, ""]
    pitch_rad: Float[Array, ""]
    roll_rad: Float[Array, ""]
    yaw_rad: Float[Array, ""]
    earth_radius_m: Float[Array, ""]
    refraction_k: Float[Array, ""]
    lensmodel: str = eqx.field(static=True)
    imagersize: tuple[int, int] = eqx.field(static=True)

    @staticmethod
    def make(lensmodel: str, intrinsics, imagersize, *, height_m, pitch_deg=0.0, roll_deg=0.0,
             yaw_deg=0.0, earth_radius_m=earth.EARTH_RADIUS_M, refraction_k=earth.REFRACTION_K
             ) -> "Camera":
        """Build a Camera from interface units (degrees); validates the lens model and size."""
        n = lens.lensmodel_nparams(lensmodel)
        intrinsics = jnp.asarray(intrinsics, float)
        if intrinsics.shape != (n,):
            raise ValueError(f"{lensmodel} takes {n} intrinsics, got shape {intrinsics.shape}")
        w, h = (int(x) for x in imagersize)
        f = lambda x: jnp.asarray(x, float)
        return Camera(intrinsics=intrinsics, height_m=f(height_m), pitch_rad=f(jnp.deg2rad(pitch_deg)),
                      roll_rad=f(jnp.deg2rad(roll_deg)), yaw_rad=f(jnp.deg2rad(yaw_deg)),
                      earth_radius_m=f(earth_radius_m), refraction_k=f(refraction_k),
                      lensmodel=lensmodel, imagersize=(w, h))

    @property
    def r_eff_m(self):
        return earth.effective_radius_m(self.earth_radius_m, self.refraction_k)


def R_level_cam(cam: Camera, ship_pitch_rad=0.0, ship_roll_rad=0.0) -> Float[Array, "*b 3 3"]:
    """Camera → level rotation of ``cam`` on a ship at the given attitude."""
    return rotation.R_level_cam(cam.yaw_rad, cam.pitch_rad, cam.roll_rad, ship_pitch_rad, ship_roll_rad)


def dip_rad(cam: Camera) -> Float[Array, ""]:
    """Dip of the sea horizon seen by ``cam`` (rad below the horizontal)."""
    return earth.dip_rad(cam.height_m, cam.r_eff_m)


def horizon_distance_m(cam: Camera) -> Float[Array, ""]:
    """Surface distance to the sea horizon seen by ``cam`` (m)."""
    return earth.horizon_distance_m(cam.height_m, cam.r_eff_m)


def pixel_to_v_level(cam: Camera, q_px, ship_pitch_rad=0.0, ship_roll_rad=0.0) -> Float[Array, "*b 3"]:
    """Level-frame direction (unnormalised) seen by each pixel; NaN outside the lens's valid region."""
    v_cam = lens.unproject(jnp.asarray(q_px, float), cam.lensmodel, cam.intrinsics)
    return _apply(_R(cam, ship_pitch_rad, ship_roll_rad), v_cam)


def _apply(R, v, *, transpose: bool = False):
    """R @ v (Rᵀ @ v with ``transpose``) over broadcast leading axes (R: (..., 3, 3), v: (..., 3)),
    written out per component: XLA's CPU backend runs the batched einsum as a small matrix product
    per point (15 ms for 3 200 points, against 0.5 ms written out)."""
    Rk = (lambda i, j: R[..., j, i]) if transpose else (lambda i, j: R[..., i, j])
    return jnp.stack([Rk(i, 0) * v[..., 0] + Rk(i, 1) * v[..., 1] + Rk(i, 2) * v[..., 2] for i in range(3)], -1)


def _R(cam, ship_pitch_rad, ship_roll_rad, R=None):
    """The camera → level rotation at this ship attitude, or ``R`` when given (a caller that has it
    per frame already: the fit)."""
    if R is not None:
        return R
    sp = jnp.asarray(ship_pitch_rad, float)
    sr = jnp.asarray(ship_roll_rad, float)
    return R_level_cam(cam, sp, sr)


def pixel_to_azimuth_depression(cam: Camera, q_px, ship_pitch_rad=0.0, ship_roll_rad=0.0):
    """(relative bearing, depression) in rad of each pixel's ray; NaN outside the valid lens region."""
    return rotation.azimuth_depression_from_v_level(pixel_to_v_level(cam, q_px, ship_pitch_rad, ship_roll_rad))


@jax.jit
def pixel_to_range_bearing(cam: Camera, q_px, ship_pitch_rad=0.0, ship_roll_rad=0.0):
    """Range (m) and relative bearing (rad) of the sea point each pixel looks at.

    SYNOPSIS
        range_m, bearing_rad = pixel_to_range_bearing(cam, q_px)      # (..., 2) -> (...), (...)

    Range is +inf for pixels at or above the horizon (the ray never meets the sea) and NaN for pixels
    outside the lens's valid region. The bearing is defined for every valid pixel.
    """
    q = jnp.asarray(q_px, float)
    return uv_to_range_bearing(cam, q[..., 0], q[..., 1], ship_pitch_rad, ship_roll_rad)


def uv_to_azimuth_depression(cam: Camera, u_px, v_px, ship_pitch_rad=0.0, ship_roll_rad=0.0, R=None):
    """``pixel_to_azimuth_depression`` on separate u, v arrays (the fast form for whole images);
    ``R``: the camera → level rotation(s), in place of the ship attitude."""
    x, y = lens.unproject_xy(jnp.asarray(u_px, float), jnp.asarray(v_px, float), cam.lensmodel, cam.intrinsics)
    R = _R(cam, ship_pitch_rad, ship_roll_rad, R)
    # v_level = R @ (x, y, 1), written out per component to keep separate arrays
    lx = R[..., 0, 0] * x + R[..., 0, 1] * y + R[..., 0, 2]
    ly = R[..., 1, 0] * x + R[..., 1, 1] * y + R[..., 1, 2]
    lz = R[..., 2, 0] * x + R[..., 2, 1] * y + R[..., 2, 2]
    return jnp.arctan2(ly, lx), jnp.arctan2(lz, jnp.sqrt(lx * lx + ly * ly))


def uv_to_range_bearing(cam: Camera, u_px, v_px, ship_pitch_rad=0.0, ship_roll_rad=0.0):
    """``pixel_to_range_bearing`` on separate u, v arrays (the fast form for whole images)."""
    az, dep = uv_to_azimuth_depression(cam, u_px, v_px, ship_pitch_rad, ship_roll_rad)
    s = earth.range_of_depression(dep, cam.height_m, cam.r_eff_m)
    return jnp.where(jnp.isnan(dep), jnp.nan, s), az


@jax.jit
def range_bearing_to_pixel(cam: Camera, range_m, rel_bearing_rad, ship_pitch_rad=0.0, ship_roll_rad=0.0,
                           R=None) -> Float[Array, "*b 2"]:
    """Pixel of the sea point at surface distance ``range_m`` and relative bearing (rad).

    SYNOPSIS
        q_px = range_bearing_to_pixel(cam, range_m, bearing_rad)     # (...), (...) -> (..., 2)

    NaN where the point cannot be seen: beyond the horizon, behind the camera, or outside the lens's
    valid region. Pixels outside the image are returned as they are (test with ``in_image``).
    ``R``: the camera → level rotation(s), in place of the ship attitude.
    """
    s = jnp.asarray(range_m, float)
    dep = earth.depression_of_range(s, cam.height_m, cam.r_eff_m)
    v_level = rotation.v_level_from_azimuth_depression(rel_bearing_rad, dep)
    v_cam = _apply(_R(cam, ship_pitch_rad, ship_roll_rad, R), v_level, transpose=True)
    q = lens.project(v_cam, cam.lensmodel, cam.intrinsics)
    visible = (s > 0.0) & (s < horizon_distance_m(cam))
    return jnp.where(visible[..., None], q, jnp.nan)


def in_image(cam: Camera, q_px, margin_px=0.0):
    """True where the pixel lies inside the image (centres of edge pixels at 0 and W−1, H−1)."""
    w, h = cam.imagersize
    u, v = q_px[..., 0], q_px[..., 1]
    return (u >= -0.5 - margin_px) & (u <= w - 0.5 + margin_px) & (v >= -0.5 - margin_px) & (v <= h - 0.5 + margin_px)


def horizon_elevation_residual_rad(cam: Camera, q_px, ship_pitch_rad=0.0, ship_roll_rad=0.0, R=None):
    """Elevation of each pixel's ray plus the dip (rad): zero on the true sea horizon.

    Positive for pixels above the horizon. This is the horizon observation's residual of the fit
    (scaled to pixels by the focal length there). ``R``: the camera → level rotation(s), in place
    of the ship attitude.
    """
    q = jnp.asarray(q_px, float)
    _, dep = uv_to_azimuth_depression(cam, q[..., 0], q[..., 1], ship_pitch_rad, ship_roll_rad, R)
    return dip_rad(cam) - dep


def horizon_curve(cam: Camera, ship_pitch_rad=0.0, ship_roll_rad=0.0, n: int = 2048,
                  half_width_rad: float = jnp.pi / 2) -> Float[Array, "n 2"]:
    """Sampled image of the horizon: the cone of rays at depression δ_dip, projected by the lens.

    Azimuths are sampled uniformly over the mount yaw ± ``half_width_rad``; samples that do not
    project (behind the camera, beyond the lens's fold) are NaN. The curve is not a straight line:
    a pinhole maps the cone to a conic, and distortion bends it further.
    """
    az = cam.yaw_rad + jnp.linspace(-half_width_rad, half_width_rad, n)
    v_level = rotation.v_level_from_azimuth_depression(az, jnp.broadcast_to(dip_rad(cam), az.shape))
    R = _R(cam, ship_pitch_rad, ship_roll_rad)
    v_cam = jnp.einsum("ji,...j->...i", R, v_level)
    return lens.project(v_cam, cam.lensmodel, cam.intrinsics)


@functools.partial(jax.jit, static_argnames=("n_newton",))
def horizon_v_at_u(cam: Camera, u_px, ship_pitch_rad=0.0, ship_roll_rad=0.0, n_newton: int = 4):
    """Row v of the sea horizon in each column u (sub-pixel; NaN where the horizon is not there).

    Starts from the sampled ``horizon_curve`` and refines v by Newton's method on
    ``horizon_elevation_residual_rad`` (exact to float64 rounding). ``ship_pitch_rad`` and
    ``ship_roll_rad`` must be scalars here (one frame).
    """
    u = jnp.asarray(u_px, float)
    curve = horizon_curve(cam, ship_pitch_rad, ship_roll_rad)
    cu = jnp.where(jnp.isnan(curve[:, 0]), jnp.inf, curve[:, 0])
    order = jnp.argsort(cu)
    cu, cv = cu[order], curve[order, 1]
    v = jnp.interp(u, jnp.where(jnp.isinf(cu), 1e30, cu), jnp.where(jnp.isnan(cv), 0.0, cv),
                   left=jnp.nan, right=jnp.nan)

    def g(vv, uu):
        return horizon_elevation_residual_rad(cam, jnp.stack([uu, vv]), ship_pitch_rad, ship_roll_rad)

    dg = jax.grad(g)
    gv = jax.vmap(g)
    dgv = jax.vmap(dg)
    flat_u, flat_v = u.reshape(-1), v.reshape(-1)
    for _ in range(n_newton):
        step = gv(flat_v, flat_u) / dgv(flat_v, flat_u)
        flat_v = flat_v - step
    return flat_v.reshape(u.shape)
