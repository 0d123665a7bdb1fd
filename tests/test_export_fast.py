"""The fast whole-image products (products/heatmap.py) against the exact per-pixel geometry.

``compute_products`` refines each pixel's ray from interpolated knot rays and evaluates range,
bearing and σ in closed form (heatmap.py docstring). These tests hold it to the exact chain
``geometry.camera.uv_to_range_bearing`` / ``pixel_to_range_bearing`` (full unprojection iterations,
``earth.range_of_depression``) at every pixel of smaller images and at random pixels of 1080p and
24-Mpx ones, for every lens model and for attitudes that put the horizon across the image, roll
it, and wrap the bearing through ±180°.

Bounds (asserted; measured values in brackets, float64 internals before the float32 store):
* range: relative difference ≤ 1e-6 where finite, or — in the rows against the horizon, where the
  range grows without bound within the pixel — an equivalent pixel shift Δs / |∂s/∂v| ≤ 1e-4 px;
  and, as achieved, ≤ 1e-9 relative or ≤ 1e-9 px [≤ 2e-12 relative everywhere, the horizon rows
  included; ≤ 1e-12 px];
* near/far: ≤ 1e-9 relative on the corner grid [≤ 2e-12]; identical +inf (footprint reaches the
  horizon);
* bearing ≤ 1e-9 deg [≤ 5e-12 deg];
* identical NaN masks (above the horizon, outside the lens), near ≤ range ≤ far;
* the stored float32 products equal the exact float64 values rounded, to one float32 ulp.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import LENSES, REPO
from seaeye_calib.geometry import Camera, earth, lens
from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.products import compute_products, heatmap, range_bearing_sigma


def _camera(model, attitude=(-4.0, 0.3, 2.0), height=30.0, scale=1):
    intr, size = LENSES[model]
    intr = np.array(intr, float)
    intr[:4] /= scale
    return Camera.make(model, intr, (size[0] // scale, size[1] // scale), height_m=height,
                       pitch_deg=attitude[0], roll_deg=attitude[1], yaw_deg=attitude[2])


@jax.jit
def _exact_grids(cam):
    """Exact range and bearing (deg) at every pixel centre, exact range at every pixel corner."""
    w, h = cam.imagersize
    s, b = camgeom.uv_to_range_bearing(cam, jnp.arange(w, dtype=float)[None, :], jnp.arange(h, dtype=float)[:, None])
    sc, _ = camgeom.uv_to_range_bearing(cam, jnp.arange(w + 1, dtype=float)[None, :] - 0.5,
                                        jnp.arange(h + 1, dtype=float)[:, None] - 0.5)
    return s, jnp.rad2deg(b), sc


def _fast64(cam, covariance=None):
    """The fast path's products in float64 (before the float32 store) and whether it was taken."""
    names = tuple(covariance["parameters"]) if covariance else None
    cov = jnp.asarray(covariance["matrix"], float) if covariance else None
    out, accept, _ = heatmap._fast_products(cam, names, cov, heatmap._n_asin_terms(cam), dtype=jnp.float64)
    return [None if o is None else np.asarray(o)[: cam.imagersize[1]] for o in out], bool(accept)


def _near_far(sc, s):
    near = np.minimum(np.minimum(sc[:-1, :-1], sc[:-1, 1:]), np.minimum(sc[1:, :-1], sc[1:, 1:]))
    far = np.maximum(np.maximum(sc[:-1, :-1], sc[:-1, 1:]), np.maximum(sc[1:, :-1], sc[1:, 1:]))
    above = ~np.isfinite(s)
    return np.where(above, np.nan, near), np.where(above, np.nan, far)


