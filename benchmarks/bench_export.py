"""Time of all export products for a 1920×1080 camera, beside a plain numpy thesis-model map.

Products: range, near/far (corner grid), bearing, range σ from an 8-parameter covariance
(``compute_products``: a knot stage and a pixel stage, two XLA computations), and the compact
bearing model (numpy, bearing_model.py: fitted to the knots' exact bearings, its errors measured
over every sea pixel of the map; fitting it from the map alone is timed too). JIT compilation is timed
separately (first call) from the warm runs; warm figures are the minimum over repeated runs (the
machine is shared: the minimum is the least disturbed run; the row states the load average).
The peer is the thesis's flat-sea model written per pixel in plain (vectorised) numpy, as a user
of the thesis would, computing only range and bearing — far less than the products above.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

import numpy as np


def _camera():
    from seaeye_calib.geometry import Camera
    return Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0],
                       (1920, 1080), height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0)


COV = {"parameters": ["f", "cx", "cy", "k1", "k2", "height", "pitch", "roll"],
       "matrix": np.diag([1.0, 0.5, 0.5, 1e-5, 1e-6, 0.01, 1e-4, 1e-4]).tolist()}


def thesis_numpy(w, h, hfov_deg, vfov_deg, height_m, pitch_deg):
    """The thesis's map (seed eq. 6–14) in plain numpy: d = h / tan β, sideways d / cos α."""
    f_h = (w / 2) / np.tan(np.radians(hfov_deg) / 2)
    f_v = (h / 2) / np.tan(np.radians(vfov_deg) / 2)
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    alpha = np.arctan((u - (w - 1) / 2) / f_h)
    beta = -np.radians(pitch_deg) + np.arctan((v - (h - 1) / 2) / f_v)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(beta > 0, height_m / np.tan(beta), np.nan) / np.cos(alpha)
    return d.astype(np.float32), np.degrees(alpha).astype(np.float32)


def _best(f, n=9):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


@contextlib.contextmanager
def _cpu_hog():
    """A busy-looping child process for the duration of the block."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        yield
    finally:
        proc.kill()
        proc.wait()


def _load() -> str:
    try:
        with open("/proc/loadavg") as f:
            return "load " + " ".join(f.read().split()[:3])
    except OSError:
        return ""


def run():
    from seaeye_calib.products import compute_products, fit_bearing_model

    cam = _camera()

    def bearing_model(p):
        return fit_bearing_model(p.bearing_deg, np.isfinite(p.range_m), 959.5, 539.5)

    def products(cov):
        return compute_products(cam, cov, bearing_tolerance_deg=0.01)

    t0 = time.perf_counter()
    p = products(COV)
    t_first = time.perf_counter() - t0
    compute_products(cam, None)
    t_warm = _best(lambda: products(COV))
    t_products = _best(lambda: compute_products(cam, COV))
    t_no_sigma = _best(lambda: compute_products(cam, None))
    t_model = _best(lambda: bearing_model(p))
    t_peer = _best(lambda: thesis_numpy(1920, 1080, 91.6, 60.0, 30.0, -4.0))
    with _cpu_hog():   # a shared host: another process keeps one of the two cores busy
        t_hog = _best(lambda: products(COV))
        t_peer_hog = _best(lambda: thesis_numpy(1920, 1080, 91.6, 60.0, 30.0, -4.0))
    peer = {"peer": "thesis map, plain numpy", "peer_value": t_peer * 1e3}
    load = _load()
    return [
        {"figure": "all products 1920×1080 (warm, incl. σ and bearing model)", "value": t_warm * 1e3, "unit": "ms",
         "goal": "< 50 ms", "ok": t_warm < 0.05, **peer, "ratio": t_peer / t_warm},
        {"figure": "all products, one core kept busy by another process", "value": t_hog * 1e3, "unit": "ms",
         "goal": "< 50 ms", "ok": t_hog < 0.05, "peer": "thesis map, same load", "peer_value": t_peer_hog * 1e3,
         "ratio": t_peer_hog / t_hog},
        {"figure": f"compute_products: range, near/far, bearing, σ (warm; {load})", "value": t_products * 1e3,
         "unit": "ms", "goal": "< 50 ms", "ok": t_products < 0.05, **peer, "ratio": t_peer / t_products},
        {"figure": "range+near/far+bearing 1920×1080 (warm, no σ)", "value": t_no_sigma * 1e3, "unit": "ms",
         "goal": None, "ok": None, **peer, "ratio": t_peer / t_no_sigma},
        {"figure": "bearing model from the map alone (numpy; the exact path's way)", "value": t_model * 1e3, "unit": "ms", "goal": None, "ok": None,
         "peer": None, "peer_value": None, "ratio": None},
        {"figure": "first call (JIT compile + run)", "value": t_first, "unit": "s", "goal": None, "ok": None,
         "peer": None, "peer_value": None, "ratio": None},
    ]
