"""Fit time: warm fit of 200 frames + 100 AIS points, cold CLI time, against scipy on the same problem.

The peer is scipy.optimize.least_squares (MINPACK LM, and TRF) on exactly the same jit-compiled
residuals, Jacobian and start — so the ratio measures the solver, not the model.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAMES = ("f", "cx", "cy", "k1", "k2", "height", "pitch", "roll", "yaw")


def _scene():
    from seaeye_calib.fit.synthetic import make_scene
    return make_scene(frames=200, ais_points=100, seed=11, horizon_columns=16)


def _write_inputs(d: Path, scene):
    from seaeye_calib.camera_file import camera_to_dict
    ds = d / "ds"
    ds.mkdir()
    o = scene.obs
    with open(d / "horizon.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "u", "v", "weight"])
        for fi, (u, v) in zip(o.h_frame, o.h_q):
            w.writerow([o.frames[fi], u, v, 1.0])
    with open(d / "matches.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m"])
        for k in range(len(o.a_frame)):
            w.writerow([o.frames[o.a_frame[k]], "2020-06-01T10:00:00Z", o.a_mmsi[k], o.a_q[k, 0], o.a_q[k, 1],
                        o.a_range_m[k], np.degrees(o.a_bearing_rad[k]), o.a_range_sigma_m[k]])
    (d / "init.json").write_text(json.dumps(camera_to_dict(scene.init)))
    return ds


def run():
    import jax
    import jax.numpy as jnp
    import scipy.optimize as so

    from seaeye_calib.fit import Settings, fit_camera
    from seaeye_calib.fit.problem import make_problem, residuals
    from seaeye_calib.fit.solve import _lm_solve_jit

    scene = _scene()
    settings = Settings(detection_sigma_px=0.3)
    fit_camera(scene.init, scene.obs, NAMES, settings=settings)  # compile
    t = time.perf_counter()
    fit_camera(scene.init, scene.obs, NAMES, settings=settings)
    t_fit = time.perf_counter() - t

    # one solve of the full problem from INIT: optimistix vs scipy, same residuals and Jacobian
    prob = make_problem(scene.init, NAMES, scene.obs.thin_horizon(settings.horizon_points_per_frame),
                        settings=settings, cauchy_c=30.0)
    x0 = jnp.zeros(prob.n_unknowns)
    jax.block_until_ready(_lm_solve_jit(prob, x0, 200))
    t = time.perf_counter()
    xo, _, _ = jax.block_until_ready(_lm_solve_jit(prob, x0, 200))
    t_optx = time.perf_counter() - t
    f = jax.jit(residuals)
    J = jax.jit(jax.jacfwd(residuals))
    fn = lambda x: np.asarray(f(jnp.asarray(x), prob))
    jac = lambda x: np.asarray(J(jnp.asarray(x), prob))
    fn(np.zeros(prob.n_unknowns)), jac(np.zeros(prob.n_unknowns))
    peers = {}
    for method in ("lm", "trf"):
        t = time.perf_counter()
        s = so.least_squares(fn, np.zeros(prob.n_unknowns), jac=jac, method=method, x_scale="jac")
        peers[method] = (time.perf_counter() - t, 2 * s.cost)
    chi2_o = float(np.sum(fn(np.asarray(xo)) ** 2))

    # cold CLI: a new process, compilation cache on (run twice: the first fills the cache)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        ds = _write_inputs(d, scene)
        env = {**os.environ, "SEAEYE_JAX_CACHE": str(d / "cache")}
        cmd = [sys.executable, "-m", "seaeye_calib", "calibrate", str(ds), "--init", str(d / "init.json"),
               "--horizon", str(d / "horizon.csv"), "--matches", str(d / "matches.csv"), "-o", str(d / "cam.json"),
               "-q", "--detection-sigma-px", "0.3"]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, capture_output=True)
        t_cli_empty = time.perf_counter() - t
        t = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, capture_output=True)
        t_cli = time.perf_counter() - t

    best_peer = min(peers.values())[0]
    return [
        {"figure": "warm fit, 200 frames + 100 AIS (all stages)", "value": t_fit, "unit": "s", "goal": "< 2 s",
         "ok": t_fit < 2.0, "peer": None, "peer_value": None, "ratio": None},
        {"figure": f"one LM solve from INIT (chi2 {chi2_o:.1f})", "value": t_optx, "unit": "s", "goal": None,
         "ok": None, "peer": f"scipy lm (chi2 {peers['lm'][1]:.1f}) / trf (chi2 {peers['trf'][1]:.1f})",
         "peer_value": best_peer, "ratio": best_peer / t_optx},
        {"figure": "cold CLI calibrate (compilation cache on)", "value": t_cli, "unit": "s", "goal": "< 10 s",
         "ok": t_cli < 10.0, "peer": "same, cache empty", "peer_value": t_cli_empty, "ratio": t_cli_empty / t_cli},
    ]
