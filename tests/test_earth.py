"""The sea sphere with refraction against the closed forms and checked values of DESIGN §4."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seaeye_calib.geometry import earth

R = 6_371_000.0
R13 = earth.effective_radius_m(R, 0.13)


@pytest.mark.parametrize("k, dip_arcmin, horizon_km", [(0.0, 10.55, 19.55), (0.13, 9.84, 20.96)])
def test_dip_and_horizon_distance(k, dip_arcmin, horizon_km):
    r_eff = earth.effective_radius_m(R, k)
    assert np.degrees(float(earth.dip_rad(30.0, r_eff))) * 60 == pytest.approx(dip_arcmin, abs=0.005)
    assert float(earth.horizon_distance_m(30.0, r_eff)) / 1000 == pytest.approx(horizon_km, abs=0.005)
    # closed form cos δ = R / (R + h)
    assert float(earth.dip_rad(30.0, r_eff)) == pytest.approx(np.arccos(r_eff / (r_eff + 30.0)), rel=1e-9)


def test_almanac_dip_is_k_016():
    """The nautical almanac's dip 1.76'·√h corresponds to k ≈ 0.16."""
    r_eff = earth.effective_radius_m(R, 0.16)
    assert np.degrees(float(earth.dip_rad(30.0, r_eff))) * 60 == pytest.approx(1.76 * np.sqrt(30), rel=0.01)


@pytest.mark.parametrize("s, flat", [(1000, 998), (3000, 2940), (5000, 4731), (10000, 8146)])
def test_flat_sea_error_of_true_depression(s, flat):
    """d = h / tan δ for the true depression of a sea point: the thesis model's error (DESIGN §4)."""
    d = float(earth.depression_of_range(s, 30.0, R13))
    assert 30.0 / np.tan(d) == pytest.approx(flat, abs=0.6)


def test_depression_closed_form_and_small_angle():
    s = np.array([200.0, 1000.0, 5000.0, 15000.0])
    phi = s / R13
    ref = np.arctan2(R13 + 30.0 - R13 * np.cos(phi), R13 * np.sin(phi))
    np.testing.assert_allclose(np.asarray(earth.depression_of_range(s, 30.0, R13)), ref, rtol=1e-7)
    far = s >= 1000.0  # the small-angle form h/s + s/(2R) holds once h/s is small
    np.testing.assert_allclose(np.asarray(earth.depression_of_range(s, 30.0, R13))[far],
                               (30.0 / s + s / (2 * R13))[far], rtol=2e-3)


@settings(max_examples=60, deadline=None)
@given(h=st.floats(2.0, 120.0), frac=st.floats(0.001, 0.995), k=st.floats(0.0, 0.2))
def test_range_of_depression_inverts_depression(h, frac, k):
    r_eff = earth.effective_radius_m(R, k)
    s = frac * float(earth.horizon_distance_m(h, r_eff))
    d = earth.depression_of_range(s, h, r_eff)
    assert float(earth.range_of_depression(d, h, r_eff)) == pytest.approx(s, rel=1e-8, abs=1e-6)


def test_rays_at_or_above_the_dip_miss_the_sea():
    dip = float(earth.dip_rad(30.0, R13))
    out = np.asarray(earth.range_of_depression(jnp.array([dip * 0.999, 0.0, -0.1, dip * 1.001]), 30.0, R13))
    assert np.all(np.isinf(out[:3])) and np.isfinite(out[3])


def test_gradient_is_finite_and_matches_finite_differences():
    f = lambda d: earth.range_of_depression(d, 30.0, R13)
    for s in [500.0, 3000.0, 12000.0]:
        d = earth.depression_of_range(s, 30.0, R13)
        g = float(jax.grad(f)(d))
        eps = 1e-9
        fd = (float(f(d + eps)) - float(f(d - eps))) / (2 * eps)
        assert g == pytest.approx(fd, rel=1e-4)
    # above the dip the range is +inf and the gradient must not be NaN (it is 0)
    assert float(jax.grad(f)(jnp.asarray(0.0))) == 0.0
