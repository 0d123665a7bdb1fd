"""Camera presets of ``seaeye simulate`` and the true camera drawn from them.

A preset is the datasheet of a camera installation: image size, field of view, lens model and
distortion, the range of mounting heights and pitches, and how the sensor degrades the image. The
true camera of a dataset is drawn from it with the dataset's seed (``true_camera``): the height and
pitch within the preset's range, a small mount roll and yaw error, a principal point a few pixels
off centre and a slightly varied distortion.

Field of view: the angle between the rays of the left and right image borders through the image
centre row (top and bottom borders, centre column), lens distortion included, so that a datasheet
FOV and the simulated lens agree. ``fx`` follows from it exactly: for a half-angle a,
r = tan a, x_d = r·radial(r²) and fx = (W/2) / x_d (likewise fy from the vertical FOV, or fy = fx
for square pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seaeye_calib.geometry import Camera


@dataclass(frozen=True)
class Preset:
    """A camera installation to simulate (angles in degrees, lengths in metres).

    ``height_m`` and ``pitch_deg`` are (low, high) ranges drawn uniformly per dataset (equal ends fix
    the value). ``distortion`` is (k1, k2, p1, p2, k3) of LENSMODEL_OPENCV5, varied per dataset by
    ±``distortion_jitter`` (relative). ``vfov_deg`` None means square pixels (fy = fx).
    Sensor: ``blur_sigma_px`` optical blur, ``read_noise`` and ``shot_noise`` in linear units of full
    scale (σ² = read² + shot·L), ``vignetting`` relative fall-off at the corners, ``gamma`` of the
    camera's response (display value = L^(1/gamma)).
    """

    name: str
    imagersize: tuple[int, int]
    hfov_deg: float
    vfov_deg: float | None
    distortion: tuple[float, float, float, float, float]
    height_m: tuple[float, float]
    pitch_deg: tuple[float, float]
    mount_roll_deg: float = 0.3
    mount_yaw_deg: float = 0.5
    principal_sigma_px: float = 3.0
    distortion_jitter: float = 0.1
    image_format: str = "jpg"
    jpeg_quality: int = 90
    blur_sigma_px: float = 0.7
    read_noise: float = 0.004
    shot_noise: float = 0.0004
    vignetting: float = 0.12
    gamma: float = 2.2
    frame_interval_s: float = 2.0
    lensmodel: str = "LENSMODEL_OPENCV5"
    refraction_k: float = 0.13
    earth_radius_m: float = 6_371_000.0


PRESETS: dict[str, Preset] = {
    # The thesis installation: PAL 704×576, 82°×60°, 30 m, −15°, a wide lens with barrel distortion.
    "thesis-sd": Preset(
        name="thesis-sd", imagersize=(704, 576), hfov_deg=82.0, vfov_deg=60.0,
        distortion=(-0.28, 0.075, 0.0004, -0.0003, -0.006), height_m=(30.0, 30.0), pitch_deg=(-15.0, -15.0),
        mount_roll_deg=0.3, mount_yaw_deg=0.5, principal_sigma_px=3.0, image_format="jpg", jpeg_quality=88,
        blur_sigma_px=0.8, read_noise=0.003, shot_noise=0.00012, vignetting=0.15),
    # A modern 1080p installation: 60° vertical, square pixels, milder distortion, lossless frames.
    "fullhd": Preset(
        name="fullhd", imagersize=(1920, 1080), hfov_deg=0.0, vfov_deg=60.0,
        distortion=(-0.09, 0.025, 0.0002, -0.0001, 0.0), height_m=(25.0, 35.0), pitch_deg=(-12.0, -8.0),
        mount_roll_deg=0.3, mount_yaw_deg=1.0, principal_sigma_px=5.0, image_format="png",
        blur_sigma_px=0.6, read_noise=0.002, shot_noise=0.00005, vignetting=0.08),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ValueError naming the known presets otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}") from None


def _radial(r, k1, k2, k3):
    r2 = r * r
    return 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))


def focal_from_fov(half_size_px: float, fov_deg: float, k1: float, k2: float, k3: float) -> float:
    """Focal length (px) that puts the image border at half the FOV, with radial distortion."""
    r = math.tan(math.radians(fov_deg) / 2)
    return half_size_px / (r * _radial(r, k1, k2, k3))


def fov_from_focal(half_size_px: float, f_px: float, k1: float, k2: float, k3: float) -> float:
    """Inverse of ``focal_from_fov``: the FOV (deg) of a border at ``half_size_px`` from the centre."""
    target = half_size_px / f_px
    lo, hi = 0.0, _fold_radius(k1, k2, k3)
    for _ in range(200):  # r·radial(r) increases on [0, r_fold)
        mid = 0.5 * (lo + hi)
        if mid * _radial(mid, k1, k2, k3) < target:
            lo = mid
        else:
            hi = mid
    return 2.0 * math.degrees(math.atan(0.5 * (lo + hi)))


def nominal_fov_deg(preset: Preset) -> tuple[float, float]:
    """(hfov, vfov) in degrees of the preset's nominal lens (square pixels when vfov is None)."""
    w, h = preset.imagersize
    k1, k2, _, _, k3 = preset.distortion
    if preset.hfov_deg > 0:
        fx = focal_from_fov(w / 2, preset.hfov_deg, k1, k2, k3)
    else:
        fx = focal_from_fov(h / 2, preset.vfov_deg, k1, k2, k3)
    fy = focal_from_fov(h / 2, preset.vfov_deg, k1, k2, k3) if preset.vfov_deg else fx
    return fov_from_focal(w / 2, fx, k1, k2, k3), fov_from_focal(h / 2, fy, k1, k2, k3)


