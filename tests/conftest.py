"""Shared fixtures: the real reference data folder, and cameras of the two presets."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

import seaeye_calib  # noqa: F401  (float64 JAX before any test touches jax)

# Property tests draw the same examples on every run ("ci", the default): CI must not go red on a
# draw that the next run misses (seen: '!GPGGA…', a '$' corrupted to the other start delimiter,
# drawn once by the NMEA fuzz test). HYPOTHESIS_PROFILE=explore draws new ones each run; a failure
# found that way becomes a fixed test.
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]


def _shared_data() -> Path:
    """The real reference data written by nobody on this project (README, Tests):
    $SEAEYE_SHARED_DATA, else a ``shared/data`` folder beside the checkout or beside a folder above
    it (a clean clone one level deeper than the working tree found none, and 28 tests skipped)."""
    env = os.environ.get("SEAEYE_SHARED_DATA")
    if env:
        return Path(env)
    for up in REPO.parents:
        if (up / "shared" / "data").is_dir():
            return up / "shared" / "data"
    return REPO.parent / "shared" / "data"


SHARED_DATA = _shared_data()

# Lens parameter sets spanning what the toolkit meets: the thesis SD camera (strong barrel), a
# milder full-HD lens, and a real mrcal OPENCV8 calibration (rational, 6016×4016).
LENSES = {
    "LENSMODEL_PINHOLE": (np.array([499.0, 501.0, 351.5, 287.5]), (704, 576)),
    "LENSMODEL_OPENCV4": (np.array([499.0, 501.0, 350.2, 289.1, -0.22, 0.04, 8e-4, -5e-4]), (704, 576)),
    "LENSMODEL_OPENCV5": (np.array([935.0, 936.0, 961.3, 538.2, -0.08, 0.02, 3e-4, 2e-4, -0.004]), (1920, 1080)),
    "LENSMODEL_OPENCV8": (np.array([2073.872915, 2077.452267, 3004.686823, 1997.377253, 0.4791613797,
                                    0.0266824914, 4.398264387e-05, -1.180073913e-05, 8.959722542e-05,
                                    0.7666912469, 0.09633561231, 0.001407513313]), (6016, 4016)),
}


def shared(*parts) -> Path:
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared reference data not found: {p}")
    return p


@pytest.fixture(scope="session")
def thesis_camera():
    from seaeye_calib.camera_file import read_camera
    return read_camera(REPO / "examples" / "thesis_camera.json").camera


@pytest.fixture(scope="session")
def fullhd_camera():
    from seaeye_calib.geometry import Camera
    return Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0],
                       (1920, 1080), height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0)


@pytest.fixture(scope="session")
def sd_two_frames(tmp_path_factory):
    """(folder, truth.json) of a small thesis-sd dataset (2 frames, 10 targets, seed 4), made once
    for the estimate tests."""
    import json
    sim = pytest.importorskip("seaeye_calib.sim")
    out = tmp_path_factory.mktemp("sd2") / "sd"
    sim.simulate_dataset(out, "thesis-sd", frames=2, targets=10, seed=4)
    return out, json.loads((out / "truth.json").read_text())


def write_mjpg(path, image, n: int, fps: float = 5.0) -> Path:
    """An MJPG AVI of ``n`` copies of ``image`` (BGR) at ``path``; the test is skipped when this
    OpenCV build has no video writer."""
    import cv2
    h, w = image.shape[:2]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    if not wr.isOpened():
        pytest.skip("no video writer in this OpenCV build")
    for _ in range(n):
        wr.write(image)
    wr.release()
    return Path(path)


def field_pixels(imagersize, n, seed=0, margin=0.0):
    """n random pixels spanning the whole image (centres of edge pixels included)."""
    w, h = imagersize
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-0.5 + margin, w - 0.5 - margin, n), rng.uniform(-0.5 + margin, h - 0.5 - margin, n)]