def _pixel_shift(cam, u, v, ds):
    """|Δs| as an equivalent shift along the column (px): Δs / |∂s/∂v|, ∂s/∂v = S_δ ∂δ/∂v exactly
    (S_δ by autodiff of earth.range_of_depression, ∂δ/∂v by a central difference of the smooth δ)."""
    u, v = jnp.asarray(u, float), jnp.asarray(v, float)
    e = 0.05
    _, d0 = camgeom.uv_to_azimuth_depression(cam, u, v)
    _, dp = camgeom.uv_to_azimuth_depression(cam, u, v + e)
    _, dm = camgeom.uv_to_azimuth_depression(cam, u, v - e)
    s_dep = jax.vmap(jax.grad(lambda d: earth.range_of_depression(d, cam.height_m, cam.r_eff_m)))(d0.ravel())
    ds_dv = np.abs(np.asarray(s_dep).reshape(d0.shape) * np.asarray(dp - dm) / (2 * e))
    return np.abs(ds) / ds_dv


def _assert_range_bounds(cam, u, v, s, s_exact):
    """The contract: relative difference ≤ 1e-6, or (against the horizon) an equivalent pixel shift
    ≤ 1e-4 px; and what the refinement achieves, with a wide margin over the measured ≤ 2e-12
    relative and ≤ 1e-12 px: ≤ 1e-9 relative or ≤ 1e-9 px."""
    rel = np.abs(s / s_exact - 1.0)
    shift = _pixel_shift(cam, u, v, s - s_exact)
    assert np.all((rel <= 1e-6) | (shift <= 1e-4))
    assert np.all((rel <= 1e-9) | (shift <= 1e-9)) and shift.max() <= 1e-9
    return rel.max(), shift.max()


def _ulp32_equal(a32, exact64):
    """a32 equals exact64 rounded to float32 within one float32 ulp (NaN/inf in the same places)."""
    r = exact64.astype(np.float32)
    same_special = np.array_equal(np.isnan(a32), np.isnan(r)) and np.array_equal(np.isposinf(a32), np.isposinf(r))
    fin = np.isfinite(r)
    return same_special and np.all(np.abs(a32[fin] - r[fin]) <= np.spacing(np.abs(r[fin])))


def _check_every_pixel(cam, *, expect_fast=True):
    (s, near, far, b, _), accept = _fast64(cam)
    assert accept == expect_fast
    se, be, sc = (np.asarray(x) for x in _exact_grids(cam))
    se = np.where(np.isfinite(se), se, np.nan)            # the product's convention: NaN at/above the horizon
    ne, fe = _near_far(sc, se)
    fin = np.isfinite(se)
    assert fin.sum() > 1000
    bf = np.isfinite(be)
    if accept:   # the fast path's float64 values
        # identical masks
        assert np.array_equal(np.isnan(s), np.isnan(se))
        assert np.array_equal(np.isnan(near), np.isnan(ne)) and np.array_equal(np.isnan(far), np.isnan(fe))
        assert np.array_equal(np.isinf(far), np.isinf(fe)) and not np.isinf(near).any()
        assert np.array_equal(np.isnan(b), np.isnan(be))
        # range: relative, and against the horizon as an equivalent pixel shift
        vv, uu = np.nonzero(fin)
        _assert_range_bounds(cam, uu, vv, s[fin], se[fin])
        for a, e in ((near, ne), (far, fe)):
            f = np.isfinite(e)
            assert np.abs(a[f] / e[f] - 1.0).max() <= 1e-9
        # bearing, modulo the ±180° wrap
        db = (b[bf] - be[bf] + 180.0) % 360.0 - 180.0
        assert np.abs(db).max() <= 1e-9
    # the stored products (either path): the float32 rounding of the exact values
    p = compute_products(cam)
    assert _ulp32_equal(p.range_m, se) and _ulp32_equal(p.range_near_m, ne) and _ulp32_equal(p.range_far_m, fe)
    assert np.array_equal(np.isnan(p.bearing_deg), np.isnan(be))
    assert np.all(p.range_near_m[fin] <= p.range_m[fin]) and np.all(p.range_m[fin] <= p.range_far_m[fin])
    pb = p.bearing_deg[bf].astype(float)
    assert np.abs((pb - be[bf] + 180.0) % 360.0 - 180.0).max() <= np.spacing(np.float32(180.0))


