"""Camera files: ``camera.json`` (``seaeye-camera/1``), INIT files, and mrcal ``.cameramodel``.

Readers validate everything users write and raise ``CameraFileError`` naming the file, the key and
what was expected; writers are atomic. The in-memory form is ``CameraFile``: a
``geometry.Camera`` plus the optional ``covariance`` and ``fit`` blocks of camera.json.

camera.json (INTERFACES.md)::

    {"format": "seaeye-camera/1", "imagersize": [W, H], "lensmodel": "LENSMODEL_OPENCV5",
     "intrinsics": [fx, fy, cx, cy, k1, k2, p1, p2, k3],
     "mount": {"height_m": 30.0, "pitch_deg": -15.0, "roll_deg": 0.0, "yaw_deg": 0.0},
     "earth": {"radius_m": 6371000.0, "refraction_k": 0.13},
     "covariance": {"parameters": [...], "matrix": [[...]]},   optional
     "fit": {...}}                                              optional

INIT is the same, except that ``intrinsics`` may be replaced by ``hfov_deg`` (and optionally
``vfov_deg`` or ``pixel_aspect``): a datasheet guess, turned into a centred lens with
fx = (W/2) / tan(hfov/2), fy = fx · pixel_aspect when given, else from vfov (fy = fx when neither
is given), and zero distortion. ``lensmodel`` then defaults to
``LENSMODEL_OPENCV5`` so that distortion can be fitted.

Covariance units are those of the parameters as written in the file (geometry/parameters.py):
pixels for intrinsics, metres for height, degrees for angles, none for refraction.

Unknown keys: a top-level key not in ``OWNED_KEYS`` (e.g. ``"vessel"``, ``"camera_serial"``) is
read into ``CameraFile.extra`` and written back unchanged, after seaeye's keys. A key in
``OWNED_KEYS`` is only ever written from the ``CameraFile``'s fields, so a rewrite never carries a
stale copy of one. ``mount``, ``earth``, ``covariance`` and ``fit`` are seaeye's objects and are
rewritten whole: unknown keys inside them are not kept.
"""

from __future__ import annotations

import json
import math
import re
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from seaeye_calib.atomic import atomic_open, atomic_path
from seaeye_calib.errors import CameraFileError
from seaeye_calib.geometry import Camera
from seaeye_calib.geometry.lens import LENSMODEL_NPARAMS

FORMAT = "seaeye-camera/1"

# Every top-level key seaeye reads or writes. These are replaced on a rewrite, never copied from the
# old file: the INIT-only hfov_deg/vfov_deg/pixel_aspect because they became ``intrinsics`` (a second,
# stale lens beside them otherwise), the rest because the writer knows their new values (a refit's
# covariance and fit describe the new camera, not the old one).
OWNED_KEYS = frozenset({"format", "imagersize", "lensmodel", "intrinsics", "hfov_deg", "vfov_deg", "pixel_aspect",
                        "mount", "earth", "covariance", "fit", "valid_intrinsics_region"})


@dataclass
class CameraFile:
    """A camera and what its file says about how well it is known."""

    camera: Camera
    covariance: dict | None = None  # {"parameters": [names], "matrix": [[...]]}
    fit: dict | None = None
    valid_intrinsics_region: list | None = None  # mrcal's polygon (u, v) where the lens is trusted
    extra: dict = field(default_factory=dict)  # unknown top-level keys (not in OWNED_KEYS), kept on rewrite
    aspect_from: str = "intrinsics"  # INIT: what gave fy/fx ("intrinsics", "pixel_aspect", "fovs", "square")


# ----------------------------------------------------------------------------------------- reading

def _num(path, d, key, *, where=None, lo=None, hi=None, lo_open=False, hi_open=False, default=None):
    name = f"{where}.{key}" if where else key
    if key not in d:
        if default is not None:
            return float(default)
        raise CameraFileError(path, "missing (a number is required)", key=name)
    x = d[key]
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise CameraFileError(path, f"expected a finite number, got {x!r}", key=name)
    x = float(x)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise CameraFileError(path, f"{x!r} is out of range: must be {'>' if lo_open else '>='} {lo}", key=name)
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise CameraFileError(path, f"{x!r} is out of range: must be {'<' if hi_open else '<='} {hi}", key=name)
    return x


