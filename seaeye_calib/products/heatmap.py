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

How the whole image is computed fast (``compute_products``), and exactly:

1. Knot stage (one small XLA computation): the exact ray (``lens.unproject_xy``'s full iterations)
   at knots every 8 px of the pixel-corner lattice, with the margins by which its validity tests
   pass there; the same at every knot cell's centre, where the refinement below is checked
   against it; σ's smooth fields (below) at the knots.
2. Pixel stage (one XLA computation, a loop over blocks of 8 rows so that every intermediate stays
   in the cache): per pixel centre and per pixel corner the ray is refined from a cubic (4×4
   knot) interpolation of the knots' rays by one Newton step of the lens equation (+ one chord
   step when the knot check shows Newton alone is not yet at rounding): the seed is good to
   ~1e-5 … 1e-3 px, Newton squares that, so the ray is the exact one (tests: ≤ 1e-12 relative in
   range, against the exact chain at every pixel).
3. Range, its partials and the bearing in closed form from the level-frame ray, without the
   depression angle: sin δ and cos δ are ratios of the ray's components, s = R asin(P_x / R) by its
   (short, exact to rounding) series since the central angle is at most the dip.
4. σ as ``range_sigma_map``: the smooth ∂δ/∂p exact at the knots (cubic interpolation in between),
   the steep ∂s/∂δ, ∂s/∂h, ∂s/∂k exact per pixel (closed forms).
5. Near / far from the one (H+1)×(W+1) corner grid, its rows shared between neighbouring blocks.
6. Blocks of rows whose every knot is well above the horizon (two knot steps of depression) get
   only their bearing computed: range, near, far and σ are NaN there by definition.

The fast path is taken only where it gives the exact path's answer: every knot and knot-cell
centre must pass the exact unprojection's tests with margin (converged to < 1e-6 px, clear of the
lens fold, invertible), and the refinement must reproduce the exact ray at every cell centre to
< 1e-9 px. Otherwise — a lens whose fold or non-converged region reaches into the image, or knots
too sparse for the lens — the products come from the exact per-pixel maps (``_exact_products``).

Performance notes (XLA:CPU): XLA makes one loop per output array and recomputes in each what the
outputs share, so every stage returns one array (complex128 to carry two values) behind an
optimization barrier; arrays above ~32 MB are fresh pages from the OS on every call (glibc's mmap
threshold), whose first-touch faults here cost more than the products: each product is its own
(H, W) buffer.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import threading
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry import earth, lens
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import check_names, get_params, with_params
from seaeye_calib.nav.geodesy import wrap180
from seaeye_calib.products.bearing_model import (BearingModel, fit_bearing_model, fit_bearing_samples,
                                                 measure_on_map, offset_for)


@dataclass
class Products:
    """The H×W float32 product arrays and what produced them.

    The arrays are read-only (views of the computation's buffers; copy one to modify it).
    """

    range_m: np.ndarray
    range_near_m: np.ndarray
    range_far_m: np.ndarray
    range_sigma_m: np.ndarray
    bearing_deg: np.ndarray
    notes: list[str] = field(default_factory=list)
    bearing_model: BearingModel | None = None   # when asked for (``compute_products``)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"range_m": self.range_m, "range_near_m": self.range_near_m, "range_far_m": self.range_far_m,
                "range_sigma_m": self.range_sigma_m, "bearing_deg": self.bearing_deg}


# ------------------------------------------------------------------------------------------------
# The exact per-pixel maps (the reference, and the path for lenses the fast path does not accept)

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
            f32(jnp.where(above, jnp.nan, far)), _half_open(f32(jnp.rad2deg(az))), dep)


def _half_open(bearing_deg):
    """Bearings in (−180°, 180°]: float32 rounds one within 3e-7° of −180° to −180.0 itself."""
    return jnp.where(bearing_deg == -180.0, jnp.asarray(180.0, bearing_deg.dtype), bearing_deg)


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
    if len(knots) == 1:   # a one-pixel-wide (or tall) image: its one knot is every pixel's value
        return np.ones((n_out, 1))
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

    (``compute_products`` evaluates the same factorisation inside its one XLA computation; this is
    the stand-alone form, used on the exact path.)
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


