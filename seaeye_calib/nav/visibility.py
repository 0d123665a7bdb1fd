"""Which AIS targets the camera could see, and where their waterline should be in the image.

* ``predict_px`` — the waterline pixel of sea points at (range, relative bearing) for a frame's ship
  attitude and an own-heading correction, by the geometry core (``range_bearing_to_pixel``);
  NaN where the point cannot be seen (beyond the horizon, behind the camera, outside the lens).
* ``visibility`` — per target: ``could_see`` (range below the camera's horizon distance plus the
  target's own: the horizon distance of its top ``target_height_m`` above the sea, and the bearing
  inside the field of view with a margin: the target's horizon point projects within ``margin_px``
  of the image's left/right edges), and ``waterline_visible`` (its waterline pixel exists and lies
  in the image, ``margin_px`` included). A target that could be seen but whose waterline is beyond
  the horizon is *hull-down*: it cannot give a matched point.

Units: metres, degrees at this interface (relative bearing clockwise from the bow), radians for the
attitude arguments (as the geometry core takes them). ``heading_offset_rad`` is the own-heading
error, true − measured: the target's true relative bearing is the measured one minus it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from seaeye_calib.jaxconfig import pad_to, padded_length


@dataclass(frozen=True)
class VisibilityOptions:
    target_height_m: float = 10.0
    margin_px: float = 32.0


def horizon_distance_m(camera) -> float:
    from seaeye_calib.geometry import horizon_distance_m as _h
    return float(_h(camera))


def target_horizon_m(camera, target_height_m: float) -> float:
    """Horizon distance of a point ``target_height_m`` above the sea, on the camera's effective Earth."""
    r = float(camera.r_eff_m)
    return r * math.acos(r / (r + target_height_m))


@functools.lru_cache(maxsize=1)
def _projector():
    import jax
    from seaeye_calib.geometry import range_bearing_to_pixel
    return jax.jit(range_bearing_to_pixel)



def predict_px(camera, range_m, rel_bearing_deg, ship_pitch_rad=0.0, ship_roll_rad=0.0,
               heading_offset_rad=0.0) -> np.ndarray:
    """(..., 2) waterline pixels (float64 numpy), NaN where not visible. Inputs broadcast.

    One jit-compiled call of ``geometry.range_bearing_to_pixel`` on inputs padded to a power of two
    (a new length would otherwise compile anew)."""
    r, b, p, rl, h = np.broadcast_arrays(np.asarray(range_m, float), np.asarray(rel_bearing_deg, float),
                                         np.asarray(ship_pitch_rad, float), np.asarray(ship_roll_rad, float),
                                         np.asarray(heading_offset_rad, float))
    shape = r.shape
    n = r.size
    if n == 0:
        return np.zeros(shape + (2,))
    m = padded_length(n, 256)

    def pad(x, fill):
        return pad_to(np.asarray(x, float).reshape(-1), m, fill)

    b_rad = np.radians(b) - h
    q = _projector()(camera, pad(r, 1000.0), pad(b_rad, 0.0), pad(p, 0.0), pad(rl, 0.0))
    return np.asarray(q, float)[:n].reshape(shape + (2,))


def in_image(camera, q_px: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
    w, h = camera.imagersize
    u, v = q_px[..., 0], q_px[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= -0.5 - margin_px) & (u <= w - 0.5 + margin_px) & (v >= -0.5 - margin_px) & (v <= h - 0.5 + margin_px)


@dataclass
class Visibility:
    q_px: np.ndarray              # (N, 2) predicted waterline pixel (NaN when hull-down / behind)
    could_see: np.ndarray         # (N,) bool
    waterline_visible: np.ndarray  # (N,) bool


def visibility(camera, range_m, rel_bearing_deg, ship_pitch_rad=0.0, ship_roll_rad=0.0, heading_offset_rad=0.0,
               options: VisibilityOptions | None = None) -> Visibility:
    """See the module docstring. Arrays of N targets; attitude arguments scalars or (N,)."""
    options = options or VisibilityOptions()
    r = np.asarray(range_m, float)
    b = np.asarray(rel_bearing_deg, float)
    s_h = horizon_distance_m(camera)
    reach = s_h + target_horizon_m(camera, options.target_height_m)
    # the pixel of each target's waterline, and of its bearing on the horizon (for the field of view)
    r_fov = np.minimum(r, 0.999 * s_h)
    both = predict_px(camera, np.stack([r, r_fov]), np.stack([b, b]), ship_pitch_rad, ship_roll_rad,
                      heading_offset_rad)
    q, q_fov = both[0], both[1]
    w = camera.imagersize[0]
    with np.errstate(invalid="ignore"):
        in_fov = np.isfinite(q_fov[:, 0]) & (q_fov[:, 0] >= -0.5 - options.margin_px) & \
            (q_fov[:, 0] <= w - 0.5 + options.margin_px)
    could = (r < reach) & in_fov
    wl = np.isfinite(q[:, 0]) & in_image(camera, q, options.margin_px) & could
    return Visibility(q, could, wl)
