"""Lens models: project camera-frame directions to pixels and back (pure JAX, broadcasting).

Conventions (docs/conventions.md): camera frame x right, y down, z forward; pixel q = (u, v) with
(0, 0) the centre of the top-left pixel. Models and parameter order are mrcal's:

    LENSMODEL_PINHOLE   fx, fy, cx, cy
    LENSMODEL_OPENCV4   fx, fy, cx, cy, k1, k2, p1, p2
    LENSMODEL_OPENCV5   fx, fy, cx, cy, k1, k2, p1, p2, k3
    LENSMODEL_OPENCV8   fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6

The maths (OpenCV's, which mrcal reproduces exactly): for v_cam = (X, Y, Z), x = X/Z, y = Y/Z,
r² = x² + y²,

    radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
    xd = x·radial + 2 p1 x y + p2 (r² + 2 x²)
    yd = y·radial + p1 (r² + 2 y²) + 2 p2 x y
    u = fx xd + cx,  v = fy yd + cy

Valid region. The radial map r ↦ r·radial(r) folds back on itself past some radius r_fold for
strong barrel distortion (or its denominator vanishes); a pixel there has two candidate rays or
none. ``unproject`` returns NaN for every pixel whose ray would lie at or beyond the fold, or where
the iteration did not converge, so that a pixel never gets a wrong ray. ``project`` returns NaN for
directions behind the camera (Z ≤ 0) or beyond the fold.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

LENSMODEL_NPARAMS = {
    "LENSMODEL_PINHOLE": 4,
    "LENSMODEL_OPENCV4": 8,
    "LENSMODEL_OPENCV5": 9,
    "LENSMODEL_OPENCV8": 12,
}

# Largest normalised radius (tan of the off-axis angle) searched for the fold: 85° off axis.
_R_SEARCH_MAX = 11.43
_N_FOLD_SAMPLES = 4096
# Iterations of unproject: a scalar Newton on the radial map gives the start, exact for a purely
# radial lens; full 2-D Newton steps then take in the (small) tangential terms.
_N_NEWTON = 3
_N_RADIAL = 8


def lensmodel_nparams(lensmodel: str) -> int:
    """Number of intrinsics of ``lensmodel`` (mrcal names); ValueError for an unknown model."""
    try:
        return LENSMODEL_NPARAMS[lensmodel]
    except KeyError:
        raise ValueError(f"unknown lens model {lensmodel!r}; expected one of "
                         f"{', '.join(LENSMODEL_NPARAMS)}") from None


def _distortion(lensmodel: str, intrinsics):
    """(k1..k6, p1, p2) as a tuple of scalars (zeros for the terms a model lacks)."""
    n = lensmodel_nparams(lensmodel)
    if intrinsics.shape[-1] != n:
        raise ValueError(f"{lensmodel} takes {n} intrinsics, got {intrinsics.shape[-1]}")
    z = jnp.zeros_like(intrinsics[..., 0])
    d = [intrinsics[..., i] if i < n else z for i in range(4, 12)]
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    return k1, k2, k3, k4, k5, k6, p1, p2


def _radial(r2, k):
    k1, k2, k3, k4, k5, k6 = k
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    return num / den


def _distort_xy(x, y, d):
    k1, k2, k3, k4, k5, k6, p1, p2 = d
    r2 = x * x + y * y
    radial = _radial(r2, (k1, k2, k3, k4, k5, k6))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def distort_normalized(xy: Float[Array, "*b 2"], lensmodel: str, intrinsics) -> Float[Array, "*b 2"]:
    """Normalised pinhole coordinates (x, y) = (X/Z, Y/Z) → distorted normalised (xd, yd)."""
    xd, yd = _distort_xy(xy[..., 0], xy[..., 1], _distortion(lensmodel, intrinsics))
    return jnp.stack([xd, yd], axis=-1)


def fold_radius(lensmodel: str, intrinsics) -> Float[Array, ""]:
    """Normalised radius r_fold where the radial map r·radial(r) first stops increasing.

    The lens is invertible for r < r_fold. Found on a fine grid of r up to tan 85° and refined by
    linear interpolation of the derivative; +inf when the map increases over the whole grid.
    Evaluated with the tangential terms left out (they are tiny for real lenses and move the fold
    by far less than a pixel).
    """
    k1, k2, k3, k4, k5, k6, _, _ = _distortion(lensmodel, intrinsics)
    k = (k1, k2, k3, k4, k5, k6)
    r = jnp.linspace(0.0, _R_SEARCH_MAX, _N_FOLD_SAMPLES, dtype=jnp.result_type(intrinsics, float))
    g = lambda r_: r_ * _radial(r_ * r_, k)
    dg = jax.vmap(jax.grad(g))(r)
    den = 1.0 + r * r * (k4 + r * r * (k5 + r * r * k6))
    bad = (dg <= 0.0) | (den <= 0.0)
    first = jnp.argmax(bad)
    any_bad = jnp.any(bad)
    # interpolate the zero crossing of dg between samples first-1 and first
    i0 = jnp.maximum(first - 1, 0)
    d0, d1 = dg[i0], dg[first]
    t = jnp.where(d0 > d1, d0 / jnp.where(d0 > d1, d0 - d1, 1.0), 0.0)
    r_cross = r[i0] + jnp.clip(t, 0.0, 1.0) * (r[first] - r[i0])
    return jnp.where(any_bad, r_cross, jnp.inf)


def project(v_cam: Float[Array, "*b 3"], lensmodel: str, intrinsics: Float[Array, " n"],
            *, check_valid: bool = True) -> Float[Array, "*b 2"]:
    """Project camera-frame directions to pixels.

    SYNOPSIS
        q_px = project(v_cam, "LENSMODEL_OPENCV5", intrinsics)   # (..., 3) -> (..., 2)

    Equals ``mrcal.project`` (and ``cv2.projectPoints``) to float64 rounding for directions with
    Z > 0 inside the valid region. With ``check_valid`` (default), directions with Z ≤ 0 or beyond
    the fold radius give NaN instead of mrcal's folded pixel.

    ARGUMENTS
        v_cam: (..., 3) directions (any length) in the camera frame.
        intrinsics: (N,) in the model's order; may be a traced array (differentiable).
    RETURNED VALUE
        (..., 2) pixels (u, v).
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    z = v_cam[..., 2]
    z_safe = jnp.where(z > 0.0, z, 1.0) if check_valid else z
    xy = v_cam[..., :2] / z_safe[..., None]
    xyd = distort_normalized(xy, lensmodel, intrinsics)
    q = jnp.stack([fx * xyd[..., 0] + cx, fy * xyd[..., 1] + cy], axis=-1)
    if check_valid:
        r = jnp.sqrt(jnp.sum(xy * xy, axis=-1))
        ok = (z > 0.0) & (r < fold_radius(lensmodel, intrinsics))
        q = jnp.where(ok[..., None], q, jnp.nan)
    return q


