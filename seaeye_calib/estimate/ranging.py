"""Waterline pixels → range, footprint interval, bearing and their 1-σ (pure JAX, no I/O).

For a waterline pixel (u, v) seen in a frame at ship attitude (θ, φ):

* range s and relative bearing b from ``geometry.camera.uv_to_range_bearing``;
* the footprint interval [s(u, v + ½), s(u, v − ½)]: the ranges of the pixel row's lower and upper
  edges (INTERFACES: range_near_m / range_far_m); the far edge is +inf when it reaches the horizon;
* σ² = g_pᵀ Σ_p g_p + g_xᵀ Σ_x g_x, where g_p are the derivatives by the calibrated parameters
  (Σ_p the camera file's covariance, file units) and g_x those by x = (u, v, θ, φ) with
  Σ_x = diag(σ_u², σ_v²) ⊕ Σ_attitude (the waterline's pixel σ and this frame's attitude σ from its
  horizon). The two sources are independent: the calibration is fixed before the run. σ_u and σ_v
  may have a share that a vessel keeps from frame to frame (``sigma_u_kept_px``: the box centre's
  offset from the hull centre; ``sigma_v_kept_px``: the waterline model's, e.g. a small hull's
  edge taken on the sea below it). σ is returned in two parts too: per frame
  (``range_sigma_frame_m``) and kept (``range_sigma_kept_m``: the calibration's and those pixel
  shares) — tracking averages the first down over frames, not the second.
* near the horizon, where s is far from linear in v, σ's v share is the half-width of
  [s(v + σ_v), s(v − σ_v)] instead of g_v σ_v (the far end bounded by the horizon's distance);
  the two parts stay linear, so σ² = σ_frame² + σ_kept² only where s is (below ~5 km).

All derivatives are forward-mode (few inputs, many points). Batches are padded to power-of-two
lengths so a run compiles a handful of shapes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import check_names, get_params, with_params
from seaeye_calib.jaxconfig import padded_length


@dataclass(frozen=True)
class Ranged:
    """Per-point results, numpy arrays of shape (N,). Ranges in m, bearings and σ in degrees."""

    range_m: np.ndarray
    range_near_m: np.ndarray
    range_far_m: np.ndarray
    range_sigma_m: np.ndarray
    rel_bearing_deg: np.ndarray
    bearing_sigma_deg: np.ndarray
    range_sigma_frame_m: np.ndarray     # σ's two parts: per frame (waterline fit, attitude) …
    bearing_sigma_frame_deg: np.ndarray
    range_sigma_kept_m: np.ndarray      # … and what every frame of a vessel shares (calibration,
    bearing_sigma_kept_deg: np.ndarray  #     the kept shares of σ_u and σ_v)


def _s_b(cam, u, v, pitch, roll):
    s, az = camgeom.uv_to_range_bearing(cam, u, v, pitch, roll)
    return s, jnp.rad2deg(az)


@functools.partial(jax.jit, static_argnames=("names",))
def _range_points(cam: Camera, x, att, names, p_cov):
    """x (6, M): u, v, σ_u, σ_v and the kept σ_u, σ_v of each point; att (2, 3): pitch then roll
    (rad) in column 0, their covariance in columns 1–2 (as ``range_points``'s arguments)."""
    u, v, sig_u, sig_v, sig_u_kept, sig_v_kept = x
    pitch, roll, att_cov = att[0, 0], att[1, 0], att[:, 1:]
    n = u.shape[0]
    # the footprint's edges v ± ½, and the waterline σ_v lower and higher, in one evaluation
    sig_v_all = jnp.sqrt(sig_v ** 2 + sig_v_kept ** 2)
    edge, _ = _s_b(cam, jnp.tile(u, 4), jnp.concatenate([v + 0.5, v - 0.5, v + sig_v_all, v - sig_v_all]), pitch, roll)
    near, far, s_down, s_up = edge[:n], edge[n:2 * n], edge[2 * n:3 * n], edge[3 * n:]

    # the value and its derivatives by (u, v, θ, φ): one forward pass per input, all points at
    # once, the value computed once (not again per input)
    def by_x(x):
        return _s_b(cam, u + x[0], v + x[1], pitch + x[2], roll + x[3])

    z = jnp.zeros(4)
    (s, b), (js, jb) = jax.vmap(lambda t: jax.jvp(by_x, (z,), (t,)), out_axes=(None, 0))(jnp.eye(4))
    js, jb = js.T, jb.T  # (N, 4)
    var_pix_s = (js[:, 0] * sig_u) ** 2 + (js[:, 1] * sig_v) ** 2
    var_pix_b = (jb[:, 0] * sig_u) ** 2 + (jb[:, 1] * sig_v) ** 2
    var_att_s = jnp.einsum("ni,ij,nj->n", js[:, 2:], att_cov, js[:, 2:])
    var_att_b = jnp.einsum("ni,ij,nj->n", jb[:, 2:], att_cov, jb[:, 2:])
    var_frame_s, var_frame_b = var_pix_s + var_att_s, var_pix_b + var_att_b
    var_kept_s = (js[:, 0] * sig_u_kept) ** 2 + (js[:, 1] * sig_v_kept) ** 2
    var_kept_b = (jb[:, 0] * sig_u_kept) ** 2 + (jb[:, 1] * sig_v_kept) ** 2
    if names:
        p0 = get_params(cam, list(names))

        def by_p(p):
            return _s_b(with_params(cam, list(names), p), u, v, pitch, roll)

        ps, pb = jax.jacfwd(by_p)(p0)  # (N, P)
        var_kept_s = var_kept_s + jnp.einsum("ni,ij,nj->n", ps, p_cov, ps)
        var_kept_b = var_kept_b + jnp.einsum("ni,ij,nj->n", pb, p_cov, pb)
    # Near the horizon s grows as 1/depth: σ_v up moves the range much farther than the slope says
    # (beyond 10 km the errors were 1.6–1.7 slope-σ, the truth mostly farther). In σ the v share is
    # the half-width of [s(v + σ_v), s(v − σ_v)] (the slope × σ_v far from the horizon), its far
    # end bounded by the horizon's distance (a waterline is not beyond it). The two parts stay the
    # slope's: the tracks turn them back into the pixel's angle (depression), which is linear.
    s_h = camgeom.horizon_distance_m(cam)
    half = 0.5 * (jnp.where(jnp.isfinite(s_up) & (s_up < s_h), s_up, s_h) - s_down)
    slope_v = (js[:, 1] * sig_v_all) ** 2
    var_s = var_frame_s + var_kept_s + jnp.where(jnp.isfinite(half), half ** 2 - slope_v, 0.0)
    var_b = var_frame_b + var_kept_b
    ok = jnp.isfinite(s)
    nan = jnp.nan
    sd = lambda var: jnp.sqrt(jnp.maximum(var, 0.0))
    # one (10, N) array: one transfer back to numpy instead of ten
    return jnp.stack([jnp.where(ok, s, nan), jnp.where(ok, near, nan), jnp.where(ok, far, nan),
                      jnp.where(ok, sd(var_s), nan), b, sd(var_b), jnp.where(ok, sd(var_frame_s), nan), sd(var_frame_b),
                      jnp.where(ok, sd(var_kept_s), nan), sd(var_kept_b)])


def range_points(cam: Camera, u, v, *, sigma_u_px=0.5, sigma_v_px=0.3, sigma_u_kept_px=0.0, sigma_v_kept_px=0.0,
                 pitch_rad=0.0, roll_rad=0.0, attitude_cov=None, covariance: dict | None = None) -> Ranged:
    """Range, footprint interval, bearing and 1-σ of waterline pixels of one frame.

    ARGUMENTS
        cam: calibrated camera; (u, v): (N,) waterline pixels; sigma_u_px, sigma_v_px: their 1-σ,
        scalars or (N,); sigma_u_kept_px, sigma_v_kept_px: further 1-σ of u and v that the vessel
        keeps from frame to frame (in σ and in its kept part); pitch_rad, roll_rad: the frame's
        ship attitude; attitude_cov: its 2×2 covariance (rad², pitch then roll) or None;
        covariance: the camera file's parameter covariance {"parameters", "matrix"} or None (then
        calibration σ is left out).
    RETURNED VALUE
        ``Ranged``. NaN range (and interval, σ) for pixels at or above the horizon; the bearing is
        defined wherever the lens is.
    """
    u = np.atleast_1d(np.asarray(u, float))
    v = np.atleast_1d(np.asarray(v, float))
    n = len(u)
    m = padded_length(n, 8)

    # numpy arguments, and few of them: the jitted function takes numpy arrays as they are, while
    # building JAX arrays here first (jnp.asarray, jnp.zeros) costs more than the whole
    # computation, and every argument has its own cost in the call (the six per-point arrays and
    # three of the attitude, packed here into two, took ~0.1 ms of a 0.3 ms call). Padding: v on
    # the image's bottom row (on the sea)
    x = np.zeros((6, m))
    x[1, n:] = cam.imagersize[1] - 1.0
    x[0, :n], x[1, :n] = u, v
    x[2, :n], x[3, :n], x[4, :n], x[5, :n] = sigma_u_px, sigma_v_px, sigma_u_kept_px, sigma_v_kept_px
    att = np.zeros((2, 3))
    att[:, 0] = pitch_rad, roll_rad
    if attitude_cov is not None:
        att[:, 1:] = attitude_cov
    names, p_cov = (), _NO_COV
    if covariance is not None:
        names = tuple(covariance["parameters"])
        _check_names(names, cam.lensmodel)
        p_cov = np.asarray(covariance["matrix"], float)
    return Ranged(*np.asarray(_range_points(cam, x, att, names, p_cov))[:, :n])


_NO_COV = np.zeros((0, 0))


@functools.lru_cache(maxsize=32)
def _check_names(names: tuple, lensmodel: str) -> None:
    """``check_names``, once per (names, lens model): it raises or returns None."""
    check_names(list(names), lensmodel)
