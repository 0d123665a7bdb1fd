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
from seaeye_calib.geometry.camera import Camera

N_POINTS = 128  # horizon points per frame after padding (the detector samples 64 columns)


def _focal_px(cam: Camera):
    return jnp.sqrt(cam.intrinsics[0] * cam.intrinsics[1])


@jax.jit
def _solve(cam: Camera, q_px, w, theta0, phi0):
    f = _focal_px(cam)

    def res(x):
        return camgeom.horizon_elevation_residual_rad(cam, q_px, x[0], x[1]) * f

    x = jnp.stack([theta0, phi0])
    for _ in range(4):
        r = jnp.where(w > 0, res(x), 0.0)
        J = jnp.where((w > 0)[:, None], jax.jacfwd(res)(x), 0.0)
        A = J.T @ (w[:, None] * J) + 1e-12 * jnp.eye(2)
        x = x - jnp.linalg.solve(A, J.T @ (w * r))
    r = jnp.where(w > 0, res(x), 0.0)
    J = jnp.where((w > 0)[:, None], jax.jacfwd(res)(x), 0.0)
    A = J.T @ (w[:, None] * J) + 1e-12 * jnp.eye(2)
    n = jnp.sum(w > 0)
    s2 = jnp.sum(w * r * r) / jnp.maximum(n - 2, 1)
    cov = jnp.linalg.inv(A) * jnp.maximum(s2, 1.0)
    rms = jnp.sqrt(jnp.sum(w * r * r) / jnp.maximum(jnp.sum(w), 1e-30))
    return x, cov, rms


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
    pad = N_POINTS - len(q)
    w = np.concatenate([1.0 / np.maximum(s, 1e-3) ** 2, np.zeros(pad)])
    q = np.concatenate([q, np.repeat(q[:1], pad, 0)])
    x, cov, rms = _solve(cam, jnp.asarray(q), jnp.asarray(w), jnp.asarray(float(pitch0_rad)),
                         jnp.asarray(float(roll0_rad)))
    x = np.asarray(x)
    return float(x[0]), float(x[1]), np.asarray(cov), float(rms)
