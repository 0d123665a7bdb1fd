"""pixel ↔ (range, bearing), the horizon curve, and the thesis flat-sea model."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mrcal
import numpy as np
import pytest

from conftest import field_pixels
from seaeye_calib.geometry import (Camera, ThesisFlat, dip_rad, earth, horizon_curve, horizon_distance_m,
                                   horizon_elevation_residual_rad, horizon_v_at_u, in_image,
                                   pixel_to_range_bearing, range_bearing_to_pixel)
from seaeye_calib.geometry import flat, rotation


@pytest.mark.parametrize("cam_name", ["thesis_camera", "fullhd_camera"])
@pytest.mark.parametrize("attitude_deg", [(0.0, 0.0), (1.2, -2.5)])
def test_range_bearing_round_trip(cam_name, attitude_deg, request):
    cam = request.getfixturevalue(cam_name)
    sp, sr = np.radians(attitude_deg)
    rng = np.random.default_rng(3)
    s = rng.uniform(60.0, 0.98 * float(horizon_distance_m(cam)), 3000)
    b = rng.uniform(-0.9, 0.9, 3000)
    q = np.asarray(range_bearing_to_pixel(cam, s, b, sp, sr))
    vis = np.all(np.isfinite(q), -1) & np.asarray(in_image(cam, jnp.asarray(q)))
    assert vis.sum() > 300
    s2, b2 = (np.asarray(x) for x in pixel_to_range_bearing(cam, jnp.asarray(q[vis]), sp, sr))
    np.testing.assert_allclose(s2, s[vis], rtol=1e-8)
    np.testing.assert_allclose(b2, b[vis], atol=1e-11)


def test_pixel_to_range_matches_an_independent_mrcal_chain(thesis_camera):
    """mrcal unprojects; numpy rotates and intersects the sphere; compare with the JAX chain."""
    cam = thesis_camera
    q = field_pixels(cam.imagersize, 4000, seed=4)
    v_cam = mrcal.unproject(q, cam.lensmodel, np.asarray(cam.intrinsics), normalize=True)
    R = np.asarray(rotation.R_level_cam(cam.yaw_rad, cam.pitch_rad, cam.roll_rad))
    v = v_cam @ R.T
    dep = np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]))
    az = np.arctan2(v[:, 1], v[:, 0])
    r_eff, h = float(cam.r_eff_m), float(cam.height_m)
    # ray/sphere intersection in the vertical plane, written independently (plain quadratic)
    c = np.array([0.0, r_eff + h])
    d = np.stack([np.cos(dep), -np.sin(dep)], -1)
    bq = 2 * (d @ c)
    cq = c @ c - r_eff ** 2
    disc = bq ** 2 - 4 * cq
    t = (-bq - np.sqrt(np.where(disc > 0, disc, np.nan))) / 2
    p = c + t[:, None] * d
    s_ref = r_eff * np.arctan2(p[:, 0], p[:, 1])
    s_ref[~(disc > 0) | (t < 0)] = np.inf
    s, b = (np.asarray(x) for x in pixel_to_range_bearing(cam, jnp.asarray(q)))
    fin = np.isfinite(s_ref) & (s_ref < 15000)
    assert fin.sum() > 1500
    np.testing.assert_allclose(s[fin], s_ref[fin], rtol=1e-6)
    np.testing.assert_allclose(b, az, atol=1e-9)
    assert np.all(np.isinf(s[~np.isfinite(s_ref)]))


@pytest.mark.parametrize("attitude_deg", [(0.0, 0.0), (0.8, 3.0), (-1.5, -12.0)])
def test_horizon_curve_is_the_dip_cone(fullhd_camera, attitude_deg):
    cam = fullhd_camera
    sp, sr = np.radians(attitude_deg)
    u = jnp.linspace(0.0, cam.imagersize[0] - 1.0, 41)
    v = horizon_v_at_u(cam, u, sp, sr)
    q = jnp.stack([u, v], -1)
    res = np.asarray(horizon_elevation_residual_rad(cam, q, sp, sr))
    assert np.max(np.abs(res)) < 1e-12  # ≪ 1e-9 px at f ≈ 935 px
    # rows just below the horizon see the sea far away, rows above see the sky
    s_below, _ = pixel_to_range_bearing(cam, q + jnp.array([0.0, 0.05]), sp, sr)
    s_above, _ = pixel_to_range_bearing(cam, q - jnp.array([0.0, 0.05]), sp, sr)
    assert np.all(np.asarray(s_below) > 10_000) and np.all(np.isinf(np.asarray(s_above)))
    # the sampled curve lies on the same cone
    curve = np.asarray(horizon_curve(cam, sp, sr))
    curve = curve[np.all(np.isfinite(curve), -1) & np.asarray(in_image(cam, jnp.asarray(curve)))]
    assert len(curve) > 100
    assert np.max(np.abs(np.asarray(horizon_elevation_residual_rad(cam, jnp.asarray(curve), sp, sr)))) < 1e-12


def test_horizon_is_curved_not_a_line(thesis_camera):
    """Even without roll, distortion bends the horizon (DESIGN §4): the ends sag by pixels."""
    u = jnp.array([0.0, 351.5, 703.0])
    v = np.asarray(horizon_v_at_u(thesis_camera, u))
    assert v[0] - v[1] > 5 and v[0] == pytest.approx(v[2], abs=1e-6)


def test_horizon_distance_beyond_is_not_visible(thesis_camera):
    s_h = float(horizon_distance_m(thesis_camera))
    q = np.asarray(range_bearing_to_pixel(thesis_camera, jnp.array([0.99 * s_h, 1.01 * s_h]), 0.0))
    assert np.all(np.isfinite(q[0])) and np.all(np.isnan(q[1]))


def test_range_sensitivity_table_of_design(fullhd_camera):
    """One pixel nearer/farther at 3 km for f = 935 px changes the range by ≈ −9.8% / +12.3% (DESIGN §4)."""
    cam = Camera.make("LENSMODEL_PINHOLE", [935.0, 935.0, 959.5, 539.5], (1920, 1080), height_m=30.0, pitch_deg=0.0)
    q = range_bearing_to_pixel(cam, 3000.0, 0.0)
    s_near, _ = pixel_to_range_bearing(cam, q + jnp.array([0.0, 1.0]))
    s_far, _ = pixel_to_range_bearing(cam, q - jnp.array([0.0, 1.0]))
    assert float(s_near) / 3000 - 1 == pytest.approx(-0.098, abs=0.002)
    assert float(s_far) / 3000 - 1 == pytest.approx(0.123, abs=0.003)


def test_gradients_of_pixel_to_range(thesis_camera):
    cam = thesis_camera
    q = jnp.array([420.0, 250.0])
    f = lambda h: pixel_to_range_bearing(Camera.make(cam.lensmodel, cam.intrinsics, cam.imagersize, height_m=h,
                                                     pitch_deg=-15.0), q)[0]
    g = float(jax.grad(f)(30.0))
    fd = (float(f(30.001)) - float(f(29.999))) / 0.002
    assert g == pytest.approx(fd, rel=1e-5)


# ----------------------------------------------------------------------------- thesis flat model

def _thesis_flat():
    return ThesisFlat.from_fov((704, 576), 82.0, 60.0, 30.0, -15.0)


def test_thesis_flat_is_eq_6_to_14():
    m = _thesis_flat()
    assert m.f_v_px == pytest.approx(288 / np.tan(np.radians(30)))  # eq. 14
    # centre column, row n pixels below the centre: β = 15° + atan(n / dist_pinhole) (eq. 11), d = h / tan β (eq. 6)
    n = 100.0
    s, b = (float(x) for x in flat.pixel_to_range_bearing(m, jnp.array([351.5, 287.5 + n])))
    assert s == pytest.approx(30.0 / np.tan(np.radians(15.0) + np.arctan(n / m.f_v_px)), rel=1e-12)
    assert b == 0.0
    # sideways: d / cos α
    s2, b2 = (float(x) for x in flat.pixel_to_range_bearing(m, jnp.array([351.5 + 200, 287.5 + n])))
    alpha = np.arctan(200 / m.f_h_px)
    assert s2 == pytest.approx(s / np.cos(alpha), rel=1e-12) and b2 == pytest.approx(alpha, rel=1e-12)
    # above the horizontal: no range
    assert np.isinf(float(flat.pixel_to_range_bearing(m, jnp.array([351.5, 0.0]))[0]))


def test_thesis_horizon_correction_maps_horizon_to_horizon_distance():
    m = flat.with_horizon_correction(_thesis_flat(), jnp.array([351.5, 160.0]))
    s, _ = flat.pixel_to_range_bearing(m, jnp.array([351.5, 160.0]))
    assert float(s) == pytest.approx(float(earth.horizon_distance_m(30.0, earth.EARTH_RADIUS_M)), rel=1e-9)


def test_thesis_flat_underestimates_like_design(fullhd_camera):
    """Fed the true depression of sea points, the flat model gives 998 / 2940 / 4731 / 8146 m."""
    cam = Camera.make("LENSMODEL_PINHOLE", [935.0, 935.0, 959.5, 539.5], (1920, 1080), height_m=30.0, pitch_deg=-3.0)
    m = ThesisFlat(height_m=30.0, pitch_rad=float(cam.pitch_rad), yaw_rad=0.0, f_h_px=935.0, f_v_px=935.0,
                   imagersize=(1920, 1080), lensmodel=cam.lensmodel, intrinsics=cam.intrinsics)
    for s, ref in [(1000, 998), (3000, 2940), (5000, 4731), (10000, 8146)]:
        q = range_bearing_to_pixel(cam, float(s), 0.0)
        assert float(flat.pixel_to_range_bearing(m, q)[0]) == pytest.approx(ref, abs=0.6)


def test_rotations_given_per_point_equal_the_attitude_form():
    """``R=`` (the fit's per-frame rotations gathered per point) gives the ship-attitude form's
    numbers; the written-out rotation product equals numpy's."""
    import jax.numpy as jnp
    from seaeye_calib.geometry import camera as camgeom
    cam = camgeom.Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0],
                              (1920, 1080), height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0)
    rng = np.random.default_rng(0)
    p, r = rng.uniform(-0.05, 0.05, 50), rng.uniform(-0.05, 0.05, 50)
    R = camgeom.R_level_cam(cam, jnp.asarray(p), jnp.asarray(r))
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(np.asarray(camgeom._apply(R, v)), np.einsum("nij,nj->ni", np.asarray(R), v), atol=1e-15)
    np.testing.assert_allclose(np.asarray(camgeom._apply(R, v, transpose=True)),
                               np.einsum("nji,nj->ni", np.asarray(R), v), atol=1e-15)
    q = np.stack([rng.uniform(0, 1919, 50), rng.uniform(560, 1079, 50)], -1)
    np.testing.assert_array_equal(np.asarray(camgeom.horizon_elevation_residual_rad(cam, q, R=R)),
                                  np.asarray(camgeom.horizon_elevation_residual_rad(cam, q, p, r)))
    s, b = rng.uniform(300, 8000, 50), rng.uniform(-0.7, 0.7, 50)
    np.testing.assert_array_equal(np.asarray(camgeom.range_bearing_to_pixel(cam, s, b, R=R)),
                                  np.asarray(camgeom.range_bearing_to_pixel(cam, s, b, p, r)))