_BINARY_KINDS = ((b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"PK\x03\x04", "a zip archive (.npz?)"),
                 (b"\x93NUMPY", "a numpy array"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
                 (b"RIFF", "a RIFF file (an AVI video?)"))


def _load_json(path) -> dict:
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise CameraFileError(path, f"cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8-sig")   # (a BOM, as some Windows editors write, is no error)
    except UnicodeDecodeError as e:
        kind = next((k for sig, k in _BINARY_KINDS if raw.startswith(sig)), None)
        if kind is not None:
            raise CameraFileError(path, f"not a text file: it is {kind}, a camera file is JSON (camera.json, an "
                                        "INIT) or a mrcal .cameramodel") from None
        if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            raise CameraFileError(path, "UTF-16 text (as Windows Notepad's \"Unicode\" saves it): save it as "
                                        "UTF-8") from None
        raise CameraFileError(path, f"not UTF-8 text (byte {e.start}): save it as UTF-8, or is it a camera "
                                    "file at all?") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise CameraFileError(path, f"not valid JSON: {e.msg}", line=e.lineno) from None
    if not isinstance(d, dict):
        raise CameraFileError(path, f"expected a JSON object at the top level, got {type(d).__name__}")
    return d


def _imagersize(path, d):
    s = d.get("imagersize")
    if (not isinstance(s, list) or len(s) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in s)):
        raise CameraFileError(path, f"expected [W, H], two positive integers, got {s!r}", key="imagersize")
    return int(s[0]), int(s[1])


def _lensmodel(path, d, default=None):
    lm = d.get("lensmodel", default)
    if lm is None:
        raise CameraFileError(path, "missing", key="lensmodel")
    if lm not in LENSMODEL_NPARAMS:
        raise CameraFileError(path, f"unknown lens model {lm!r}; expected one of {', '.join(LENSMODEL_NPARAMS)}",
                              key="lensmodel")
    return lm


def _intrinsics(path, d, lensmodel, imagersize):
    x = d["intrinsics"]
    n = LENSMODEL_NPARAMS[lensmodel]
    if (not isinstance(x, list) or len(x) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in x)):
        raise CameraFileError(path, f"{lensmodel} takes a list of {n} finite numbers, got {x!r}", key="intrinsics")
    if x[0] <= 0 or x[1] <= 0:
        raise CameraFileError(path, f"focal lengths fx, fy must be > 0 px, got {x[0]!r}, {x[1]!r}", key="intrinsics")
    w, h = imagersize
    if not (-w <= x[2] <= 2 * w and -h <= x[3] <= 2 * h):
        raise CameraFileError(path, f"principal point ({x[2]}, {x[3]}) is far outside the {w}×{h} image",
                              key="intrinsics")
    return np.asarray(x, float)


def _intrinsics_from_fov(path, d, lensmodel, imagersize):
    w, h = imagersize
    hfov = _num(path, d, "hfov_deg", lo=0.0, hi=180.0, lo_open=True, hi_open=True)
    fx = (w / 2) / math.tan(math.radians(hfov) / 2)
    if "pixel_aspect" in d:
        # fy / fx from the sensor's datasheet: with a distorted lens this beats the ratio implied by
        # two FOVs, which pinhole arithmetic gets wrong (barrel distortion shrinks the edges unevenly)
        fy = fx * _num(path, d, "pixel_aspect", lo=0.2, hi=5.0)
    elif "vfov_deg" in d:
        vfov = _num(path, d, "vfov_deg", lo=0.0, hi=180.0, lo_open=True, hi_open=True)
        fy = (h / 2) / math.tan(math.radians(vfov) / 2)
    else:
        fy = fx
    x = np.zeros(LENSMODEL_NPARAMS[lensmodel])
    x[:4] = fx, fy, (w - 1) / 2, (h - 1) / 2
    return x