def true_camera(preset: Preset, rng: np.random.Generator, *, refraction_k: float | None = None) -> Camera:
    """Draw the dataset's true camera from ``preset`` (see the module docstring)."""
    w, h = preset.imagersize
    jit = 1.0 + preset.distortion_jitter * rng.uniform(-1.0, 1.0, size=5)
    k1, k2, p1, p2, k3 = (float(a * b) for a, b in zip(preset.distortion, jit))
    if preset.hfov_deg > 0:
        fx = focal_from_fov(w / 2, preset.hfov_deg, k1, k2, k3)
        fy = focal_from_fov(h / 2, preset.vfov_deg, k1, k2, k3) if preset.vfov_deg else fx
    else:  # square pixels, focal length from the vertical FOV
        fy = focal_from_fov(h / 2, preset.vfov_deg, k1, k2, k3)
        fx = fy
    cx = (w - 1) / 2 + float(rng.normal(0.0, preset.principal_sigma_px))
    cy = (h - 1) / 2 + float(rng.normal(0.0, preset.principal_sigma_px))
    height = float(rng.uniform(*preset.height_m)) if preset.height_m[0] != preset.height_m[1] else preset.height_m[0]
    pitch = float(rng.uniform(*preset.pitch_deg)) if preset.pitch_deg[0] != preset.pitch_deg[1] else preset.pitch_deg[0]
    roll = float(rng.uniform(-1.0, 1.0) * preset.mount_roll_deg)
    yaw = float(rng.uniform(-1.0, 1.0) * preset.mount_yaw_deg)
    _check_monotonic(w, h, fx, fy, cx, cy, k1, k2, k3)
    k = preset.refraction_k if refraction_k is None else refraction_k
    return Camera.make(preset.lensmodel, [fx, fy, cx, cy, k1, k2, p1, p2, k3], (w, h), height_m=height,
                       pitch_deg=pitch, roll_deg=roll, yaw_deg=yaw, earth_radius_m=preset.earth_radius_m,
                       refraction_k=k)


def _fold_radius(k1, k2, k3, r_max=11.0):
    """Smallest normalised radius where r·radial(r) stops increasing (r_max if it never does)."""
    r = np.linspace(0.0, r_max, 11001)
    dg = np.diff(r * _radial(r, k1, k2, k3))
    return float(r[np.argmax(dg <= 0)]) if np.any(dg <= 0) else r_max


def _check_monotonic(w, h, fx, fy, cx, cy, k1, k2, k3):
    """The lens must be invertible over the whole image (no fold inside the corners)."""
    rd_corner = math.hypot(max(cx + 0.5, w - 0.5 - cx) / fx, max(cy + 0.5, h - 0.5 - cy) / fy)
    r_fold = _fold_radius(k1, k2, k3)
    if r_fold * _radial(r_fold, k1, k2, k3) < rd_corner * 1.05:
        raise ValueError(f"lens distortion ({k1}, {k2}, {k3}) folds inside the image corners")