# ------------------------------------------------------------------------------------------------
# every pixel of smaller images

@pytest.mark.parametrize("model,attitude,height,scale,fast", [
    ("LENSMODEL_PINHOLE", (-4.0, 0.3, 2.0), 30.0, 1, True),
    ("LENSMODEL_PINHOLE", (-60.0, 5.0, 45.0), 3.0, 1, True),       # looking steeply down: no horizon
    ("LENSMODEL_OPENCV4", (-30.0, 20.0, 170.0), 3.0, 1, True),     # strong barrel, rolled, bearing wraps ±180°
    ("LENSMODEL_OPENCV4", (5.0, -10.0, -90.0), 2000.0, 1, True),   # mostly sky, high camera
    ("LENSMODEL_OPENCV5", (-4.0, 0.3, 2.0), 30.0, 4, True),        # 480×270
    ("LENSMODEL_OPENCV5", (-1.0, 2.0, 179.9), 10.0, 4, True),
    ("LENSMODEL_OPENCV5", (-3.0, 178.0, 0.0), 30.0, 4, True),      # mounted upside down: sky at the bottom
    ("LENSMODEL_OPENCV8", (-10.0, -3.0, 20.0), 30.0, 4, False),    # rational lens scaled to 1504×1004
])
def test_every_pixel_equals_the_exact_geometry(model, attitude, height, scale, fast):
    # the 1504×1004 OPENCV8 version spreads 32 px of the real lens over each 8-px knot cell: the
    # seeds are too coarse for the refinement's margins, so the fast path refuses it (exact path)
    _check_every_pixel(_camera(model, attitude, height, scale), expect_fast=fast)


def test_thesis_camera_every_pixel(thesis_camera):
    _check_every_pixel(thesis_camera)


def test_camera_seeing_only_sky():
    cam = _camera("LENSMODEL_OPENCV5", (35.0, 3.0, -20.0), 30.0, 4)
    (s, near, far, b, _), accept = _fast64(cam)
    assert accept
    se, be, _ = (np.asarray(x) for x in _exact_grids(cam))
    assert not np.isfinite(se).any() and np.isnan(s).all() and np.isnan(near).all() and np.isnan(far).all()
    assert np.abs((b - be + 180.0) % 360.0 - 180.0).max() <= 1e-9
    p = compute_products(cam)
    assert np.isnan(p.range_m).all() and np.isfinite(p.bearing_deg).all()


# ------------------------------------------------------------------------------------------------
# random pixels of large images

