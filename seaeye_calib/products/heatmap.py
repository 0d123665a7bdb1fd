"""Per-pixel range and bearing products of a camera at its nominal attitude (DESIGN §7).

For every pixel (u, v) of the W×H image:

* ``range_m``: surface range of the sea point the pixel's centre looks at; NaN at and above the
  horizon and outside the lens's valid region;
* ``range_near_m`` / ``range_far_m``: the range interval of the pixel's footprint, the min / max of
  the range at its four corners (u ± ½, v ± ½). ``range_far_m`` is +inf for pixels whose footprint
  reaches the horizon (the pixel sees to the horizon: its far range is unbounded), NaN where the
  centre is above the horizon;
* ``range_sigma_m``: 1-σ of the range from the camera's parameter covariance,
  σ² = gᵀ Σ g with g = ∂range/∂parameters (forward-mode autodiff); NaN when the camera has no
  covariance;
* ``bearing_deg``: relative bearing of the pixel's ray (clockwise from the bow), for every valid
  pixel (above the horizon too).

Everything is computed in float64 and stored as float32.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry import earth
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import check_names, get_params, with_params


@dataclass
class Products:
    """The H×W float32 product arrays and what produced them."""

    range_m: np.ndarray
    range_near_m: np.ndarray
    range_far_m: np.ndarray
    range_sigma_m: np.ndarray
    bearing_deg: np.ndarray
    notes: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"range_m": self.range_m, "range_near_m": self.range_near_m, "range_far_m": self.range_far_m,
                "range_sigma_m": self.range_sigma_m, "bearing_deg": self.bearing_deg}


@jax.jit
def _range_bearing_maps(cam: Camera):
    """Range, near, far, bearing (float32) and the rays' depression (float64, for σ) of every pixel."""
    w, h = cam.imagersize
    u = jnp.arange(w, dtype=float)[None, :]
    v = jnp.arange(h, dtype=float)[:, None]
    az, dep = camgeom.uv_to_azimuth_depression(cam, u, v)
    s = earth.range_of_depression(dep, cam.height_m, cam.r_eff_m)
    s = jnp.where(jnp.isnan(dep), jnp.nan, s)
    sc, _ = camgeom.uv_to_range_bearing(cam, jnp.arange(w + 1, dtype=float)[None, :] - 0.5,
                                        jnp.arange(h + 1, dtype=float)[:, None] - 0.5)
    # NaN-propagating min/max: a corner without a ray makes the interval unknown
    near = jnp.minimum(jnp.minimum(sc[:-1, :-1], sc[:-1, 1:]), jnp.minimum(sc[1:, :-1], sc[1:, 1:]))
    far = jnp.maximum(jnp.maximum(sc[:-1, :-1], sc[:-1, 1:]), jnp.maximum(sc[1:, :-1], sc[1:, 1:]))
    above = ~jnp.isfinite(s)
    f32 = lambda a: a.astype(jnp.float32)
    return (f32(jnp.where(above, jnp.nan, s)), f32(jnp.where(above, jnp.nan, near)),
            f32(jnp.where(above, jnp.nan, far)), f32(jnp.rad2deg(az)), dep)


def range_bearing_sigma(cam: Camera, covariance: dict, q_px, ship_pitch_rad=0.0, ship_roll_rad=0.0):
    """1-σ of range (m) and of relative bearing (deg) at pixels, from a parameter covariance.

    ``covariance``: ``{"parameters": [names], "matrix": Σ}`` in file units (geometry/parameters.py).
    σ² = gᵀ Σ g, g the forward-mode derivative of range (bearing) by the parameters at ``q_px``.
    Range σ is NaN where the range is not finite (at or above the horizon, outside the lens).
    """
    names = list(covariance["parameters"])
    check_names(names, cam.lensmodel)
    sigma = jnp.asarray(covariance["matrix"], float)
    p0 = get_params(cam, names)
    q = jnp.asarray(q_px, float)

    def f(p):
        s, az = camgeom.pixel_to_range_bearing(with_params(cam, names, p), q, ship_pitch_rad, ship_roll_rad)
        return s, jnp.rad2deg(az)

    # one forward-mode pass per parameter: cheaper than reverse mode for many pixels, few parameters
    jac_s, jac_b = jax.jacfwd(f)(p0)  # (..., P)
    var_s = jnp.einsum("...i,ij,...j->...", jac_s, sigma, jac_s)
    var_b = jnp.einsum("...i,ij,...j->...", jac_b, sigma, jac_b)
    s0, _ = f(p0)
    sig_s = jnp.where(jnp.isfinite(s0), jnp.sqrt(jnp.maximum(var_s, 0.0)), jnp.nan)
    return sig_s, jnp.sqrt(jnp.maximum(var_b, 0.0))




def _interp_matrix(n_out: int, knots: np.ndarray) -> np.ndarray:
    """(n_out, len(knots)) weights of linear interpolation from values at ``knots`` to 0 … n_out−1."""
    x = np.arange(n_out, dtype=float)
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2)
    t = (x - knots[i]) / (knots[i + 1] - knots[i])
    m = np.zeros((n_out, len(knots)))
    m[np.arange(n_out), i] = 1.0 - t
    m[np.arange(n_out), i + 1] = t
    return m