def _exact_products(cam: Camera, covariance: dict | None):
    s, near, far, b, dep = _range_bearing_maps(cam)
    sig = None
    if covariance is not None:
        sig = range_sigma_map(cam, covariance, depression=dep)
        sig[~np.isfinite(np.asarray(s))] = np.nan
    return s, near, far, b, sig


# ------------------------------------------------------------------------------------------------
# The fast path: knots + refinement + closed forms

_STEP = 8                 # knot spacing (px)
_KNOT_STEP_PX = 1e-6      # at every knot the exact unprojection's last step must be below this …
_KNOT_FOLD_MARGIN = 1e-3  # … its ray this far (relative) inside the fold radius …
_KNOT_DET_MIN = 1e-3      # … and its lens Jacobian this clearly invertible
_CELL_STEP_PX = 1e-6      # at every knot cell's centre the Newton step's error (≈ the chord step) …
_CELL_ERR_PX = 1e-9       # … and its distance from the exact ray must be below these (px)
_CELL_NEWTON_PX = 1e-11   # the Newton step alone suffices where it is this close to the exact ray
_ASIN_COEFS = tuple(math.comb(2 * n, n) / (4 ** n * (2 * n + 1)) for n in range(12))  # asin(z)/z in z²


def _n_knots(n: int) -> int:
    """Knot intervals K along an axis of n pixels: knots k = 0 … K at −0.5 + 8k span every pixel
    corner (−0.5 … n − 0.5) and centre; the last one lies less than 8 px past the image."""
    return (n - 1) // _STEP + 1


def _cubic_weights(t) -> np.ndarray:
    """(len(t), 4) cubic Lagrange weights on the knots −1, 0, 1, 2 for fractions t ∈ [0, 1] of
    interval [0, 1]. Error O(h⁴ f⁗): ~1e-3 … 1e-4 of the bilinear one on these smooth fields."""
    t = np.asarray(t, float)[:, None]
    nodes = np.arange(-1.0, 3.0)
    w = np.ones((t.shape[0], 4))
    for m in range(4):
        for l in range(4):
            if l != m:
                w[:, m] *= (t[:, 0] - nodes[l]) / (nodes[m] - nodes[l])
    return w


def _ghosts(f, axis: int):
    """Knots 0 … K along ``axis`` → one ghost knot before, two after: the cubic through the first
    (last) four knots extrapolated, so that the centred 4-knot stencil of an end interval is that
    one-sided cubic (the second trailing ghost only serves intervals past the image)."""
    f = jnp.moveaxis(f, axis, 0)
    lo = 4.0 * f[0] - 6.0 * f[1] + 4.0 * f[2] - f[3]
    hi = 4.0 * f[-1] - 6.0 * f[-2] + 4.0 * f[-3] - f[-4]
    return jnp.moveaxis(jnp.concatenate([lo[None], f, hi[None], hi[None]], 0), 0, axis)


def _interp_lattice(g, n: int, offset: float):
    """Ghost-padded knot rows ``g`` (..., K + 4) → (..., n) at the lattice points i = 0 … n − 1, point i
    at fraction (i % 8 + offset) / 8 of knot interval i // 8 (intervals 0 … K)."""
    w = _cubic_weights((np.arange(_STEP) + offset) / _STEP)
    k1 = g.shape[-1] - 3
    out = sum(g[..., m:m + k1, None] * w[:, m] for m in range(4))
    return out.reshape(*g.shape[:-1], k1 * _STEP)[..., :n]