def _check_random_pixels(cam, n=20000, seed=0):
    p = compute_products(cam)
    (s, near, far, b, _), accept = _fast64(cam)
    assert accept
    w, h = cam.imagersize
    rng = np.random.default_rng(seed)
    # half of the samples uniformly, half in the rows just below the horizon (the hard ones)
    u = rng.integers(0, w, n)
    v = rng.integers(0, h, n)
    sea_rows = np.nonzero(np.isfinite(p.range_m).any(axis=1))[0]
    v[: n // 2] = rng.integers(sea_rows[0], min(sea_rows[0] + 6, h), n // 2)
    se, be = (np.asarray(x) for x in camgeom.pixel_to_range_bearing(cam, jnp.asarray(np.c_[u, v], float)))
    se = np.where(np.isfinite(se), se, np.nan)
    assert np.array_equal(np.isnan(s[v, u]), np.isnan(se))
    fin = np.isfinite(se)
    rel, shift = _assert_range_bounds(cam, u[fin], v[fin], s[v, u][fin], se[fin])
    db = (b[v, u] - np.degrees(be) + 180.0) % 360.0 - 180.0
    assert np.abs(db).max() <= 1e-9
    # corners of the sampled pixels → near/far
    cu = np.stack([u - 0.5, u + 0.5, u - 0.5, u + 0.5], 1).ravel()
    cv = np.stack([v - 0.5, v - 0.5, v + 0.5, v + 0.5], 1).ravel()
    sc = np.asarray(camgeom.pixel_to_range_bearing(cam, jnp.asarray(np.c_[cu, cv], float))[0]).reshape(n, 4)
    ne, fe = np.where(fin, sc.min(1), np.nan), np.where(fin, sc.max(1), np.nan)
    assert np.array_equal(np.isinf(far[v, u]), np.isinf(fe))
    for a, e in ((near[v, u], ne), (far[v, u], fe)):
        f = np.isfinite(e)
        assert np.abs(a[f] / e[f] - 1.0).max() <= 1e-9
    assert _ulp32_equal(p.range_m[v, u], se)
    return rel, shift


def test_fullhd_random_pixels(fullhd_camera):
    _check_random_pixels(fullhd_camera)


def test_fullhd_rolled_and_yawed_random_pixels():
    _check_random_pixels(_camera("LENSMODEL_OPENCV5", (-8.0, -12.0, -135.0), 12.0))


def test_24_megapixel_rational_lens_random_pixels():
    # the real mrcal OPENCV8 calibration at its own 6016×4016
    _check_random_pixels(_camera("LENSMODEL_OPENCV8", (-5.0, 1.0, 3.0), 30.0), n=8000)


# ------------------------------------------------------------------------------------------------
# lenses whose fold reaches into the image: the exact path, NaN past the fold

@pytest.mark.parametrize("k1", [-0.45, -0.33])
def test_folding_lens_stays_exact_and_nan_past_the_fold(k1):
    cam = Camera.make("LENSMODEL_OPENCV5", [400.0, 400.0, 351.5, 287.5, k1, 0.0, 0.0, 0.0, 0.0], (704, 576),
                      height_m=30.0, pitch_deg=-10.0)
    r_fold = float(lens.fold_radius(cam.lensmodel, cam.intrinsics))
    _, accept = _fast64(cam)
    assert not accept                                  # the fold is inside the image: exact path
    p = compute_products(cam)
    ex = heatmap._exact_products(cam, None)
    for a, e in zip((p.range_m, p.range_near_m, p.range_far_m, p.bearing_deg), ex[:4]):
        np.testing.assert_array_equal(a, np.asarray(e))
    # pixels whose ray would lie past the fold have no ray: NaN bearing and range
    x, y = lens.unproject_xy(jnp.arange(704.0)[None, :], jnp.arange(576.0)[:, None], cam.lensmodel, cam.intrinsics)
    assert np.isnan(p.bearing_deg).any() and np.array_equal(np.isnan(p.bearing_deg), np.isnan(np.asarray(x)))
    assert r_fold < np.inf


def test_fold_just_outside_the_image_is_still_exact():
    # the radial map folds at r_d = 2 / (3 √(3 |k1|)) ≈ 1.09, just past the image corner (r_d ≈ 1.08)
    cam = Camera.make("LENSMODEL_OPENCV5", [420.0, 420.0, 351.5, 287.5, -0.124, 0.0, 0.0, 0.0, 0.0], (704, 576),
                      height_m=30.0, pitch_deg=-10.0)
    _, accept = _fast64(cam)
    _check_every_pixel(cam, expect_fast=accept)


# ------------------------------------------------------------------------------------------------
# σ, and the pieces

def _covariances():
    from benchmarks.bench_export import COV
    rng = np.random.default_rng(7)
    names = ["f", "cx", "cy", "k1", "k2", "height", "pitch", "roll", "yaw", "refraction"]
    a = rng.normal(size=(10, 10)) * np.array([1.0, 0.5, 0.5, 3e-3, 1e-3, 0.1, 1e-2, 1e-2, 1e-2, 0.03])
    return [COV,                                                               # height, no refraction
            {"parameters": names, "matrix": (a @ a.T / 10).tolist()},          # correlated, with refraction
            {"parameters": ["f", "pitch", "refraction"], "matrix": np.diag([1.0, 1e-4, 1e-3]).tolist()},
            {"parameters": ["cx", "roll"], "matrix": np.diag([0.3, 1e-4]).tolist()}]   # lens and mount only


@pytest.mark.parametrize("which", range(4))
def test_sigma_map_against_exact_propagation(fullhd_camera, which):
    cov = _covariances()[which]
    p = compute_products(fullhd_camera, cov)
    rng = np.random.default_rng(3)
    uv = np.c_[rng.integers(0, 1920, 4000), rng.integers(0, 1080, 4000)]
    exact, _ = range_bearing_sigma(fullhd_camera, cov, jnp.asarray(uv, float))
    exact = np.asarray(exact)
    got = p.range_sigma_m[uv[:, 1], uv[:, 0]]
    fin = np.isfinite(exact)
    assert fin.sum() > 1000 and np.array_equal(np.isfinite(got), fin)
    rel = np.abs(got[fin] / exact[fin] - 1)
    # the smooth ∂δ/∂p interpolated (cubic) from the 8-px knots: measured ≤ 7e-5, median ≤ 3e-7
    assert rel.max() < 1e-3 and np.median(rel) < 1e-5
    assert np.array_equal(np.isnan(p.range_sigma_m), np.isnan(p.range_m))


def test_range_closed_form_and_partials_match_earth():
    rng = np.random.default_rng(4)
    for height, k in ((30.0, 0.13), (3.0, 0.0), (2500.0, -0.2)):
        r_eff = earth.effective_radius_m(earth.EARTH_RADIUS_M, k)
        dip = float(earth.dip_rad(height, r_eff))
        dep = np.concatenate([dip * (1 + np.geomspace(1e-9, 1.5 / dip - 1, 3000)), rng.uniform(dip, 1.5, 1000),
                              [dip * (1 - 1e-9), -0.1, 0.0]])
        az = rng.uniform(-np.pi, np.pi, dep.size)
        scale = rng.uniform(0.2, 5.0, dep.size)              # any length of the level-frame ray
        lx, ly, lz = (scale * np.cos(dep) * np.cos(az), scale * np.cos(dep) * np.sin(az), scale * np.sin(dep))
        n_asin = heatmap._n_asin_terms(Camera.make("LENSMODEL_PINHOLE", [1.0, 1.0, 0.0, 0.0], (2, 2),
                                                   height_m=height, refraction_k=k))
        s, s_dep, s_h, s_r = (np.asarray(x) for x in heatmap._range_closed_form(
            jnp.asarray(lx), jnp.asarray(ly), jnp.asarray(lz), height, r_eff, n_asin, True))
        d = jnp.asarray(dep)
        ref = np.asarray(earth.range_of_depression(d, height, r_eff))
        assert np.array_equal(np.isinf(s), np.isinf(ref))
        fin = np.isfinite(ref)
        assert np.abs(s[fin] / ref[fin] - 1).max() < 1e-10       # the horizon's own conditioning
        assert np.abs(s[fin][dep[fin] > 1.01 * dip] / ref[fin][dep[fin] > 1.01 * dip] - 1).max() < 1e-13
        f = functools.partial(earth.range_of_depression)
        one = jnp.ones_like(d)
        ref_dep = np.asarray(jax.jvp(lambda x: f(x, height, r_eff), (d,), (one,))[1])
        ref_h = np.asarray(jax.jvp(lambda x: f(d, x, r_eff), (height * one,), (one,))[1])
        ref_r = np.asarray(jax.jvp(lambda x: f(d, height, x), (r_eff * one,), (one,))[1])
        ok = fin & (dep > dip * (1 + 1e-6))
        for got, want in ((s_dep, ref_dep), (s_h, ref_h), (s_r, ref_r)):
            assert np.abs(got[ok] / want[ok] - 1).max() < 1e-6


@pytest.mark.parametrize("model", list(LENSES))
def test_lens_helpers_agree_with_unproject(model):
    intr, size = LENSES[model]
    intr = jnp.asarray(intr, float)
    rng = np.random.default_rng(5)
    xy = jnp.asarray(rng.uniform(-1.0, 1.0, (2000, 2)))
    np.testing.assert_allclose(np.stack(lens.distort_xy_model(xy[:, 0], xy[:, 1], model, intr), -1),
                               lens.distort_normalized(xy, model, intr), rtol=0, atol=1e-15)
    jac = jax.vmap(jax.jacfwd(lambda p: jnp.stack(lens.distort_xy_model(p[0], p[1], model, intr))))(xy)
    _, _, j00, j01, j11 = lens.distort_xy_model(xy[:, 0], xy[:, 1], model, intr, jacobian=True)
    np.testing.assert_allclose(np.stack([j00, j01, j11], -1), np.stack([jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 1]], -1),
                               rtol=0, atol=1e-14)
    w, h = size
    u, v = jnp.asarray(rng.uniform(-0.5, w - 0.5, 5000)), jnp.asarray(rng.uniform(-0.5, h - 0.5, 5000))
    x, y = lens.unproject_xy(u, v, model, intr)
    dx, dy, r, r_fold, det, step = lens.unproject_xy_diagnostics(u, v, model, intr)
    valid = np.asarray((r < r_fold) & (det > 0) & (step < 1e-4))
    assert np.array_equal(valid, np.isfinite(np.asarray(x)))
    np.testing.assert_array_equal(np.asarray(dx)[valid], np.asarray(x)[valid])
    np.testing.assert_array_equal(np.asarray(dy)[valid], np.asarray(y)[valid])
    # refined from a seed 2e-6 off (a few mpx: what the interpolated seeds are good to): the same ray
    if model != "LENSMODEL_PINHOLE":
        rx, ry, rdet, rstep = lens.unproject_xy_refine(x + 2e-6, y - 2e-6, u, v, model, intr)
        q = np.asarray(lens.project(jnp.stack([rx, ry, jnp.ones_like(rx)], -1), model, intr))
        assert np.hypot(q[:, 0] - np.asarray(u), q[:, 1] - np.asarray(v))[valid].max() < 1e-9   # reprojects
        f = np.asarray(intr[:2])
        # and is the same ray (at the corners of the 24-Mpx OPENCV8 lens, det J ≈ 0.003 amplifies the
        # ~1e-12 px reprojection rounding of either solution to ~2e-9 px)
        assert np.max(np.hypot((np.asarray(rx) - x)[valid] * f[0], (np.asarray(ry) - y)[valid] * f[1])) < 1e-8


