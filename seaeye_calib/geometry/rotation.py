"""Mount and ship-attitude rotations (pure JAX, broadcasting over leading axes).

Frames (docs/conventions.md):

* camera: x right, y down, z forward (OpenCV/mrcal);
* ship body: x to the bow, y to starboard, z down (at the camera);
* level: x along the bow projected onto the horizontal, y to starboard, z down.

The camera is fixed to the ship by the mount (yaw ψ, pitch θ, roll φ), and the ship moves with its
per-frame attitude (pitch p, roll r) relative to level:

    R_level_cam = R_level_ship(p, r) · R_ship_cam(ψ, θ, φ)
    R_level_ship(p, r) = Ry(p) · Rx(r)
    R_ship_cam(ψ, θ, φ) = Rz(ψ) · Ry(θ) · Rx(φ) · M,   M = [[0,0,1],[1,0,0],[0,1,0]]

M maps the camera's axes onto a forward-looking body (z_cam → bow, x_cam → starboard, y_cam →
down). Signs, checked by behaviour in the tests: ψ > 0 turns the optical axis to starboard; θ < 0
looks down (the thesis camera has θ = −15°); φ > 0 turns the image's right side down, so the
horizon's right end appears higher in the image; the ship's p > 0 raises the bow, r > 0 lowers
starboard. Ship motion is applied about the ship's axes, not the camera's: with a yawed or tilted
camera a ship roll also moves the horizon's height and the camera's azimuth, as it does at sea.

``R_a_b`` maps a vector's coordinates in frame b into frame a: v_a = R_a_b @ v_b.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

M_SHIP_CAM0 = jnp.array([[0.0, 0.0, 1.0],
                         [1.0, 0.0, 0.0],
                         [0.0, 1.0, 0.0]])


def _stack33(a):
    return jnp.stack([jnp.stack(row, axis=-1) for row in a], axis=-2)


def rot_x(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    """Right-handed rotation by a (rad) about x: y turns towards z."""
    a = jnp.asarray(a, float)
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return _stack33([[o, z, z], [z, c, -s], [z, s, c]])


def rot_y(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    """Right-handed rotation by a (rad) about y. In a z-down frame a > 0 raises x."""
    a = jnp.asarray(a, float)
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return _stack33([[c, z, s], [z, o, z], [-s, z, c]])


def rot_z(a: Float[Array, "*b"]) -> Float[Array, "*b 3 3"]:
    """Right-handed rotation by a (rad) about z: x turns towards y (in a z-down frame, to starboard)."""
    a = jnp.asarray(a, float)
    c, s, o, z = jnp.cos(a), jnp.sin(a), jnp.ones_like(a), jnp.zeros_like(a)
    return _stack33([[c, -s, z], [s, c, z], [z, z, o]])


def R_ship_cam(yaw_rad, pitch_rad, roll_rad) -> Float[Array, "*b 3 3"]:
    """Mount rotation: camera frame → ship body frame, from the mount's yaw, pitch, roll (rad)."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad) @ M_SHIP_CAM0


def R_level_ship(ship_pitch_rad, ship_roll_rad) -> Float[Array, "*b 3 3"]:
    """Ship attitude: ship body frame → level frame, from the ship's pitch and roll (rad)."""
    return rot_y(ship_pitch_rad) @ rot_x(ship_roll_rad)


def R_level_cam(yaw_rad, pitch_rad, roll_rad, ship_pitch_rad=0.0, ship_roll_rad=0.0
                ) -> Float[Array, "*b 3 3"]:
    """Camera frame → level frame for a mount (ψ, θ, φ) on a ship at attitude (p, r); all rad."""
    return R_level_ship(ship_pitch_rad, ship_roll_rad) @ R_ship_cam(yaw_rad, pitch_rad, roll_rad)


def ypr_from_R_ship_cam(R: Float[Array, "*b 3 3"]):
    """Inverse of ``R_ship_cam``: (yaw, pitch, roll) in rad, pitch in [−π/2, π/2].

    Singular (gimbal lock) only for a camera looking straight up or down.
    """
    B = R @ jnp.swapaxes(M_SHIP_CAM0, -1, -2)  # = Rz(ψ) Ry(θ) Rx(φ)
    yaw = jnp.arctan2(B[..., 1, 0], B[..., 0, 0])
    pitch = jnp.arcsin(jnp.clip(-B[..., 2, 0], -1.0, 1.0))
    roll = jnp.arctan2(B[..., 2, 1], B[..., 2, 2])
    return yaw, pitch, roll


def v_level_from_azimuth_depression(azimuth_rad, depression_rad) -> Float[Array, "*b 3"]:
    """Unit direction in the level frame for an azimuth (clockwise from the bow) and a depression
    below the horizontal (rad, > 0 looking down)."""
    azimuth_rad, depression_rad = jnp.broadcast_arrays(jnp.asarray(azimuth_rad, float),
                                                       jnp.asarray(depression_rad, float))
    cd = jnp.cos(depression_rad)
    return jnp.stack([cd * jnp.cos(azimuth_rad), cd * jnp.sin(azimuth_rad), jnp.sin(depression_rad)],
                     axis=-1)


def azimuth_depression_from_v_level(v_level: Float[Array, "*b 3"]):
    """(azimuth, depression) in rad of level-frame directions (any length).

    azimuth = atan2(y, x) in (−π, π], clockwise from the bow; depression = atan2(z, √(x² + y²)),
    positive below the horizontal.
    """
    x, y, z = v_level[..., 0], v_level[..., 1], v_level[..., 2]
    return jnp.arctan2(y, x), jnp.arctan2(z, jnp.sqrt(x * x + y * y))