def _range_closed_form(lx, ly, lz, height, r_eff, n_asin: int, partials: bool):
    """Range (m) of an unnormalised level-frame ray (lx, ly, lz), +inf where it misses the sea.

    The ray from C = (0, R + h) meets the sphere at τ = c / ((R + h) lz + √((R + h)² lz² − |l|² c)),
    c = 2Rh + h² (the stable root; τ in metres per unit of l), at P_x = τ ρ, ρ = √(lx² + ly²), and
    s = R asin(P_x / R) (the series: P_x / R = sin φ ≤ sin of the dip). The same numbers as
    ``earth.range_of_depression`` (sin δ = lz / |l|, cos δ = ρ / |l|), without the angles.
    With ``partials`` (True, or which of (∂s/∂h, ∂s/∂R) are wanted) also ∂s/∂δ, ∂s/∂h, ∂s/∂R at
    fixed depression (None for the ones not wanted): ∂s/∂δ = −τ |l|² R / q,
    ∂s/∂h = R ρ / q (q the square root above; the grazing angle), ∂s/∂R by implicit
    differentiation of δ(s; h, R) = atan2(h + R(1 − cos φ), R sin φ).
    """
    rh = r_eff + height
    c = 2.0 * r_eff * height + height * height
    rho2 = lx * lx + ly * ly
    n2 = rho2 + lz * lz
    disc = (rh * lz) ** 2 - n2 * c
    hits = (disc > 0.0) & (lz > 0.0)
    q = jnp.sqrt(jnp.where(hits, disc, 1.0))
    g = 1.0 / (rh * lz + q)
    rho = jnp.sqrt(rho2)
    px = c * g * rho
    z2 = px * px * (1.0 / (r_eff * r_eff))
    ser = _ASIN_COEFS[n_asin - 1]
    for i in range(n_asin - 2, -1, -1):
        ser = _ASIN_COEFS[i] + z2 * ser
    s = jnp.where(hits, px * ser, jnp.inf)
    if not partials:
        return s
    want_h, want_r = (True, True) if partials is True else partials
    iq = 1.0 / q
    tau = c * g
    s_dep = -tau * n2 * r_eff * iq
    s_h = r_eff * rho * iq if want_h else None
    s_r = None
    if want_r:
        nn = tau * lz                       # h + R (1 − cos φ)
        py = rh - nn                        # R cos φ
        phi = s * (1.0 / r_eff)
        n_r = (nn - height - phi * px) * (1.0 / r_eff)
        d_r = (px - phi * py) * (1.0 / r_eff)
        s_r = (px * n_r - nn * d_r) * r_eff * iq * (rh * lz + q) * (1.0 / c)
    return s, s_dep, s_h, s_r


def _knot_grid(w: int, h: int):
    k_u, k_v = _n_knots(w), _n_knots(h)
    return (k_u, k_v, jnp.asarray(-0.5 + _STEP * np.arange(k_u + 1.0))[None, :],
            jnp.asarray(-0.5 + _STEP * np.arange(k_v + 1.0))[:, None])