def _mount_earth(path, d):
    m = d.get("mount")
    if not isinstance(m, dict):
        raise CameraFileError(path, f"expected an object with height_m, pitch_deg, roll_deg, yaw_deg, got {m!r}",
                              key="mount")
    mount = dict(height_m=_num(path, m, "height_m", where="mount", lo=0.0, lo_open=True, hi=10_000.0),
                 pitch_deg=_num(path, m, "pitch_deg", where="mount", lo=-89.0, hi=89.0),
                 roll_deg=_num(path, m, "roll_deg", where="mount", lo=-180.0, hi=180.0, default=0.0),
                 yaw_deg=_num(path, m, "yaw_deg", where="mount", lo=-180.0, hi=180.0, default=0.0))
    e = d.get("earth", {})
    if not isinstance(e, dict):
        raise CameraFileError(path, f"expected an object with radius_m, refraction_k, got {e!r}", key="earth")
    earth = dict(earth_radius_m=_num(path, e, "radius_m", where="earth", lo=6.3e6, hi=6.4e6, default=6371000.0),
                 refraction_k=_num(path, e, "refraction_k", where="earth", lo=-1.0, hi=0.9, default=0.13))
    return mount, earth


def _covariance(path, d):
    c = d.get("covariance")
    if c is None:
        return None
    if not isinstance(c, dict) or not isinstance(c.get("parameters"), list) or "matrix" not in c:
        raise CameraFileError(path, "expected {\"parameters\": [names], \"matrix\": [[...]]}", key="covariance")
    from seaeye_calib.geometry.parameters import PARAMETER_NAMES
    names = c["parameters"]
    for n in names:
        if n not in PARAMETER_NAMES:
            raise CameraFileError(path, f"unknown parameter {n!r}; expected names from {', '.join(PARAMETER_NAMES)}",
                                  key="covariance.parameters")
    try:
        m = np.asarray(c["matrix"], float)
    except (TypeError, ValueError):
        raise CameraFileError(path, "matrix must be a square list of lists of numbers", key="covariance.matrix") from None
    if m.shape != (len(names), len(names)) or not np.all(np.isfinite(m)):
        raise CameraFileError(path, f"matrix must be {len(names)}×{len(names)} finite numbers, got shape {m.shape}",
                              key="covariance.matrix")
    if not np.allclose(m, m.T, rtol=1e-6, atol=1e-12 * max(1.0, float(np.abs(m).max()))):
        raise CameraFileError(path, "matrix is not symmetric", key="covariance.matrix")
    return {"parameters": list(names), "matrix": m.tolist()}


def unknown_keys(d: dict) -> dict:
    """The top-level items of a camera.json / INIT object that seaeye does not own (``OWNED_KEYS``),
    in the file's order, values untouched."""
    return {k: v for k, v in d.items() if k not in OWNED_KEYS}


def _parse(path, d, *, init: bool) -> CameraFile:
    fmt = d.get("format")
    if fmt is not None and fmt != FORMAT:
        raise CameraFileError(path, f"expected {FORMAT!r}, got {fmt!r}", key="format")
    if fmt is None and not init:
        raise CameraFileError(path, f"missing (expected {FORMAT!r})", key="format")
    imagersize = _imagersize(path, d)
    if "intrinsics" in d:
        lensmodel = _lensmodel(path, d)
        intrinsics = _intrinsics(path, d, lensmodel, imagersize)
    elif init and "hfov_deg" in d:
        lensmodel = _lensmodel(path, d, default="LENSMODEL_OPENCV5")
        intrinsics = _intrinsics_from_fov(path, d, lensmodel, imagersize)
    else:
        raise CameraFileError(path, "missing" + (" (or give hfov_deg in an INIT file)" if init else ""),
                              key="intrinsics")
    mount, earth = _mount_earth(path, d)
    try:
        cam = Camera.make(lensmodel, intrinsics, imagersize, **mount, **earth)
    except ValueError as e:
        raise CameraFileError(path, str(e)) from None
    fit = d.get("fit")
    if fit is not None and not isinstance(fit, dict):
        raise CameraFileError(path, f"expected an object, got {fit!r}", key="fit")
    aspect_from = ("intrinsics" if "intrinsics" in d else "pixel_aspect" if "pixel_aspect" in d
                   else "fovs" if "vfov_deg" in d else "square")
    return CameraFile(camera=cam, covariance=_covariance(path, d), fit=fit,
                      valid_intrinsics_region=d.get("valid_intrinsics_region"),
                      extra=unknown_keys(d), aspect_from=aspect_from)


