"""What a detector may know about one frame: ``FrameScene`` from the camera at this frame's attitude.

The callables evaluate the JAX geometry on the few points a detector asks about; arrays are padded to
power-of-two lengths so that a run compiles each function a handful of times, not once per frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.vision.detection import FrameScene
from seaeye_calib.jaxconfig import pad_to, padded_length


@jax.jit
def _range_scale(cam: Camera, u, v, pitch, roll):
    """Range (m) of the sea under (u, v) and pixels per metre of height of an upright object there.

    An upright segment of height A at surface range s, seen at depression δ, subtends A·cos²δ / s rad
    (the slant distance is s / cos δ and the segment is tilted by δ from the image plane's normal);
    dividing by |∂δ/∂v| (rad per pixel row, central difference over one row) gives pixels.
    """
    s, _ = camgeom.uv_to_range_bearing(cam, u, v, pitch, roll)
    _, d_lo = camgeom.uv_to_azimuth_depression(cam, u, v - 0.5, pitch, roll)
    _, d_hi = camgeom.uv_to_azimuth_depression(cam, u, v + 0.5, pitch, roll)
    _, d = camgeom.uv_to_azimuth_depression(cam, u, v, pitch, roll)
    rad_per_row = jnp.abs(d_hi - d_lo)
    ok = jnp.isfinite(s)
    ppm = jnp.cos(d) ** 2 / (s * rad_per_row)
    return jnp.stack([jnp.where(ok, s, jnp.nan), jnp.where(ok, ppm, jnp.nan)])



def range_and_scale(cam: Camera, u, v, pitch_rad=0.0, roll_rad=0.0):
    """(range_m, px_per_m) at waterline pixels (u, v) (numpy arrays, broadcast); NaN above the horizon."""
    u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
    shape = u.shape
    n = u.size
    m = padded_length(n, 16)
    uu, vv = pad_to(u.ravel(), m, 0.0), pad_to(v.ravel(), m, float(cam.imagersize[1] - 1))
    # numpy arguments and one (2, m) result: a detector calls this per candidate, and building
    # JAX arrays around the call costs more than the call
    out = np.asarray(_range_scale(cam, uu, vv, np.float64(pitch_rad), np.float64(roll_rad)))
    return out[0, :n].reshape(shape), out[1, :n].reshape(shape)


def horizon_rows(cam: Camera, pitch_rad=0.0, roll_rad=0.0) -> np.ndarray:
    """(W,) horizon row at every integer column for the camera at this attitude (NaN where absent)."""
    w, h = cam.imagersize
    v = np.asarray(camgeom.horizon_v_at_u(cam, jnp.arange(w, dtype=float), float(pitch_rad), float(roll_rad)))
    return np.where((v >= -0.5) & (v <= h - 0.5), v, np.nan)


def frame_scene(cam: Camera, pitch_rad=0.0, roll_rad=0.0, *, horizon_v: np.ndarray | None = None) -> FrameScene:
    """The FrameScene of one frame seen by ``cam`` at ship attitude (pitch, roll).

    ``horizon_v``: (W,) rows of the detected horizon; when None the camera model's horizon at this
    attitude is used.
    """
    if horizon_v is None:
        horizon_v = horizon_rows(cam, pitch_rad, roll_rad)
    return FrameScene(
        horizon_v=np.asarray(horizon_v, float),
        px_per_m=lambda u, v: range_and_scale(cam, u, v, pitch_rad, roll_rad)[1],
        range_m=lambda u, v: range_and_scale(cam, u, v, pitch_rad, roll_rad)[0],
    )
