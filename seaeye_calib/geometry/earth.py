"""The sea as a sphere seen from height h, with standard terrestrial refraction (DESIGN §4).

Refraction bends rays towards the Earth; it is modelled, as in geodesy, by straight rays over an
Earth of effective radius R_eff = R / (1 − k) (k ≈ 0.13 geodetic standard, 0.16 for the nautical
almanac's dip formula). All functions are pure JAX, broadcast over their arguments, and are
differentiable (gradient-safe at the horizon, where the range diverges).

Units: metres and radians. ``s`` is the distance along the sea surface from the point below the
camera (on the effective sphere, which is what AIS geodesic ranges are compared with).

Checked values (tests): h = 30 m gives dip 10.55′ and horizon 19.55 km with k = 0, dip 9.84′ and
horizon 20.96 km with k = 0.13.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

EARTH_RADIUS_M = 6_371_000.0
REFRACTION_K = 0.13


def effective_radius_m(radius_m=EARTH_RADIUS_M, refraction_k=REFRACTION_K):
    """R_eff = R / (1 − k)."""
    return radius_m / (1.0 - refraction_k)


def dip_rad(height_m, r_eff_m) -> Float[Array, "*b"]:
    """Dip of the horizon below the horizontal: cos δ_dip = R_eff / (R_eff + h)."""
    h = jnp.asarray(height_m, float)
    # acos near 1 loses digits; the equivalent atan form keeps them: tan δ = √(2Rh + h²) / R
    return jnp.arctan2(jnp.sqrt(2.0 * r_eff_m * h + h * h), r_eff_m)


def horizon_distance_m(height_m, r_eff_m) -> Float[Array, "*b"]:
    """Surface distance to the horizon: s_h = R_eff · δ_dip."""
    return r_eff_m * dip_rad(height_m, r_eff_m)


def depression_of_range(s_m, height_m, r_eff_m) -> Float[Array, "*b"]:
    """Depression below the horizontal (rad) of the sea point at surface distance s (m).

    δ(s) = atan2(R + h − R cos φ, R sin φ), φ = s / R   (≈ h/s + s/(2R)).
    Written with 1 − cos φ = 2 sin²(φ/2) to keep digits for small φ. For s beyond the horizon the
    value is that of the geometric line to a hidden point (below the dip); callers check visibility.
    """
    phi = jnp.asarray(s_m, float) / r_eff_m
    num = height_m + 2.0 * r_eff_m * jnp.sin(0.5 * phi) ** 2
    return jnp.arctan2(num, r_eff_m * jnp.sin(phi))


def range_of_depression(depression_rad, height_m, r_eff_m) -> Float[Array, "*b"]:
    """Surface distance s (m) at which a ray of depression δ (rad, > 0 down) meets the sea.

    With C = (0, R + h) and d = (cos δ, −sin δ) the first intersection with the sphere is at
    t = (2Rh + h²) / ((R + h) sin δ + √((R + h)² sin² δ − (2Rh + h²)))   (the stable root form),
    P = C + t d, s = R · atan2(P_x, P_y). Rays at or above the dip never meet the sea: s = +inf.
    """
    d = jnp.asarray(depression_rad, float)
    h = jnp.asarray(height_m, float)
    rh = r_eff_m + h
    c = 2.0 * r_eff_m * h + h * h
    sd = jnp.sin(d)
    disc = (rh * sd) ** 2 - c
    hits = (disc > 0.0) & (sd > 0.0)
    disc_safe = jnp.where(hits, disc, 1.0)
    t = c / (rh * jnp.where(hits, sd, 1.0) + jnp.sqrt(disc_safe))
    px = t * jnp.cos(d)
    py = rh - t * sd
    s = r_eff_m * jnp.arctan2(px, py)
    return jnp.where(hits, s, jnp.inf)