def read_camera(path: str | os.PathLike) -> CameraFile:
    """Read a ``seaeye-camera/1`` camera.json (a ``.cameramodel`` path is imported through mrcal).

    A camera, mount included: a .cameramodel without a sea-level mount (a chessboard calibration:
    lens only) is refused — ranged, searched for a horizon or exported, it would be a level camera
    1 m above the sea. ``read_cameramodel`` reads such a lens."""
    if str(path).endswith(".cameramodel"):
        cf = read_cameramodel(path)
        if cf.extra.get("mount_from") == "placeholder":
            raise CameraFileError(path, "has a lens but no mount (height, pitch, roll, yaw): give a camera.json "
                                        "from `seaeye calibrate` (or a .cameramodel that export wrote)")
        return cf
    return _parse(path, _load_json(path), init=False)


def read_init(path: str | os.PathLike) -> CameraFile:
    """Read an INIT file: camera.json, or with ``hfov_deg`` [``vfov_deg``] in place of intrinsics."""
    return _parse(path, _load_json(path), init=True)


def camera_from_dict(d: dict, *, init: bool = False, source: str = "<dict>") -> CameraFile:
    """Parse an in-memory camera.json object (e.g. the ``camera`` of truth.json)."""
    if not isinstance(d, dict):
        raise CameraFileError(source, f"expected a camera object, got {type(d).__name__}")
    return _parse(source, d, init=init)


# ----------------------------------------------------------------------------------------- writing

def camera_to_dict(cf: CameraFile | Camera) -> dict[str, Any]:
    """The camera.json object of a camera (plain Python floats; angles in degrees).

    seaeye's keys come from the fields only; ``cf.extra`` adds the unknown keys after them, and an
    owned key found in ``extra`` is ignored rather than written over (or in place of) the camera's."""
    if isinstance(cf, Camera):
        cf = CameraFile(camera=cf)
    c = cf.camera
    d: dict[str, Any] = {
        "format": FORMAT,
        "imagersize": [int(c.imagersize[0]), int(c.imagersize[1])],
        "lensmodel": c.lensmodel,
        "intrinsics": [float(x) for x in np.asarray(c.intrinsics)],
        "mount": {"height_m": float(c.height_m), "pitch_deg": math.degrees(float(c.pitch_rad)),
                  "roll_deg": math.degrees(float(c.roll_rad)), "yaw_deg": math.degrees(float(c.yaw_rad))},
        "earth": {"radius_m": float(c.earth_radius_m), "refraction_k": float(c.refraction_k)},
    }
    if cf.valid_intrinsics_region is not None:
        d["valid_intrinsics_region"] = [[float(a) for a in p] for p in cf.valid_intrinsics_region]
    if cf.covariance is not None:
        d["covariance"] = {"parameters": list(cf.covariance["parameters"]),
                           "matrix": np.asarray(cf.covariance["matrix"], float).tolist()}
    if cf.fit is not None:
        d["fit"] = cf.fit
    d.update(unknown_keys(cf.extra))
    return d


def write_camera(path: str | os.PathLike, cf: CameraFile | Camera) -> None:
    """Write camera.json atomically (``.cameramodel`` paths are written through mrcal)."""
    if str(path).endswith(".cameramodel"):
        write_cameramodel(path, cf)
        return
    d = camera_to_dict(cf)
    with atomic_open(path, "w") as f:
        json.dump(d, f, indent=2)
        f.write("\n")


# ------------------------------------------------------------------------------------------ mrcal
#
# mrcal's extrinsics rt_cam_ref map points of a reference frame into the camera frame. seaeye's
# reference frame is the level frame (x bow, y starboard, z down) with its origin on the sea surface
# below the camera, so the camera centre is at (0, 0, −h) and R_cam_ref = R_level_cam^T.

def _rt_cam_ref(c: Camera) -> np.ndarray:
    import mrcal
    from seaeye_calib.geometry.camera import R_level_cam
    R_cam_ref = np.asarray(R_level_cam(c)).T
    t = -R_cam_ref @ np.array([0.0, 0.0, -float(c.height_m)])
    return mrcal.rt_from_Rt(np.vstack([R_cam_ref, t]))