@functools.partial(jax.jit, static_argnames=("names",))
def _knot_stage(cam: Camera, names: tuple | None, cov):
    """The knots: exact rays, σ's smooth fields, and whether the refinement may be used.

    RETURNED VALUE
        kx, ky: the exact normalised rays at the knots (K_v + 1, K_u + 1);
        sigma_fields: aᵀΣa and (Σa)_h, (Σa)_k for the sea parameters the covariance has (a = ∂δ/∂p),
            at the knots ([] without a covariance);
        accept: every knot and knot-cell centre passes the exact unprojection's tests with margin,
            and the refinement (Newton + chord) at the cell centres is that exact ray to < 1e-9 px;
        sky_rows: how many blocks of 8 rows at the top and at the bottom of the image have every
            ray certainly above the horizon;
        newton_alone: … and already the Newton step alone is that ray to < 1e-11 px (the chord
            step is then left out);
        knot_bearing: the exact bearing (deg) at the knots, and knot_sea: the knot's ray is below
            the horizon by a knot step (samples for the bearing model, fitted while the pixel stage
            runs).
    """
    w, h = cam.imagersize
    model = cam.lensmodel
    intr = cam.intrinsics
    fx, fy = intr[0], intr[1]
    k_u, k_v, KU, KV = _knot_grid(w, h)
    kx, ky, kr, r_fold, kdet, kstep = lens.unproject_xy_diagnostics(KU, KV, model, intr)
    accept = _passes(kx, ky, kr, r_fold, kdet, kstep)
    kx, ky = jnp.where(jnp.isfinite(kx), kx, 0.0), jnp.where(jnp.isfinite(ky), ky, 0.0)
    newton_alone = jnp.asarray(True)
    if model != "LENSMODEL_PINHOLE":
        # the refinement at the knot cells' centres (where the interpolated seed is worst) against the
        # exact unprojection there
        mu, mv = KU[:, :k_u] + 0.5 * _STEP, KV[:k_v] + 0.5 * _STEP
        ex, ey, er, _, edet, estep = lens.unproject_xy_diagnostics(mu, mv, model, intr)
        w_half = _cubic_weights([0.5])[0]
        cell = lambda g, n: sum(w_half[m] * jax.lax.slice_in_dim(g, m, m + n, axis=g.ndim - 1) for m in range(4))
        sx, sy = (cell(jnp.swapaxes(cell(_ghosts(_ghosts(f, 1), 0), k_u), 0, 1), k_v).T for f in (kx, ky))
        err = lambda x, y: jnp.sqrt(((x - ex) * fx) ** 2 + ((y - ey) * fy) ** 2)
        rx, ry, _, last = lens.unproject_xy_refine(sx, sy, mu, mv, model, intr, n_chord=1)
        accept &= _passes(ex, ey, er, r_fold, edet, estep)
        accept &= jnp.all((last < _CELL_STEP_PX) & (err(rx, ry) < _CELL_ERR_PX))
        rx, ry, _, _ = lens.unproject_xy_refine(sx, sy, mu, mv, model, intr, n_chord=0)
        newton_alone = jnp.all(err(rx, ry) < _CELL_NEWTON_PX)
    # blocks (knot intervals of v) whose every knot lies well above the horizon (by 2 knot steps of
    # depression): all their pixels and corners see the sky (range +inf → NaN); the pixel stage
    # computes only the bearing there
    rot = camgeom.R_level_cam(cam)
    lx, ly, lz = (rot[i, 0] * kx + rot[i, 1] * ky + rot[i, 2] for i in range(3))
    dep = jnp.arctan2(lz, jnp.sqrt(lx * lx + ly * ly))
    margin = 2.0 * _STEP / jnp.minimum(fx, fy)
    sky_knot = jnp.all(dep < camgeom.dip_rad(cam) - margin, axis=1)
    sky = (sky_knot[:-1] & sky_knot[1:]).astype(jnp.int32)
    n_top = jnp.sum(jnp.cumprod(sky))                               # leading sky blocks …
    sky_rows = jnp.stack([n_top, jnp.minimum(jnp.sum(jnp.cumprod(sky[::-1])), k_v - n_top)])   # … trailing
    sigma_fields = []
    if names is not None:
        # ∂δ/∂p at the knots (exact, forward mode) → aᵀΣa, (Σa)_h, (Σa)_k
        a = _knot_depression_jacobian(cam, names, kx, ky, KU, KV)
        sa = a @ cov
        idx = [names.index(n) for n in ("height", "refraction") if n in names]
        sigma_fields = [jnp.where(jnp.isfinite(f), f, 0.0) for f in [jnp.sum(sa * a, -1)] + [sa[..., i] for i in idx]]
    knot_bearing = jnp.degrees(jnp.arctan2(ly, lx))
    knot_sea = jnp.isfinite(dep) & (dep > camgeom.dip_rad(cam) + 0.5 * margin)
    return kx, ky, sigma_fields, sky_rows, accept, accept & newton_alone, knot_bearing, knot_sea


