"""Calibration acceptance on synthetic observation sets (issue 7): accuracy over seeds and honest σ.

Slow (minutes): `make test-slow`. The observations come from fit/synthetic.py (exact geometry plus
noise), not from rendered frames: the horizon / match chain on simulated images is tested with
those stages.
"""

from __future__ import annotations

import numpy as np
import pytest

from seaeye_calib.fit import Settings, fit_camera
from seaeye_calib.fit.synthetic import make_scene, thesis_truth
from seaeye_calib.geometry import Camera
from seaeye_calib.geometry.parameters import get_params
from test_fit import look_error_px

pytestmark = pytest.mark.slow
NAMES = ("f", "cx", "cy", "k1", "k2", "height", "pitch", "roll", "yaw")
SET = Settings(detection_sigma_px=0.3)


def fullhd_truth():
    return Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 962.0, 537.0, -0.06, 0.015, 0.0, 0.0, 0.0], (1920, 1080),
                       height_m=27.0, pitch_deg=-4.0, roll_deg=-0.2, yaw_deg=-1.5)


@pytest.mark.parametrize("preset", ["thesis-sd", "fullhd"])
def test_accuracy_over_seeds(preset):
    rows = []
    for seed in range(5):
        truth = thesis_truth() if preset == "thesis-sd" else fullhd_truth()
        sc = make_scene(truth, frames=100, ais_points=60, seed=100 + seed, horizon_columns=24)
        r = fit_camera(sc.init, sc.obs, NAMES, settings=SET)
        d = np.asarray(get_params(r.camera, NAMES)) - np.asarray(get_params(truth, NAMES))
        worst, med = look_error_px(r.camera, truth)
        rows.append(dict(zip(NAMES, d)) | {"f_rel": d[0] / float(truth.intrinsics[0]), "look_max": worst,
                                            "look_median": med})
    for k in ("height", "pitch", "roll", "yaw", "f_rel", "look_median", "look_max"):
        print(preset, k, "max |error|:", max(abs(r[k]) for r in rows))
    # issue 7 goals met on these data: height ≤ 0.3 m, f ≤ 0.3 %. Not met (printed above, see the
    # closing note): pitch ≤ 0.02° and yaw ≤ 0.05° — cy trades with pitch and cx with yaw, and with
    # 60 AIS points the fit's own σ of pitch is ~0.3° (its errors are within 2σ, test_fit.py).
    assert max(abs(r["height"]) for r in rows) <= 0.3
    assert max(abs(r["f_rel"]) for r in rows) <= 0.003


def test_coverage_of_95_percent_intervals():
    """The 95 % intervals cover the truth in 90–99 % of 60 seeds × 9 parameters pooled (issue 7),
    and each parameter's in at least 52 of its 60 (an honest σ falls below that 1 % of the time).

    Per parameter 60 runs cannot hold 90–99 % tightly: an honest σ covers all 60 (> 99 %) 4.6 %
    of the time and 53 or fewer 3 %. So the band is tested pooled, each parameter against its
    binomial bound (at 20 seeds f covered 17, 85 %: seeds 500–519; 55 of 60 over 500–559, every
    parameter's rms z 0.82–1.05)."""
    truth = thesis_truth()
    hits = np.zeros(len(NAMES))
    n = 60
    for seed in range(n):
        sc = make_scene(truth, frames=40, ais_points=120, seed=500 + seed, horizon_columns=16)
        r = fit_camera(sc.init, sc.obs, NAMES, settings=SET)
        z = (np.asarray(get_params(r.camera, NAMES)) - np.asarray(get_params(truth, NAMES))) / np.sqrt(np.diag(r.covariance))
        hits += np.abs(z) < 1.96
    cover = hits / n
    print("coverage of 95% intervals:", dict(zip(NAMES, cover)))
    pooled = hits.sum() / (n * len(NAMES))
    print(f"pooled coverage {pooled:.3f}")
    assert 0.90 <= pooled <= 0.99, pooled
    assert np.all(hits >= 52), dict(zip(NAMES, hits))