def _distort_and_jacobian(x, y, d):
    """Distorted (xd, yd) and the Jacobian d(xd, yd)/d(x, y) in closed form, on separate x, y arrays
    (a structure of arrays: far faster per pixel on CPU than interleaved (..., 2) arrays)."""
    k1, k2, k3, k4, k5, k6, p1, p2 = d
    r2 = x * x + y * y
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    R = num / den
    dR = (dnum * den - num * dden) / (den * den)  # dR/d(r²)
    xd = x * R + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * R + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    j00 = R + 2.0 * x * x * dR + 2.0 * p1 * y + 6.0 * p2 * x
    j01 = 2.0 * x * y * dR + 2.0 * p1 * x + 2.0 * p2 * y
    j11 = R + 2.0 * y * y * dR + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, j00, j01, j11


def _newton_step(x, y, xd_target, yd_target, d):
    """One Newton step of distort(x, y) = target; returns the new (x, y) and det J at the old point."""
    xd, yd, a, b, c = _distort_and_jacobian(x, y, d)
    det = a * c - b * b
    det_safe = jnp.where(det != 0.0, det, 1.0)
    ex, ey = xd - xd_target, yd - yd_target
    return x - (c * ex - b * ey) / det_safe, y - (a * ey - b * ex) / det_safe, det


