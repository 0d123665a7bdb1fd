"""Named camera parameters in file units, for fitting and for covariance propagation.

Names (the ``--free`` list of ``calibrate`` and the ``covariance.parameters`` of camera.json) and
their units as written in files:

    f            px    one focal length: fx = f, fy = f · (fy/fx of the base camera)
    fx, fy       px
    cx, cy       px
    k1 … k6, p1, p2     dimensionless (mrcal/OpenCV distortion)
    height       m
    pitch, roll, yaw    degrees (mount; geometry/rotation.py conventions)
    refraction   dimensionless k of R_eff = R / (1 − k)

``get_params(cam, names)`` and ``with_params(cam, names, values)`` are pure and differentiable, so
d(product)/d(parameter) comes from ``jax.jacfwd`` of a function of the parameter vector.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.lens import LENSMODEL_NPARAMS

_INTRINSIC_INDEX = {"fx": 0, "fy": 1, "cx": 2, "cy": 3, "k1": 4, "k2": 5, "p1": 6, "p2": 7, "k3": 8,
                    "k4": 9, "k5": 10, "k6": 11}
_MOUNT = {"height": ("height_m", 1.0), "pitch": ("pitch_rad", jnp.pi / 180), "roll": ("roll_rad", jnp.pi / 180),
          "yaw": ("yaw_rad", jnp.pi / 180), "refraction": ("refraction_k", 1.0)}
PARAMETER_NAMES = ("f",) + tuple(_INTRINSIC_INDEX) + tuple(_MOUNT)
LENS_NAMES = ("f",) + tuple(_INTRINSIC_INDEX)   # the parameters of the lens (the rest: the mount)
UNITS = {**{n: "px" for n in ("f", "fx", "fy", "cx", "cy")}, **{n: "" for n in ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")},
         "height": "m", "pitch": "deg", "roll": "deg", "yaw": "deg", "refraction": ""}


def check_names(names, lensmodel: str) -> None:
    """ValueError for unknown names, names the lens model lacks, or f together with fx/fy."""
    n = LENSMODEL_NPARAMS[lensmodel]
    for name in names:
        if name not in PARAMETER_NAMES:
            raise ValueError(f"unknown parameter {name!r}; expected some of {', '.join(PARAMETER_NAMES)}")
        if name in _INTRINSIC_INDEX and _INTRINSIC_INDEX[name] >= n:
            have = [k for k, i in _INTRINSIC_INDEX.items() if i >= 4 and i < n]
            raise ValueError(f"parameter {name!r} does not exist in {lensmodel}: its distortion parameters are "
                             f"{', '.join(have) or 'none'}")
    if "f" in names and ("fx" in names or "fy" in names):
        raise ValueError("give either 'f' (one focal length) or 'fx'/'fy', not both")
    if len(set(names)) != len(names):
        raise ValueError(f"repeated parameter names in {list(names)}")


def get_params(cam: Camera, names) -> jnp.ndarray:
    """The values of ``names`` (file units) as a vector."""
    out = []
    for name in names:
        if name == "f":
            out.append(cam.intrinsics[0])
        elif name in _INTRINSIC_INDEX:
            out.append(cam.intrinsics[_INTRINSIC_INDEX[name]])
        else:
            field, scale = _MOUNT[name]
            out.append(getattr(cam, field) / scale)
    return jnp.stack(out) if out else jnp.zeros((0,))


def with_params(cam: Camera, names, values) -> Camera:
    """A copy of ``cam`` with the named parameters set to ``values`` (file units)."""
    intr = cam.intrinsics
    updates = {}
    for i, name in enumerate(names):
        x = values[i]
        if name == "f":
            aspect = cam.intrinsics[1] / cam.intrinsics[0]
            intr = intr.at[0].set(x).at[1].set(x * aspect)
        elif name in _INTRINSIC_INDEX:
            intr = intr.at[_INTRINSIC_INDEX[name]].set(x)
        else:
            field, scale = _MOUNT[name]
            updates[field] = x * scale
    cam = eqx.tree_at(lambda c: c.intrinsics, cam, intr)
    for field, x in updates.items():
        cam = eqx.tree_at(lambda c, f=field: getattr(c, f), cam, jnp.asarray(x, float))
    return cam
