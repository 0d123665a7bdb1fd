"""Mount and ship attitude: behavioural sign checks (DESIGN §3) and round trips."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seaeye_calib.geometry import Camera, horizon_v_at_u, rotation

Z_CAM = jnp.array([0.0, 0.0, 1.0])


def _principal_ray(yaw=0.0, pitch=0.0, roll=0.0, sp=0.0, sr=0.0):
    R = rotation.R_level_cam(*np.radians([yaw, pitch, roll, sp, sr]))
    az, dep = rotation.azimuth_depression_from_v_level(R @ Z_CAM)
    return np.degrees(float(az)), -np.degrees(float(dep))  # azimuth, elevation


def test_pitch_minus_15_looks_15_down():
    az, el = _principal_ray(pitch=-15.0)
    assert az == pytest.approx(0.0, abs=1e-12) and el == pytest.approx(-15.0, abs=1e-12)


def test_yaw_positive_is_starboard():
    az, el = _principal_ray(yaw=10.0, pitch=-15.0)
    assert az == pytest.approx(10.0, abs=1e-9) and el == pytest.approx(-15.0, abs=1e-9)


def test_camera_axes_at_zero_mount():
    R = np.asarray(rotation.R_level_cam(0.0, 0.0, 0.0))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # image right = starboard
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-15)  # image down = down
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-15)  # optical axis = bow


@pytest.mark.parametrize("kind", ["mount", "ship"])
def test_roll_positive_raises_the_right_end_of_the_horizon(kind):
    cam = Camera.make("LENSMODEL_PINHOLE", [500.0, 500.0, 351.5, 287.5], (704, 576), height_m=30.0,
                      pitch_deg=-15.0, roll_deg=2.0 if kind == "mount" else 0.0)
    sr = np.radians(2.0) if kind == "ship" else 0.0
    v_left, v_right = np.asarray(horizon_v_at_u(cam, jnp.array([0.0, 703.0]), 0.0, sr))
    assert v_right < v_left - 10


def test_ship_pitch_bow_up_moves_horizon_down_in_image():
    cam = Camera.make("LENSMODEL_PINHOLE", [500.0, 500.0, 351.5, 287.5], (704, 576), height_m=30.0, pitch_deg=-15.0)
    v0 = float(horizon_v_at_u(cam, jnp.array(351.5)))
    v1 = float(horizon_v_at_u(cam, jnp.array(351.5), np.radians(1.0), 0.0))
    assert v1 > v0 + 5  # bow up: the camera looks higher, the horizon drops in the image


def test_ship_roll_with_pitched_camera_moves_azimuth():
    """Ship motion acts about the ship's axes: a down-looking camera's azimuth moves with ship roll."""
    az, _ = _principal_ray(pitch=-15.0, sr=3.0)
    assert az == pytest.approx(-np.degrees(np.arctan(np.tan(np.radians(15.0)) * np.sin(np.radians(3.0)))), abs=1e-6)


@settings(max_examples=80, deadline=None)
@given(yaw=st.floats(-179, 179), pitch=st.floats(-85, 85), roll=st.floats(-179, 179))
def test_ypr_round_trip(yaw, pitch, roll):
    R = rotation.R_ship_cam(*np.radians([yaw, pitch, roll]))
    y, p, r = (np.degrees(float(a)) for a in rotation.ypr_from_R_ship_cam(R))
    R2 = rotation.R_ship_cam(*np.radians([y, p, r]))
    np.testing.assert_allclose(np.asarray(R2), np.asarray(R), atol=1e-12)
    assert p == pytest.approx(pitch, abs=1e-8)


def test_rotations_are_orthonormal_and_broadcast():
    a = np.linspace(-1, 1, 12).reshape(3, 4)
    R = np.asarray(rotation.R_level_cam(a, a / 2, a / 3, a / 4, a / 5))
    assert R.shape == (3, 4, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