@functools.partial(jax.jit, static_argnames=("names", "n_asin", "n_chord"), donate_argnames=("bufs",))
def _pixel_stage(cam: Camera, names: tuple | None, cov, kx, ky, sigma_fields, sky_rows, bufs, n_asin: int,
                 n_chord: int = 1):
    """(range, near, far, bearing[, σ]) of every pixel, (H', W) arrays of the ``bufs``' dtype
    (float32; float64 for the tests; H' ≥ H rows), from the knot stage's rays and fields, written
    into ``bufs`` (donated; 4 or, with σ, 5 of them: ``_buffer_shape``)."""
    dtype = bufs[0].dtype
    w, h = cam.imagersize
    model = cam.lensmodel
    intr = cam.intrinsics
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    pinhole = model == "LENSMODEL_PINHOLE"
    k_u, k_v, _, _ = _knot_grid(w, h)
    # knot rows (with ghost rows) interpolated along u to the corner and centre columns
    ghosts = lambda f: _ghosts(_ghosts(f, 0), 1)
    fields_c = [_interp_lattice(ghosts(f), w + 1, 0.0) for f in (kx, ky)]
    fields_m = [_interp_lattice(ghosts(f), w, 0.5) for f in (kx, ky) + tuple(sigma_fields)]

    with_sigma = names is not None
    r_eff = cam.r_eff_m
    height = cam.height_m
    if with_sigma:
        ih = names.index("height") if "height" in names else None
        ik = names.index("refraction") if "refraction" in names else None
        dr_dk = r_eff / (1.0 - cam.refraction_k)   # ∂R_eff/∂k

        def variance(s_dep, s_h, s_r, f):
            """σ² = S_δ² aᵀΣa + 2 S_δ (S_h (Σa)_h + S_k (Σa)_k) + [S_h S_k] Σ_hk [S_h S_k]ᵀ."""
            var = s_dep * s_dep * f[0]
            f = f[1:]
            if ih is not None:
                var = var + s_h * (2.0 * s_dep * f[0] + s_h * cov[ih, ih])
                f = f[1:]
            if ik is not None:
                s_k = s_r * dr_dk
                var = var + s_k * (2.0 * s_dep * f[0] + s_k * cov[ik, ik])
                if ih is not None:
                    var = var + 2.0 * s_h * s_k * cov[ih, ik]
            return var

    rot = camgeom.R_level_cam(cam)
    uc = jnp.arange(w + 1, dtype=float)[None, :] - 0.5
    um = jnp.arange(w, dtype=float)[None, :]
    # block j (knot interval j of v): its corner rows 8j+1 … 8j+8 and centre rows 8j … 8j+7 interpolate
    # knot rows j − 1 … j + 2 (ghost-padded rows j … j + 3)
    wts_c = jnp.asarray(_cubic_weights((np.arange(_STEP) + 1.0) / _STEP))
    wts_m = jnp.asarray(_cubic_weights((np.arange(_STEP) + 0.5) / _STEP))

    # XLA makes one loop per output array and recomputes what outputs share; so each stage below
    # returns ONE array (a complex one for two values), materialised (block-sized, in the cache)
    barrier = jax.lax.optimization_barrier

    def ray(seeds, u, v):
        """The refined normalised ray x + iy of pixels (u, v)."""
        if pinhole:
            x, y = (u - cx) / fx, (v - cy) / fy
        else:
            x, y, _, _ = lens.unproject_xy_refine(seeds[0], seeds[1], u, v, model, intr, n_chord=n_chord)
        return barrier(jax.lax.complex(x, y))

    def level(z):
        x, y = jnp.real(z), jnp.imag(z)
        return (rot[0, 0] * x + rot[0, 1] * y + rot[0, 2], rot[1, 0] * x + rot[1, 1] * y + rot[1, 2],
                rot[2, 0] * x + rot[2, 1] * y + rot[2, 2])

    def v_interp(fields, j, wts):
        """(8, cols) block rows from the u-interpolated rows j … j + 3."""
        out = []
        for f in fields:   # (row-by-row dynamic indexing: XLA vectorises it, unlike a 4-row slice)
            out.append(sum(wts[:, m, None] * f[j + m][None, :] for m in range(4)))
        return out

    def block(crow, j):
        """Centre rows 8j … 8j+7 and corner rows 8j+1 … 8j+8 (row 8j is carried over) → rows
        8j … 8j+7 of every product."""
        v0 = (_STEP * j).astype(float)
        rows = jnp.arange(_STEP, dtype=float)[:, None]
        zc = ray(v_interp(fields_c, j, wts_c), uc, v0 + rows + 0.5)
        sc = barrier(_range_closed_form(*level(zc), height, r_eff, n_asin, False).astype(dtype))
        sc = jnp.concatenate([crow[None], sc], 0)
        f = v_interp(fields_m, j, wts_m)
        lx, ly, lz = level(ray(f[:2], um, v0 + rows))
        if with_sigma:
            want = (ih is not None, ik is not None)
            s, s_dep, s_h, s_r = _range_closed_form(lx, ly, lz, height, r_eff, n_asin, want)
            var = variance(s_dep, s_h, s_r, f[2:])
            sv = barrier(jax.lax.complex(s, var))
            s, var = jnp.real(sv), jnp.imag(sv)
        else:
            s = barrier(_range_closed_form(lx, ly, lz, height, r_eff, n_asin, False))
        az = jnp.arctan(ly / lx)
        az = jnp.where(lx < 0.0, az + jnp.where(jnp.signbit(ly), -jnp.pi, jnp.pi), az)   # atan2
        bearing = _half_open(barrier(az * (180.0 / jnp.pi)).astype(dtype))
        near = jnp.minimum(jnp.minimum(sc[:-1, :-1], sc[:-1, 1:]), jnp.minimum(sc[1:, :-1], sc[1:, 1:]))
        far = jnp.maximum(jnp.maximum(sc[:-1, :-1], sc[:-1, 1:]), jnp.maximum(sc[1:, :-1], sc[1:, 1:]))
        above = ~jnp.isfinite(s)
        nan = jnp.asarray(jnp.nan, dtype)
        out = [jnp.where(above, nan, s.astype(dtype)), jnp.where(above, nan, near),
               jnp.where(above, nan, far), bearing]
        if with_sigma:
            out.append(jnp.where(above, nan, jnp.sqrt(jnp.maximum(var, 0.0).astype(dtype))))
        return sc[-1], tuple(out)

    def sky_block(j):
        """A block above the horizon: only the bearing (range, near, far, σ: NaN)."""
        v0 = (_STEP * j).astype(float)
        rows = jnp.arange(_STEP, dtype=float)[:, None]
        lx, ly, _ = level(ray(v_interp(fields_m[:2], j, wts_m), um, v0 + rows))
        az = jnp.arctan(ly / lx)
        az = jnp.where(lx < 0.0, az + jnp.where(jnp.signbit(ly), -jnp.pi, jnp.pi), az)   # atan2
        bearing = _half_open(barrier(az * (180.0 / jnp.pi)).astype(dtype))
        nan = jnp.full((_STEP, w), jnp.nan, dtype)
        return [nan, nan, nan, bearing] + ([nan] if with_sigma else [])

    def corner_row_on_knot(j):
        """Corner row 8j: it lies on knot row j (row j + 1 of the ghost-padded rows)."""
        z = ray([jax.lax.dynamic_slice_in_dim(f, j + 1, 1, 0) for f in fields_c], uc,
                jnp.full((1, 1), -0.5) + (_STEP * j).astype(float))
        return _range_closed_form(*level(z), height, r_eff, n_asin, False).astype(dtype)[0]

    # each product written in place into its own (H', W) buffer (``bufs``, donated: the previous
    # call's memory, already paged in): the sky blocks at the top and bottom, then the others
    n_top, n_bottom = sky_rows[0], sky_rows[1]

    def write(outs, out, j):
        return tuple(jax.lax.dynamic_update_slice(o, u, (_STEP * j, 0)) for o, u in zip(outs, out))

    def sky_step(i, outs):
        j = jnp.where(i < n_top, i, k_v - n_bottom + (i - n_top))
        return write(outs, sky_block(j), j)

    def sea_step(j, carry):
        crow, outs = carry
        crow, out = block(crow, j)
        return crow, write(outs, out, j)

    outs = jax.lax.fori_loop(0, n_top + n_bottom, sky_step, tuple(bufs))
    _, outs = jax.lax.fori_loop(n_top, k_v - n_bottom, sea_step, (corner_row_on_knot(n_top), outs))
    return outs