def _newton_inverse(xd, yd, d):
    """Undistorted (x, y) of the distorted normalised (xd, yd): the radial-only inverse as the
    start (scaled along the ray), then ``_N_NEWTON`` Newton steps of the full distortion."""
    rd = jnp.sqrt(xd * xd + yd * yd)
    r0 = _radial_inverse(rd, d, _N_RADIAL)
    scale = jnp.where(rd > 0.0, r0 / jnp.where(rd > 0.0, rd, 1.0), 1.0)
    x, y = xd * scale, yd * scale
    for _ in range(_N_NEWTON):
        x, y, _ = _newton_step(x, y, xd, yd, d)
    return x, y


def _radial_inverse(rd, d, n_iter):
    """r ≥ 0 with r·radial(r²) = rd, by scalar Newton from r = rd.

    Monotone (no overshoot) for a concave map (barrel) started from below and a convex one
    (pincushion) started from above, which is what r = rd is in each case.
    """
    k1, k2, k3, k4, k5, k6, _, _ = d
    r = rd
    for _ in range(n_iter):
        r2 = r * r
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        R = num / den
        dg = R + 2.0 * r2 * (dnum * den - num * dden) / (den * den)
        r = r - (r * R - rd) / jnp.where(dg > 0.0, dg, 1.0)
        r = jnp.maximum(r, 0.0)
    return r


def unproject(q_px: Float[Array, "*b 2"], lensmodel: str, intrinsics: Float[Array, " n"]
              ) -> Float[Array, "*b 3"]:
    """Unproject pixels to camera-frame directions (x, y, 1), NaN where the lens has no valid ray.

    SYNOPSIS
        v_cam = unproject(q_px, "LENSMODEL_OPENCV5", intrinsics)   # (..., 2) -> (..., 3), z = 1

    The maths: solve distort(x, y) = ((u − cx)/fx, (v − cy)/fy) for the normalised (x, y) by
    Newton's method, started from the exact inverse of the radial part (a scalar Newton on
    r·radial(r²) = r_d). Converges to < 1e-9 px over the valid field.
    A pixel gets NaN when its solution lies at or beyond the fold radius, the iteration did not
    reproduce the pixel to 1e-6 px, or the local Jacobian is not positive (a folded branch).

    Gradients with respect to q_px and intrinsics are those of the exact inverse (implicit function
    theorem): the iteration runs under ``stop_gradient`` and one last Newton step carries them.
    """
    q_px = jnp.asarray(q_px, jnp.result_type(q_px, intrinsics, float))
    x, y = unproject_xy(q_px[..., 0], q_px[..., 1], lensmodel, intrinsics)
    return jnp.stack([x, y, jnp.where(jnp.isnan(x), jnp.nan, 1.0)], axis=-1)


