"""NumPy mirrors of the geometry core, for the per-pixel and per-vertex work of the renderer.

The renderer evaluates the sea and the vessels for every pixel of every frame; calling the JAX core
there would cost a dispatch per vessel face. These functions repeat the core's formulas exactly
(geometry/earth.py, geometry/lens.py, the sphere of DESIGN §4) on float64 NumPy arrays; the tests
check them against the JAX functions to ~1e-9 px. Rotations are not repeated: ``R_level_cam`` comes
from the core itself, once per frame.

Frames: level frame at the camera, x bow (projected on the horizontal), y starboard, z down; the
centre of the effective Earth sphere is at (0, 0, R_eff + h).
"""

from __future__ import annotations

import numpy as np


def depression_of_range(s_m, height_m, r_eff_m):
    """Depression (rad) of the sea point at surface distance s (earth.depression_of_range)."""
    phi = np.asarray(s_m, float) / r_eff_m
    num = height_m + 2.0 * r_eff_m * np.sin(0.5 * phi) ** 2
    return np.arctan2(num, r_eff_m * np.sin(phi))


def range_of_depression(dep_rad, height_m, r_eff_m):
    """Surface distance (m) where a ray of depression δ meets the sea; +inf at or above the dip."""
    d = np.asarray(dep_rad, float)
    rh = r_eff_m + height_m
    c = 2.0 * r_eff_m * height_m + height_m * height_m
    sd = np.sin(d)
    disc = (rh * sd) ** 2 - c
    hits = (disc > 0.0) & (sd > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = c / (rh * sd + np.sqrt(np.where(hits, disc, 1.0)))
        s = r_eff_m * np.arctan2(t * np.cos(d), rh - t * sd)
    return np.where(hits, s, np.inf)


def dip_rad(height_m, r_eff_m) -> float:
    """Dip of the horizon (earth.dip_rad)."""
    return float(np.arctan2(np.sqrt(2.0 * r_eff_m * height_m + height_m * height_m), r_eff_m))


def horizon_distance_m(height_m, r_eff_m) -> float:
    return float(r_eff_m * dip_rad(height_m, r_eff_m))


def distort(xy, intrinsics):
    """Normalised pinhole (x, y) → pixels through an mrcal/OpenCV PINHOLE/OPENCV4/5/8 lens."""
    k = np.zeros(12)
    k[: len(intrinsics)] = intrinsics
    fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=-1)


def cam_from_level(R_level_cam, p_level):
    """Camera-frame coordinates of level-frame points/directions: R^T p (no BLAS: deterministic)."""
    R = np.asarray(R_level_cam, float)
    p = np.asarray(p_level, float)
    return np.stack([R[0, i] * p[..., 0] + R[1, i] * p[..., 1] + R[2, i] * p[..., 2] for i in range(3)], axis=-1)


def level_from_cam(R_level_cam, v_cam):
    """Level-frame coordinates of camera-frame vectors: R v (elementwise, no BLAS)."""
    R = np.asarray(R_level_cam, float)
    return np.stack([R[i, 0] * v_cam[..., 0] + R[i, 1] * v_cam[..., 1] + R[i, 2] * v_cam[..., 2]
                     for i in range(3)], axis=-1)


def project_level(R_level_cam, p_level, intrinsics):
    """Pixels of level-frame points (any length); NaN for points at or behind the camera plane."""
    pc = cam_from_level(R_level_cam, p_level)
    z = pc[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = pc[..., :2] / np.where(z > 0, z, np.nan)[..., None]
    return distort(xy, intrinsics)


def sea_point_level(s_m, azimuth_rad, height_m, r_eff_m):
    """Level-frame position of the sea point at surface distance s and azimuth (sphere of R_eff).

    Returns (point, up, e_radial, e_tangential): the point, the local vertical (unit, pointing away
    from the Earth's centre), the horizontal unit vector away from the camera along the great circle,
    and the horizontal unit vector 90° clockwise of it (to the right looking away from the camera).
    """
    phi = np.asarray(s_m, float) / r_eff_m
    ca, sa = np.cos(azimuth_rad), np.sin(azimuth_rad)
    sp, cp = np.sin(phi), np.cos(phi)
    up = np.stack([sp * ca, sp * sa, -cp], axis=-1)
    # C + R·up, with R + h − R cos φ written as h + 2R sin²(φ/2) to keep its digits
    point = np.stack([r_eff_m * sp * ca, r_eff_m * sp * sa, height_m + 2.0 * r_eff_m * np.sin(0.5 * phi) ** 2 + 0 * ca],
                     axis=-1)
    e_r = np.stack([cp * ca, cp * sa, sp], axis=-1)
    e_t = np.stack([-sa, ca, np.zeros_like(sa)], axis=-1)
    return point, up, e_r, e_t


def depression_of_point(p_level):
    """Depression (rad, > 0 below the horizontal) of level-frame points seen from the camera."""
    p = np.asarray(p_level, float)
    return np.arctan2(p[..., 2], np.hypot(p[..., 0], p[..., 1]))