def _buffer_shape(cam: Camera):
    w, h = cam.imagersize
    return (_STEP * _n_knots(h), w)


@functools.partial(jax.jit, static_argnames=("shape", "dtype", "n"))
def _new_buffers(shape, dtype, n):
    return tuple(jnp.zeros(shape, dtype) for _ in range(n))


class _BufferPool:
    """The output buffers of the last ``_pixel_stage`` call, handed to the next one (donated) once
    nothing refers to them any more: the products' numpy arrays are views of these buffers, and a
    view (or a view of a view) keeps a reference to its buffer, so a buffer is free exactly when
    the pool holds the only reference. Fresh buffers of this size are new pages from the OS on
    every call (above glibc's mmap threshold), whose first-touch faults cost more here than
    computing the products."""

    def __init__(self):
        self._lock = threading.Lock()
        self._bufs: dict = {}

    def take(self, shape, dtype, n):
        key = (shape, np.dtype(dtype).name, n)
        with self._lock:
            bufs = self._bufs.pop(key, None)
        # references: the tuple, ``a`` and getrefcount's argument; more means a live view
        if bufs is not None and all(sys.getrefcount(a) <= 3 and not a.is_deleted() for a in bufs):
            return bufs
        return _new_buffers(shape, dtype, n)

    def put(self, bufs):
        key = (bufs[0].shape, bufs[0].dtype.name, len(bufs))
        with self._lock:
            self._bufs[key] = tuple(bufs)

    def clear(self):
        with self._lock:
            self._bufs.clear()


_POOL = _BufferPool()


def release_buffers() -> None:
    """Let go of the memory ``compute_products`` keeps for its next call."""
    _POOL.clear()