def _knots(n: int, step: int) -> np.ndarray:
    k = np.arange(0, n, step, dtype=float)
    return k if k[-1] == n - 1 else np.append(k, n - 1.0)


def range_sigma_map(cam: Camera, covariance: dict, *, step_px: int = 8, depression=None) -> np.ndarray:
    """H×W range 1-σ (m), by exact propagation factored through the ray depression.

    The range is s = S(δ(q; p), h, k): the parameters reach it through the depression δ of the
    pixel's ray (lens and mount) and through the height and refraction (the sea). So
    g = ∂s/∂p = S_δ · ∂δ/∂p + S_h e_height + S_k e_refraction, and

        σ² = S_δ² (aᵀΣa) + 2 S_δ (S_h (Σa)_h + S_k (Σa)_k) + [S_h S_k] Σ_hk [S_h S_k]ᵀ,   a = ∂δ/∂p.

    a varies smoothly over the image (it is a property of the ray, not of where it meets the sea), so
    aᵀΣa and (Σa)_h, (Σa)_k are computed exactly on a grid every ``step_px`` pixels and interpolated
    bilinearly; S_δ, S_h, S_k — which carry all of the range's steep growth towards the horizon —
    are exact at every pixel. Tests compare with the per-pixel exact propagation.
    """
    names = list(covariance["parameters"])
    check_names(names, cam.lensmodel)
    S = np.asarray(covariance["matrix"], float)
    w, h = cam.imagersize
    ku, kv = _knots(w, step_px), _knots(h, step_px)
    p0 = get_params(cam, names)

    uu, vv = np.meshgrid(ku, kv)
    a = np.asarray(_depression_jacobian(cam, tuple(names), p0, jnp.asarray(uu), jnp.asarray(vv)))  # (hc, wc, P)
    Sa = a @ S
    fields = [np.einsum("...i,...i->...", Sa, a)]
    for n in ("height", "refraction"):
        fields.append(Sa[..., names.index(n)] if n in names else np.zeros(a.shape[:2]))
    mu, mv = _interp_matrix(w, ku), _interp_matrix(h, kv)
    A, Bh, Bk = (mv @ f @ mu.T for f in fields)

    if depression is None:
        depression = _range_bearing_maps(cam)[-1]
    Sd, Sh, Sk = (np.asarray(x) for x in _range_partials(cam, depression))
    ih = names.index("height") if "height" in names else None
    ik = names.index("refraction") if "refraction" in names else None
    var = Sd * Sd * A + 2.0 * Sd * (Sh * Bh + Sk * Bk)
    if ih is not None:
        var += Sh * Sh * S[ih, ih]
    if ik is not None:
        var += Sk * Sk * S[ik, ik]
    if ih is not None and ik is not None:
        var += 2.0 * Sh * Sk * S[ih, ik]
    return np.sqrt(np.maximum(var, 0.0)).astype(np.float32)


@functools.partial(jax.jit, static_argnames=("names",))
def _depression_jacobian(cam: Camera, names: tuple, p0, u, v):
    """∂δ/∂p (rad per file unit) of the rays of pixels (u, v)."""
    def dep(p):
        return camgeom.pixel_to_azimuth_depression(with_params(cam, names, p), jnp.stack([u, v], -1))[1]
    return jax.jacfwd(dep)(p0)


@jax.jit
def _range_partials(cam: Camera, dep):
    """∂s/∂δ, ∂s/∂height (m/m) and ∂s/∂refraction_k at fixed depression, per pixel."""
    def s(d, hh, k):
        return earth.range_of_depression(d, hh, earth.effective_radius_m(cam.earth_radius_m, k))

    ones = jnp.ones_like(dep)
    h0, k0 = cam.height_m * ones, cam.refraction_k * ones
    sd = jax.jvp(lambda d: s(d, h0, k0), (dep,), (ones,))[1]
    sh = jax.jvp(lambda hh: s(dep, hh, k0), (h0,), (ones,))[1]
    sk = jax.jvp(lambda k: s(dep, h0, k), (k0,), (ones,))[1]
    return sd, sh, sk


def compute_products(cam: Camera, covariance: dict | None = None) -> Products:
    """All per-pixel products of ``cam`` at its nominal attitude (ship level)."""
    w, h = cam.imagersize
    s, near, far, b, dep = _range_bearing_maps(cam)
    notes = []
    if covariance is None:
        sig = np.full((h, w), np.nan, np.float32)
        notes.append("range_sigma_m is NaN everywhere: the camera has no covariance (run calibrate to get one)")
    else:
        sig = range_sigma_map(cam, covariance, depression=dep)
        sig[~np.isfinite(np.asarray(s))] = np.nan
    return Products(range_m=np.asarray(s), range_near_m=np.asarray(near), range_far_m=np.asarray(far),
                    range_sigma_m=sig, bearing_deg=np.asarray(b), notes=notes)
