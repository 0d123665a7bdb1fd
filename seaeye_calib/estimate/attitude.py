"""This frame's ship pitch and roll from its horizon points (pure JAX, no I/O).

The horizon is the projected dip cone (DESIGN §4): a point (u, v) on it has elevation −δ_dip in the
level frame. With the camera's mount, lens, height and refraction fixed (from calibrate), the only
unknowns of one frame are the ship's pitch θ and roll φ about its own axes. We solve

    min over (θ, φ) of Σ_i w_i · r_i(θ, φ)²,   r_i = (δ_dip − δ(u_i, v_i; θ, φ)) · f

(r_i in pixels, f the focal length) by Gauss–Newton from the nominal attitude. The residual is smooth
and nearly linear in (θ, φ) (a few tenths of a degree of roll or pitch shifts the horizon rigidly),
so four steps reach float64 rounding. The 1-σ of (θ, φ) is from (JᵀWJ)⁻¹ scaled by the weighted
residual variance (floored at the points' own σ).

Points are padded to a fixed count (``N_POINTS``) with zero weight so that every frame reuses one
compiled function.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry import lens
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.jaxconfig import pad_rows, pad_to

N_POINTS = 128  # horizon points per frame after padding (the detector samples 64 columns)


def _focal_px(cam: Camera):
    return jnp.sqrt(cam.intrinsics[0] * cam.intrinsics[1])


@jax.jit
def _solve(cam: Camera, q_px, w, theta0, phi0):
    f = _focal_px(cam)
    # the lens part does not depend on the attitude: unproject once, iterate on the rotation only
    # (the same maths as ``camera.horizon_elevation_residual_rad``, which redoes both per call)
    x, y = lens.unproject_xy(q_px[:, 0], q_px[:, 1], cam.lensmodel, cam.intrinsics)
    dip = camgeom.dip_rad(cam)

    def res(t):
        R = camgeom.R_level_cam(cam, t[0], t[1])
        lx = R[0, 0] * x + R[0, 1] * y + R[0, 2]
        ly = R[1, 0] * x + R[1, 1] * y + R[1, 2]
        lz = R[2, 0] * x + R[2, 1] * y + R[2, 2]
        return (dip - jnp.arctan2(lz, jnp.sqrt(lx * lx + ly * ly))) * f

    def lin(t):  # residuals and their Jacobian (N, 2), zero at the padding
        r, J = res(t), jax.jacfwd(res)(t)
        return jnp.where(w > 0, r, 0.0), jnp.where((w > 0)[:, None], J, 0.0)

    def normal(t):
        """(JᵀWJ)⁻¹, JᵀWr and r, the 2 × 2 inverse in closed form (XLA's matrix products and LU
        solve are a library call each, many times this arithmetic). NaN where JᵀWJ is singular
        to rounding (e.g. every point at one pixel: pitch and roll trade), as LU's zero pivot
        gave: the caller refuses a NaN attitude."""
        r, J = lin(t)
        a = jnp.sum(w * J[:, 0] * J[:, 0]) + 1e-12
        b = jnp.sum(w * J[:, 0] * J[:, 1])
        c = jnp.sum(w * J[:, 1] * J[:, 1]) + 1e-12
        g = jnp.stack([jnp.sum(w * J[:, 0] * r), jnp.sum(w * J[:, 1] * r)])
        det = a * c - b * b
        det = jnp.where(det > 1e-10 * a * c, det, jnp.nan)
        return jnp.array([[c, -b], [-b, a]]) / det, g, r

    t = jnp.stack([theta0, phi0])
    for _ in range(4):
        inv, g, _ = normal(t)
        t = t - (inv * g).sum(1)
    inv, _, r = normal(t)
    n = jnp.sum(w > 0)
    s2 = jnp.sum(w * r * r) / jnp.maximum(n - 2, 1)
    cov = inv * jnp.maximum(s2, 1.0)
    rms = jnp.sqrt(jnp.sum(w * r * r) / jnp.maximum(jnp.sum(w), 1e-30))
    # one (4, 2) array (one transfer back): [pitch, roll], cov (2 rows), [rms, rms]
    return jnp.concatenate([t[None], cov, jnp.stack([rms, rms])[None]])


def attitude_from_horizon(cam: Camera, q_px, sigma_px, *, pitch0_rad=0.0, roll0_rad=0.0):
    """Ship pitch and roll (rad) that put ``cam``'s horizon through the points ``q_px``.

    SYNOPSIS
        pitch, roll, cov, rms_px = attitude_from_horizon(cam, q_px, sigma_px)   # (N, 2), (N,)

    ARGUMENTS
        cam: the calibrated camera (its nominal attitude is the zero of pitch and roll).
        q_px: (N, 2) horizon points of one frame, pixels; N ≤ N_POINTS (extra points are thinned).
        sigma_px: (N,) 1-σ of each point's v, pixels (weights are 1/σ²).
        pitch0_rad, roll0_rad: starting attitude (e.g. the previous frame's).
    RETURNED VALUE
        (pitch_rad, roll_rad, cov (2×2 rad², pitch then roll), rms_px of the weighted residuals).
        The covariance is scaled by max(1, χ²/dof): a poor fit (a wrong horizon) widens it.
    """
    q = np.asarray(q_px, float).reshape(-1, 2)
    s = np.asarray(sigma_px, float).reshape(-1)
    if len(q) < 3:
        raise ValueError(f"need at least 3 horizon points, got {len(q)}")
    if len(q) > N_POINTS:
        keep = np.linspace(0, len(q) - 1, N_POINTS).round().astype(int)
        q, s = q[keep], s[keep]
    w = pad_to(1.0 / np.maximum(s, 1e-3) ** 2, N_POINTS, 0.0)
    q = pad_rows(q, N_POINTS)
    # numpy arguments: the jitted function converts them faster than jnp.asarray would
    out = np.asarray(_solve(cam, q, w, np.float64(pitch0_rad), np.float64(roll0_rad)))
    return float(out[0, 0]), float(out[0, 1]), out[1:3].copy(), float(out[3, 0])