def _fast_products(cam: Camera, names: tuple | None, cov, n_asin: int, dtype=jnp.float32, pool=None):
    """Both stages: ((range, near, far, bearing, σ or None) as (H', W) jax arrays, accept, knots).
    The pixel stage runs only when the knot stage accepts (else the outputs are None). ``knots``:
    the knot stage's (knot_bearing, knot_sea), jax arrays."""
    kx, ky, sigma_fields, sky_rows, accept, newton_alone, knot_bearing, knot_sea = _knot_stage(cam, names, cov)
    if not bool(accept):
        return (None,) * 5, False, None
    n = 5 if names is not None else 4
    shape = _buffer_shape(cam)
    bufs = pool.take(shape, dtype, n) if pool is not None else _new_buffers(shape, dtype, n)
    outs = _pixel_stage(cam, names, cov, kx, ky, sigma_fields, sky_rows, bufs, n_asin,
                        n_chord=0 if bool(newton_alone) else 1)
    if pool is not None:
        pool.put(outs)
    return tuple(outs) + ((None,) if n == 4 else ()), True, (knot_bearing, knot_sea)


def _knot_depression_jacobian(cam: Camera, names: tuple, x0, y0, u, v):
    """∂δ/∂p (rad per file unit) of the rays of pixels (u, v) whose exact normalised rays are
    (x0, y0): the implicit-function derivative of the lens inverse (one differentiable Newton step
    at the solution, as in ``lens.unproject_xy``) through the mount rotation to the depression."""
    model = cam.lensmodel
    x0, y0 = jax.lax.stop_gradient(x0), jax.lax.stop_gradient(y0)
    if model != "LENSMODEL_PINHOLE":
        _, _, ja, jb, jc = lens.distort_xy_model(x0, y0, model, jax.lax.stop_gradient(cam.intrinsics),
                                                 jacobian=True)
        idet = 1.0 / (ja * jc - jb * jb)

    def dep(p):
        c = with_params(cam, names, p)
        intr = c.intrinsics
        xn, yn = (u - intr[2]) / intr[0], (v - intr[3]) / intr[1]
        if model == "LENSMODEL_PINHOLE":
            x, y = xn + 0.0 * x0, yn + 0.0 * y0
        else:
            xd, yd = lens.distort_xy_model(x0, y0, model, intr)
            ex, ey = xd - xn, yd - yn
            x, y = x0 - (jc * ex - jb * ey) * idet, y0 - (ja * ey - jb * ex) * idet
        rot = camgeom.R_level_cam(c)
        lx = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2]
        ly = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2]
        lz = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2]
        return jnp.arctan2(lz, jnp.sqrt(lx * lx + ly * ly))

    return jax.jacfwd(dep)(get_params(cam, names))


def _passes(x, y, r, r_fold, det, step):
    """The exact unprojection's tests passed with margin at every sample."""
    return jnp.all(jnp.isfinite(x) & jnp.isfinite(y) & (step < _KNOT_STEP_PX)
                   & (r < r_fold * (1.0 - _KNOT_FOLD_MARGIN)) & (det > _KNOT_DET_MIN))


def _n_asin_terms(cam: Camera) -> int:
    """Terms of the asin(z)/z series that reach float64 rounding for every visible sea point:
    z = sin φ of the central angle φ ≤ the dip (the horizon is the farthest sea point seen).
    From host values: no device dispatch on the per-call path."""
    h, k = float(np.asarray(cam.height_m)), float(np.asarray(cam.refraction_k))
    r = float(np.asarray(cam.earth_radius_m)) / (1.0 - k)
    z2 = np.sin(min(math.atan2(math.sqrt(2.0 * r * h + h * h), r) * 1.01, 1.0)) ** 2
    for n in range(1, len(_ASIN_COEFS)):
        if _ASIN_COEFS[n] * z2 ** n < 1e-18:
            return n
    return len(_ASIN_COEFS)