def write_cameramodel(path: str | os.PathLike, cf: CameraFile | Camera) -> None:
    """Write an mrcal ``.cameramodel`` (intrinsics, and extrinsics in seaeye's sea-level frame)."""
    import mrcal
    if isinstance(cf, Camera):
        cf = CameraFile(camera=cf)
    c = cf.camera
    kw = {}
    if cf.valid_intrinsics_region is not None:
        kw["valid_intrinsics_region"] = np.asarray(cf.valid_intrinsics_region, float)
    m = mrcal.cameramodel(intrinsics=(c.lensmodel, np.asarray(c.intrinsics, float)),
                          imagersize=np.array(c.imagersize, dtype=np.int32),
                          rt_cam_ref=_rt_cam_ref(c), **kw)
    with atomic_path(path) as tmp:
        # the sea model is no part of mrcal's format: a comment line that read_cameramodel reads back
        m.write(str(tmp), note="seaeye_calib camera; reference frame: level (x bow, y starboard, z down), "
                               "origin on the sea surface below the camera\n"
                               f"seaeye earth: radius_m={float(c.earth_radius_m)!r} "
                               f"refraction_k={float(c.refraction_k)!r}")


_EARTH_NOTE = re.compile(rb"^#\s*seaeye earth: radius_m=(\S+) refraction_k=(\S+)\s*$", re.M)


def _earth_from_note(path) -> dict:
    """The sea model ``write_cameramodel`` noted in a .cameramodel's comments ({} when none)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return {}
    m = _EARTH_NOTE.search(head)
    if m is None:
        return {}
    try:
        r, k = float(m.group(1)), float(m.group(2))
    except ValueError:
        return {}
    return dict(earth_radius_m=r, refraction_k=k) if 6.3e6 <= r <= 6.4e6 and -1.0 <= k <= 0.9 else {}


def read_cameramodel(path: str | os.PathLike, *, mount: dict | None = None) -> CameraFile:
    """Import an mrcal ``.cameramodel``.

    The lens (model, intrinsics, image size, valid-intrinsics region) is always taken. The mount is
    taken from the extrinsics when they describe a camera above seaeye's sea-level frame (as written
    by ``write_cameramodel``); otherwise — e.g. a chessboard calibration, whose reference frame is the
    lab's — from ``mount`` (``height_m``, ``pitch_deg``, ``roll_deg``, ``yaw_deg``), and failing that
    the camera is given a placeholder level mount at 1 m that ``fit`` / INIT values must replace;
    ``extra["mount_from"]`` says which.
    """
    import mrcal
    try:
        m = mrcal.cameramodel(str(path))
    except Exception as e:  # mrcal raises several types for a bad file
        raise CameraFileError(path, f"not a readable mrcal .cameramodel: {e}") from None
    lensmodel, intrinsics = m.intrinsics()
    if lensmodel not in LENSMODEL_NPARAMS:
        raise CameraFileError(path, f"lens model {lensmodel!r} is not supported; expected one of "
                              f"{', '.join(LENSMODEL_NPARAMS)}", key="lensmodel")
    imagersize = tuple(int(x) for x in m.imagersize())
    mount_from = "argument"
    if mount is None:
        mount, mount_from = _mount_from_extrinsics(m.rt_cam_ref()), "extrinsics"
    if mount is None:
        mount, mount_from = dict(height_m=1.0, pitch_deg=0.0, roll_deg=0.0, yaw_deg=0.0), "placeholder"
    cam = Camera.make(lensmodel, intrinsics, imagersize, **mount, **_earth_from_note(path))
    vir = m.valid_intrinsics_region()
    return CameraFile(camera=cam, valid_intrinsics_region=None if vir is None else np.asarray(vir).tolist(),
                      extra={"mount_from": mount_from} if mount_from != "extrinsics" else {})


def _mount_from_extrinsics(rt_cam_ref) -> dict | None:
    import mrcal
    from seaeye_calib.geometry.rotation import ypr_from_R_ship_cam
    Rt = mrcal.Rt_from_rt(np.asarray(rt_cam_ref, float))
    R_cam_ref, t = Rt[:3], Rt[3]
    centre = -R_cam_ref.T @ t
    h = -centre[2]
    if not (h > 0 and abs(centre[0]) < 1e-6 * max(1.0, h) and abs(centre[1]) < 1e-6 * max(1.0, h)):
        return None
    yaw, pitch, roll = (math.degrees(float(a)) for a in ypr_from_R_ship_cam(R_cam_ref.T))
    if abs(pitch) > 89.0:
        return None
    return dict(height_m=float(h), pitch_deg=pitch, roll_deg=roll, yaw_deg=yaw)