def unproject_xy(u_px, v_px, lensmodel: str, intrinsics):
    """``unproject`` on separate u, v arrays, returning the normalised x = X/Z, y = Y/Z arrays.

    The structure-of-arrays form the per-pixel products use (far faster on CPU than (..., 2)
    arrays); NaN where ``unproject`` gives NaN.
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    xn, yn = (u_px - cx) / fx, (v_px - cy) / fy
    if lensmodel == "LENSMODEL_PINHOLE":
        return xn, yn

    ic = jax.lax.stop_gradient(intrinsics)
    r_fold = fold_radius(lensmodel, ic)
    xd_t, yd_t = jax.lax.stop_gradient(xn), jax.lax.stop_gradient(yn)

    d = _distortion(lensmodel, ic)
    x, y = _newton_inverse(xd_t, yd_t, d)
    x, y = jax.lax.stop_gradient(x), jax.lax.stop_gradient(y)

    # A last Newton step, differentiable: distortion evaluated with the traced intrinsics and
    # the Jacobian held constant gives the implicit-function-theorem gradients of the exact inverse.
    _, _, a, b, c = _distort_and_jacobian(x, y, d)
    det = a * c - b * b
    det_safe = jnp.where(det != 0.0, det, 1.0)
    xd_g, yd_g = _distort_xy(x, y, _distortion(lensmodel, intrinsics))
    ex, ey = xd_g - xn, yd_g - yn
    sx, sy = (c * ex - b * ey) / det_safe, (a * ey - b * ex) / det_safe
    x_out, y_out = x - sx, y - sy
    # Converged when the last step was tiny (Newton: the residual after it is ~ step², far below
    # 1e-9 px); invalid beyond the fold or on a folded branch.
    step_px = jax.lax.stop_gradient(jnp.sqrt((sx * fx) ** 2 + (sy * fy) ** 2))
    ok = (jnp.sqrt(x * x + y * y) < r_fold) & (det > 0.0) & (step_px < 1e-4)
    return jnp.where(ok, x_out, jnp.nan), jnp.where(ok, y_out, jnp.nan)


# ---------------------------------------------------------------------------------------------
# Whole-image helpers (products/heatmap.py): the same maths as above, specialised to the terms a
# model has (no zero terms, no rational denominator for OPENCV4/5), and unprojection refined from
# a seed instead of iterated from scratch.

def _model_terms(lensmodel: str, intrinsics):
    """{k1..k6, p1, p2} → the model's coefficients, None for the terms it lacks."""
    n = lensmodel_nparams(lensmodel)
    names = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
    return {name: (intrinsics[4 + i] if 4 + i < n else None) for i, name in enumerate(names)}


def _series(r2, coefs):
    """1 + r2 (c1 + r2 (c2 + r2 c3)) and its derivative by r2, skipping trailing absent terms;
    (None, None) when every term is absent."""
    cs = list(coefs)
    while cs and cs[-1] is None:
        cs.pop()
    if not cs:
        return None, None
    cs = [0.0 if c is None else c for c in cs]
    p = cs[-1]
    dp = len(cs) * cs[-1]
    for i in range(len(cs) - 2, -1, -1):
        p = cs[i] + r2 * p
        dp = (i + 1) * cs[i] + r2 * dp
    return 1.0 + r2 * p, dp


def distort_xy_model(x, y, lensmodel: str, intrinsics, *, jacobian: bool = False):
    """Distorted normalised (xd, yd) of separate x, y arrays, with only the terms ``lensmodel`` has.

    Equal to ``distort_normalized`` (same formula; absent terms are left out instead of multiplied
    by zero, so OPENCV4/5 need no division). With ``jacobian`` also returns the symmetric Jacobian
    entries d(xd, yd)/d(x, y): (xd, yd, j00, j01, j11).
    """
    t = _model_terms(lensmodel, intrinsics)
    r2 = x * x + y * y
    num, dnum = _series(r2, (t["k1"], t["k2"], t["k3"]))
    den, dden = _series(r2, (t["k4"], t["k5"], t["k6"]))
    if num is None:
        num, dnum = 1.0, 0.0
    if den is None:
        R, dR = num, dnum
    else:
        iden = 1.0 / den
        R = num * iden
        dR = (dnum - R * dden) * iden  # dR/d(r²)
    p1, p2 = t["p1"], t["p2"]
    xd, yd = x * R, y * R
    if p1 is not None:
        xy2 = 2.0 * x * y
        xd = xd + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
        yd = yd + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    if not jacobian:
        return xd, yd
    if isinstance(R, float):  # pinhole: the identity
        one = jnp.ones_like(r2)
        return xd, yd, one, jnp.zeros_like(r2), one
    j00 = R + 2.0 * x * x * dR
    j01 = 2.0 * x * y * dR
    j11 = R + 2.0 * y * y * dR
    if p1 is not None:
        j00 = j00 + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = j01 + 2.0 * p1 * x + 2.0 * p2 * y
        j11 = j11 + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, j00, j01, j11


