"""Fit time: warm fit of 200 frames + 100 AIS points, cold CLI time, against scipy on the same problem.

The peer of one LM solve is scipy.optimize.least_squares (MINPACK LM, and TRF) on exactly the same
jit-compiled residuals, Jacobian and start — so the ratio measures the solver, not the model — and
optimistix's LevenbergMarquardt (the algorithm fit/solve.py follows, ``_lm_solve_optx``). Times are
minimums over repeats (the host is shared). The cold CLI is timed with an empty compilation cache,
with the cache that run filled, and on another dataset of similar size with that cache.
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

import seaeye_calib  # noqa: F401  (before numpy: one OpenBLAS thread and float64 JAX, as in the CLI)
import numpy as np  # noqa: E402

NAMES = ("f", "cx", "cy", "k1", "k2", "height", "pitch", "roll", "yaw")


def _scene(frames=200, ais_points=100, seed=11):
    from seaeye_calib.fit.synthetic import make_scene
    return make_scene(frames=frames, ais_points=ais_points, seed=seed, horizon_columns=16)


def _best(f, repeats):
    """Minimum wall time of ``repeats`` calls of ``f`` (and its last value)."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def _write_inputs(d: Path, scene):
    from seaeye_calib.camera_file import camera_to_dict
    ds = d / "ds"
    ds.mkdir(exist_ok=True)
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
    from seaeye_calib.fit.solve import _lm_solve_jit, _lm_solve_optx_jit

    scene = _scene()
    settings = Settings(detection_sigma_px=0.3)
    fit_camera(scene.init, scene.obs, NAMES, settings=settings)  # compile
    t_fit, _ = _best(lambda: fit_camera(scene.init, scene.obs, NAMES, settings=settings), 3)

    # one solve of the full problem from INIT: ours vs optimistix and scipy, same residuals and Jacobian
    prob = make_problem(scene.init, NAMES, scene.obs.thin_horizon(settings.horizon_points_per_frame),
                        settings=settings, cauchy_c=30.0)
    x0 = jnp.zeros(prob.n_unknowns)
    solves = {}
    for name, solve in (("ours", _lm_solve_jit), ("optimistix", _lm_solve_optx_jit)):
        jax.block_until_ready(solve(prob, x0, 200))  # compile
        solves[name] = _best(lambda: jax.block_until_ready(solve(prob, x0, 200)), 3)
    f = jax.jit(residuals)
    J = jax.jit(jax.jacfwd(residuals))
    fn = lambda x: np.asarray(f(jnp.asarray(x), prob))
    jac = lambda x: np.asarray(J(jnp.asarray(x), prob))
    fn(np.zeros(prob.n_unknowns)), jac(np.zeros(prob.n_unknowns))
    peers = {}
    for method in ("lm", "trf"):
        t, sol = _best(lambda: so.least_squares(fn, np.zeros(prob.n_unknowns), jac=jac, method=method,
                                                x_scale="jac"), 2)
        peers[method] = (t, 2 * sol.cost)
    chi2 = {k: float(np.sum(fn(np.asarray(v[1][0])) ** 2)) for k, v in solves.items()}
    steps = {k: int(v[1][2]) for k, v in solves.items()}

    # cold CLI: a new process, compilation cache on (the first run fills the cache); then another
    # dataset of similar size (other counts, the same padded sizes) with that cache
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        (d / "a").mkdir()
        (d / "b").mkdir()
        env = {**os.environ, "SEAEYE_JAX_CACHE": str(d / "cache")}

        def cli(sub, scene):
            ds = _write_inputs(d / sub, scene)
            cmd = [sys.executable, "-m", "seaeye_calib", "calibrate", str(ds), "--init", str(d / sub / "init.json"),
                   "--horizon", str(d / sub / "horizon.csv"), "--matches", str(d / sub / "matches.csv"),
                   "-o", str(d / sub / "cam.json"), "-q", "--detection-sigma-px", "0.3"]
            return lambda: subprocess.run(cmd, check=True, env=env, capture_output=True)

        t_cli_empty, _ = _best(cli("a", scene), 1)
        t_cli, _ = _best(cli("a", scene), 2)
        t_cli_other, _ = _best(cli("b", _scene(frames=193, ais_points=97, seed=12)), 1)

    best_peer = min(peers.values())[0]
    t_ours, t_optx = solves["ours"][0], solves["optimistix"][0]
    return [
        {"figure": "warm fit, 200 frames + 100 AIS (all stages)", "value": t_fit, "unit": "s", "goal": "< 2 s",
         "ok": t_fit < 2.0, "peer": None, "peer_value": None, "ratio": None},
        {"figure": f"one LM solve from INIT (chi2 {chi2['ours']:.1f}, {steps['ours']} steps)", "value": t_ours,
         "unit": "s", "goal": None, "ok": None,
         "peer": f"scipy lm (chi2 {peers['lm'][1]:.1f}) / trf (chi2 {peers['trf'][1]:.1f})",
         "peer_value": best_peer, "ratio": best_peer / t_ours},
        {"figure": "one LM solve from INIT, same", "value": t_ours, "unit": "s", "goal": None, "ok": None,
         "peer": f"optimistix LevenbergMarquardt (chi2 {chi2['optimistix']:.1f}, {steps['optimistix']} steps)",
         "peer_value": t_optx, "ratio": t_optx / t_ours},
        {"figure": "cold CLI calibrate (compilation cache on)", "value": t_cli, "unit": "s", "goal": "< 10 s",
         "ok": t_cli < 10.0, "peer": "same, cache empty", "peer_value": t_cli_empty, "ratio": t_cli_empty / t_cli},
        {"figure": "cold CLI calibrate, another dataset (193 frames + 97 AIS, same cache)", "value": t_cli_other,
         "unit": "s", "goal": "< 10 s", "ok": t_cli_other < 10.0, "peer": "first dataset, cache empty",
         "peer_value": t_cli_empty, "ratio": t_cli_empty / t_cli_other},
    ]