def compute_products(cam: Camera, covariance: dict | None = None, *,
                     bearing_tolerance_deg: float | None = None) -> Products:
    """All per-pixel products of ``cam`` at its nominal attitude (ship level).

    The fast path (module docstring) when its checks pass, else the exact per-pixel maps: the same
    products either way (tests/test_export_fast.py). The arrays are read-only views of buffers that
    the next call reuses once nothing refers to them any more (``release_buffers`` lets them go).

    With ``bearing_tolerance_deg``, also the compact bearing model (``bearing_model.py``) with that
    target error, its stated errors measured over every sea pixel of the bearing map. On the fast
    path it is fitted to the knots' exact bearings while XLA computes the pixel stage.
    """
    w, h = cam.imagersize
    names, cov = None, None
    if covariance is not None:
        names = tuple(covariance["parameters"])
        check_names(list(names), cam.lensmodel)
        cov = np.asarray(covariance["matrix"], float)
    notes = []
    if covariance is None:
        notes.append("range_sigma_m is NaN everywhere: the camera has no covariance (run calibrate to get one)")
    accept, model = False, None
    if min(_n_knots(w), _n_knots(h)) >= 3:   # the cubic seeds need 4 knots per axis (≥ 17 px)
        outs, accept, knots = _fast_products(cam, names, cov, _n_asin_terms(cam), pool=_POOL)
        if accept and bearing_tolerance_deg is not None:
            # fitted on the host while XLA still computes the pixel stage (dispatched asynchronously)
            model = _fit_on_knots(cam, knots, bearing_tolerance_deg)
        if accept:   # numpy views of the (H', W) buffers, cut to H rows (no copy)
            s, near, far, b, sig = (None if o is None else np.asarray(o)[:h] for o in outs)
    if not accept:
        s, near, far, b, sig = (None if o is None else np.asarray(o) for o in _exact_products(cam, covariance))
    if sig is None:
        sig = _nan_image(h, w)
    if bearing_tolerance_deg is not None:
        sea = np.isfinite(s)
        try:
            if model is None:   # the exact path, or too few sea knots: fitted to samples of the map
                cx, cy = (float(c) for c in np.asarray(cam.intrinsics)[2:4])
                model = fit_bearing_model(b, sea, cx, cy, tolerance_deg=bearing_tolerance_deg)
            else:
                model = measure_on_map(model, b, sea)
        except ValueError as e:
            # no formula, the maps stand: a camera that sees (almost) no sea (at the sky, a few
            # pixels wide)
            model = None
            notes = list(notes) + [f"no compact bearing model: {e} "
                                   f"({int(np.count_nonzero(sea))} sea pixels); use bearing_deg"]
        if model is not None and not model.max_error_deg <= bearing_tolerance_deg:
            notes = list(notes) + [f"the compact bearing model misses its tolerance: max error "
                                   f"{model.max_error_deg:.3g}° (asked {bearing_tolerance_deg:g}°, degree "
                                   f"{model.degree}); where that matters use bearing_deg"]
    return Products(range_m=s, range_near_m=near, range_far_m=far, range_sigma_m=sig, bearing_deg=b, notes=notes,
                    bearing_model=model)


def _fit_on_knots(cam: Camera, knots, tolerance_deg: float) -> BearingModel | None:
    """The compact bearing model fitted to the knot stage's exact bearings at the knots that see
    the sea (no samples to gather from the map); None when fewer than 100 do. Its stated errors
    are those at the samples until ``measure_on_map`` measures them on the whole map."""
    w, h = cam.imagersize
    cx, cy = (float(c) for c in np.asarray(cam.intrinsics)[2:4])
    kb, ks = (np.asarray(k) for k in knots)
    ku, kv = -0.5 + _STEP * np.arange(kb.shape[1]), -0.5 + _STEP * np.arange(kb.shape[0])
    off = offset_for(kb[::4, ::4][ks[::4, ::4]])   # (a mean direction: every 4th knot each way tells it)
    rel = wrap180(kb - off) if off else kb
    # the knots are pixel corners: those on the image's outer edge (u = −½, W − ½) belong to it
    use = ks & (np.abs(rel) < 89.0) & (kv <= h - 0.5)[:, None] & (ku <= w - 0.5)[None, :]
    vi, ui = np.nonzero(use)
    if vi.size < 100:
        return None
    model = fit_bearing_samples(ku[ui], kv[vi], rel[vi, ui], cx, cy, w, h, tolerance_deg=tolerance_deg)
    return dataclasses.replace(model, offset_deg=off)


@functools.lru_cache(maxsize=4)
def _nan_image(h: int, w: int) -> np.ndarray:
    """A read-only H×W float32 NaN image, shared (σ without a covariance)."""
    a = np.full((h, w), np.nan, np.float32)
    a.flags.writeable = False
    return a