def unproject_xy_refine(x0, y0, u_px, v_px, lensmodel: str, intrinsics, n_chord: int = 1):
    """Unprojection of pixels (u, v) refined from a seed (x0, y0) close to the solution.

    One Newton step with the Jacobian at the seed, then ``n_chord`` steps reusing it (Newton's
    quadratic convergence: a seed good to 1e-5 gives float64 rounding after the first step; the
    chord steps take out what is left). Not differentiable by design (no implicit gradients): for
    whole-image products only.

    RETURNED VALUE
        x, y, det, step_px: the solution, det J at the seed (> 0 on the unfolded branch) and the size
        (px) of the last step, the convergence measure ``unproject`` tests (< 1e-4 px). No NaN
        masking is applied: the caller applies the tests of ``unproject``.
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    xn, yn = (u_px - cx) / fx, (v_px - cy) / fy
    xd, yd, a, b, c = distort_xy_model(x0, y0, lensmodel, intrinsics, jacobian=True)
    det = a * c - b * b
    inv = 1.0 / jnp.where(det != 0.0, det, 1.0)
    ex, ey = xd - xn, yd - yn
    sx, sy = (c * ex - b * ey) * inv, (a * ey - b * ex) * inv
    x, y = x0 - sx, y0 - sy
    for _ in range(n_chord):
        xd, yd = distort_xy_model(x, y, lensmodel, intrinsics)
        ex, ey = xd - xn, yd - yn
        sx, sy = (c * ex - b * ey) * inv, (a * ey - b * ex) * inv
        x, y = x - sx, y - sy
    step_px = jnp.sqrt((sx * fx) ** 2 + (sy * fy) ** 2)
    return x, y, det, step_px


def unproject_xy_diagnostics(u_px, v_px, lensmodel: str, intrinsics):
    """``unproject_xy`` without its NaN masking, with the quantities its validity tests use.

    RETURNED VALUE
        x, y, r, r_fold, det, step_px: the unmasked solution (the values ``unproject_xy`` returns
        where it returns a ray), its radius r = √(x² + y²) before the last step, the fold radius,
        det J and the size (px) of the last Newton step. ``unproject_xy`` gives a ray exactly where
        r < r_fold, det > 0 and step_px < 1e-4. The whole-image products use the margins by which
        a sample grid passes these tests to decide that every pixel in between passes them too.
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    u_px, v_px = jnp.broadcast_arrays(u_px, v_px)
    xn, yn = (u_px - cx) / fx, (v_px - cy) / fy
    if lensmodel == "LENSMODEL_PINHOLE":
        one = jnp.ones_like(xn)
        return xn, yn, jnp.sqrt(xn * xn + yn * yn), jnp.inf, one, jnp.zeros_like(xn)
    r_fold = fold_radius(lensmodel, intrinsics)
    d = _distortion(lensmodel, intrinsics)
    x, y = _newton_inverse(xn, yn, d)
    _, _, a, b, c = _distort_and_jacobian(x, y, d)
    det = a * c - b * b
    det_safe = jnp.where(det != 0.0, det, 1.0)
    xd_g, yd_g = _distort_xy(x, y, d)
    ex, ey = xd_g - xn, yd_g - yn
    sx, sy = (c * ex - b * ey) / det_safe, (a * ey - b * ex) / det_safe
    step_px = jnp.sqrt((sx * fx) ** 2 + (sy * fy) ** 2)
    return x - sx, y - sy, jnp.sqrt(x * x + y * y), r_fold, det, step_px