def test_products_held_by_the_caller_are_never_overwritten(fullhd_camera):
    # compute_products hands each call's buffers to the next call once nothing refers to them
    p1 = compute_products(fullhd_camera)
    view = p1.range_m[100:]                                  # a view outlives its parent array
    keep = {k: a.copy() for k, a in p1.arrays().items()}
    del p1
    other = _camera("LENSMODEL_OPENCV5", (-8.0, 5.0, 30.0), 12.0)
    p2 = compute_products(other)
    np.testing.assert_array_equal(view, keep["range_m"][100:])
    del view
    p3 = compute_products(fullhd_camera)                     # may reuse p1's memory now
    for k, a in p3.arrays().items():
        np.testing.assert_array_equal(a, keep[k])
    assert not np.array_equal(p2.range_m, p3.range_m, equal_nan=True)
    for a in p3.arrays().values():
        assert not a.flags.writeable                          # read-only: a caller cannot corrupt the next call


def test_products_are_read_back_like_before(thesis_camera):
    from seaeye_calib.camera_file import read_camera
    cf = read_camera(REPO / "examples" / "thesis_camera.json")
    p = compute_products(cf.camera, cf.covariance)
    for a in p.arrays().values():
        assert a.dtype == np.float32 and a.shape == (576, 704)
    assert not any("NaN everywhere" in n for n in p.notes)
