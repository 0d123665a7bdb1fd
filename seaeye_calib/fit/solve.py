"""Solve the commissioning problem with optimistix Levenberg–Marquardt, and say how well it is known.

Stages (each a jit-compiled float64 LM solve from the previous stage's result):

1. attitude from the horizon alone: mount pitch and roll and every frame's ship attitude, all else
   at INIT (a good start whatever INIT's pitch error, as the horizon fixes it to a fraction of a
   pixel);
2. the full problem: every ``--free`` global and every frame's attitude, robust loss;
3. the AIS pixel whitening is refreshed at the solution and 2 is repeated (the pixel σ of a range
   σ depends on where the point lands), then outliers are classified.

The covariance is (JᵀJ)⁻¹ · s², J the Jacobian of the normalised residuals at the solution (the
Cauchy weights included, so rejected points do not count), s² = χ²/(N − P) the residual scale
(≥ 1: an over-optimistic σ is not allowed to shrink the uncertainty). The globals' block is what
camera.json reports, in file units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from seaeye_calib.errors import RefusedError
from seaeye_calib.fit.observations import Observations
from seaeye_calib.fit.problem import (FRAME_SCALE_RAD, HORIZON_BIAS_SCALE_PX, Problem, Settings, ais_pixels,
                                      horizon_bias_px, make_problem, residual_parts, residuals, unpack)
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import UNITS, check_names, get_params


@dataclass
class FitResult:
    camera: Camera
    names: tuple
    covariance: np.ndarray          # (G, G) file units
    attitude_rad: np.ndarray        # (F, 2) ship pitch, roll per frame
    attitude_sigma_rad: np.ndarray  # (F, 2)
    residual_scale: float
    stats: dict
    ais_outlier: np.ndarray         # (M,) bool
    ais_residual_px: np.ndarray     # (M, 2) projected − detected, at the solution
    horizon_residual_px: np.ndarray  # (N,) elevation residual in px
    condition_number: float
    obs: Observations | None = None  # the observations as fitted (horizon thinned), indexing the arrays above
    steps: list = field(default_factory=list)

    def sigma(self) -> dict:
        return {n: float(np.sqrt(self.covariance[i, i])) for i, n in enumerate(self.names)}

    def correlations(self) -> np.ndarray:
        s = np.sqrt(np.diag(self.covariance))
        return self.covariance / np.outer(s, s)


def _result_text(res) -> str:
    """'converged', or optimistix's own message of why the solve stopped."""
    text = str(res).split("<", 1)[-1].rstrip(">")
    return text or "converged"


def _lm_solve(problem: Problem, x0, max_steps: int):
    """optimistix Levenberg–Marquardt in Jacobi-scaled unknowns.

    LM damps with λI, so it is only as good as the scaling of the unknowns: with columns of J that
    differ by orders of magnitude it stalls far from the minimum (seen: χ² 21 000 against 1 350).
    Solving for z = D x, D the column norms of J at the start, gives it MINPACK's scale invariance.

    The damped step is solved by Cholesky on the normal equations, not QR: XLA's CPU QR of a
    3 000 × 200 Jacobian took 0.46 s a step (Cholesky of the 200 × 200 normal matrix: a few ms), and
    in Jacobi-scaled unknowns the condition number is ~10³, so squaring it costs nothing that
    float64 cannot carry (problems above 10¹⁰ are refused anyway).
    """
    d = jnp.linalg.norm(jax.jacfwd(residuals)(x0, problem), axis=0)
    d = jnp.maximum(d, 1e-8 * jnp.max(d))
    solver = optx.LevenbergMarquardt(rtol=1e-7, atol=1e-7, linear_solver=lx.Normal(lx.Cholesky()))
    sol = optx.least_squares(lambda z, args: residuals(z / d, args), solver, x0 * d, args=problem,
                             max_steps=max_steps, throw=False)
    return sol.value / d, sol.result, sol.stats["num_steps"]


LATE_NAMES = frozenset({"k3", "k4", "k5", "k6", "p1", "p2"})
DEFAULT_FREE = ("f", "cx", "cy", "k1", "k2", "k3", "height", "pitch", "roll", "yaw")


def default_free(lensmodel: str) -> tuple[str, ...]:
    """The globals fitted when the user names none: one focal length (fy = f · pixel_aspect: fx and
    fy together slide along the fy·h valley), the principal point, k1, k2 and — when the lens model
    has it — k3, height and the mount attitude. k3 because a wide sea-watch lens needs it: on the
    simulated 82° thesis lens, k1 and k2 alone left the lens 1.1 px off (median over the sea, 7 px
    at the corners); with k3, 0.7 / 0.9 px. p1 and p2 stay off: they trade with cx and cy
    (σ(cy) 2 → 19 px on the same data)."""
    def has(name):
        try:
            check_names((name,), lensmodel)
            return True
        except ValueError:
            return False
    return tuple(x for x in DEFAULT_FREE if has(x))

_lm_solve_jit = jax.jit(_lm_solve, static_argnames=("max_steps",))
_jac = jax.jit(jax.jacfwd(residuals))


def _check_posed(obs: Observations, names, priors, fit_frames: bool):
    """Refuse problems that are ill-posed for reasons a user can fix, before any number is made."""
    n_h, n_a = len(obs.h_frame), len(obs.a_frame)
    if n_h == 0 and n_a == 0:
        raise RefusedError("no observations: give horizon points (--horizon) and/or AIS matches (--matches)")
    if n_h == 0 and "height" in names and "height" not in priors and n_a < 3:
        raise RefusedError("height cannot be fitted: no horizon and fewer than 3 AIS points; give a horizon, "
                           "more AIS matches, or a height prior (--prior height=M±S)")
    if n_a:
        v = obs.a_q[:, 1]
        intrinsic = {"f", "fy", "height", "k1", "k2", "k3"} & set(names)
        if n_h == 0 and np.ptp(v) < 3.0 and intrinsic - set(priors):
            raise RefusedError(f"all {n_a} AIS points lie within {np.ptp(v):.1f} px of one image row and there is "
                               f"no horizon: {', '.join(sorted(intrinsic - set(priors)))} cannot be told apart "
                               "from pitch; spread the points over the image, add the horizon, or fix them")
    shape_free = sorted(({"f", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2", "height"} & set(names)) - set(priors))
    n_vessels = len(np.unique(obs.a_mmsi)) if n_a else 0
    if n_a and n_vessels < 3 and shape_free:
        raise RefusedError(f"the AIS points come from only {n_vessels} vessel(s): one or two vessels seen from one "
                           f"place cannot fix {', '.join(shape_free)}; fit only the attitude "
                           "(--free pitch,roll,yaw), add priors, or record more traffic")
    n_res = n_h + 2 * n_a + len(priors)
    n_unk = len(names) + (2 * obs.n_frames if fit_frames else 0)
    n_unk_global = len(names)
    if n_h + 2 * n_a < n_unk_global + 1:
        raise RefusedError(f"too few observations ({n_h} horizon points, {n_a} AIS points) for {n_unk_global} "
                           f"free parameters ({', '.join(names)}); free fewer (--free) or add data")
    return n_res, n_unk


def fit_camera(init: Camera, obs: Observations, names, *, priors: dict | None = None,
               settings: Settings = Settings(), fit_frames: bool | None = None, max_steps: int = 200,
               progress=None) -> FitResult:
    """Fit ``names`` (file units, geometry/parameters.py) and per-frame attitude to ``obs``.

    ``priors``: {name: (mean, σ)}. ``fit_frames``: fit a ship attitude per frame (default: when there
    are horizon points — a shore camera without a horizon does not move). Raises RefusedError for an
    ill-posed problem (too few observations, degenerate geometry, rank-deficient Jacobian).
    """
    names = tuple(names)
    priors = dict(priors or {})
    if fit_frames is None:
        fit_frames = len(obs.h_frame) > 0
    obs = obs.thin_horizon(settings.horizon_points_per_frame)
    _check_posed(obs, names, priors, fit_frames)
    say = progress or (lambda msg: None)
    steps = []

    # 1. attitude from the horizon
    cam = init
    att = np.zeros((obs.n_frames, 2))
    if len(obs.h_frame) and fit_frames:
        att_names = tuple(n for n in ("pitch", "roll") if n in names)
        pa = make_problem(cam, att_names, obs.select_ais(np.zeros(len(obs.a_frame), bool)), fit_frames=True,
                          settings=settings, cauchy_c=30.0)
        x, res, n = _lm_solve_jit(pa, jnp.zeros(pa.n_unknowns), max_steps)
        cam, att_j = unpack(pa, x)
        att = np.asarray(att_j)
        steps.append({"stage": "horizon attitude", "free": list(att_names), "lm_steps": int(n),
                      "result": _result_text(res)})
        say(f"stage 1: attitude from the horizon ({int(n)} LM steps)")

    # 2–4. full problem, robust scale graduated from wide to final; the AIS whitening is refreshed
    # at each stage's solution (the pixel σ of a range σ depends on where the point lands)
    # The higher-order lens terms (k3…, p1, p2) are freed only after the first full stage: from a
    # datasheet INIT they let LM wander off (seen: stuck at residual scale 4 with half the points
    # rejected), while from the core fit they are small corrections.
    x = None
    core = tuple(n for n in names if n not in LATE_NAMES)
    stages = [(30.0, core or names), (10.0, names), (settings.cauchy_c, names)]
    for it, (c, stage_names) in enumerate(stages):
        prob = make_problem(init, stage_names, obs, priors={k: v for k, v in priors.items() if k in stage_names},
                            settings=settings, fit_frames=fit_frames, white_camera=cam, white_attitude=att,
                            cauchy_c=c)
        p_init = np.asarray(get_params(init, stage_names))
        x0 = np.zeros(prob.n_unknowns)
        x0[:len(stage_names)] = (np.asarray(get_params(cam, stage_names)) - p_init) / np.asarray(prob.scales)
        if fit_frames:
            x0[len(stage_names):len(stage_names) + prob.n_frame_unknowns] = (att / FRAME_SCALE_RAD).reshape(-1)
        n_tail = prob.n_unknowns - len(stage_names) - prob.n_frame_unknowns
        if x is not None and n_tail:  # the vessels' offsets and the horizon bias carry over between stages
            x0[-n_tail:] = np.asarray(x)[-n_tail:]
        x, res, n = _lm_solve_jit(prob, jnp.asarray(x0), max_steps)
        if not np.all(np.isfinite(np.asarray(x))):
            raise RefusedError("the fit diverged (non-finite parameters); check INIT and the observations")
        cam, att_j = unpack(prob, x)
        att = np.asarray(att_j)
        steps.append({"stage": f"full fit, robust scale {c:g} sigma", "free": list(stage_names), "lm_steps": int(n),
                      "result": _result_text(res)})
        say(f"stage {it + 2}: {'core ' if stage_names != names else ''}fit, robust scale {c:g} σ ({int(n)} LM steps)")
    result = _finish(prob, x, obs, steps)
    _check_plausible(result, init)
    return result


MAX_AIS_REJECTED = 1 / 3


def _check_plausible(result: "FitResult", init: Camera) -> None:
    """Refuse a fit that converged to a camera no engineer could use, instead of writing it.

    The optimiser can always return numbers; these checks say when they are not a camera: the
    fitted lens must pass the same checks as a camera file (principal point in the image, a
    monotonic lens over the image), and the AIS points must mostly agree with it.
    """
    from seaeye_calib.camera_file import camera_from_dict, camera_to_dict
    from seaeye_calib.errors import CameraFileError
    try:
        camera_from_dict(camera_to_dict(result.camera), source="the fitted camera")
    except CameraFileError as e:
        raise RefusedError(f"the fit went to an implausible camera ({str(e).split(': ', 1)[-1]}); the observations "
                           "do not determine the free parameters: free fewer (--free), add priors, or check the "
                           "matches") from None
    n = len(result.ais_outlier)
    k = int(np.sum(result.ais_outlier))
    if n >= 6 and k > MAX_AIS_REJECTED * n:
        raise RefusedError(f"{k} of {n} AIS points disagree with the fitted camera (rejected as outliers): the "
                           "matches are mostly wrong or INIT is far off; check matches.csv (pred_u/pred_v) and INIT")


def _finish(prob: Problem, x, obs: Observations, steps) -> FitResult:
    J = np.asarray(_jac(x, prob))
    r = np.asarray(residuals(x, prob))
    n_res, n_unk = J.shape
    # column-normalised singular values: rank and conditioning independent of parameter units
    cn = np.linalg.norm(J, axis=0)
    if np.any(cn == 0):
        dead = [_unknown_name(prob, i) for i in np.nonzero(cn == 0)[0]]
        raise RefusedError(f"parameters not constrained by any observation: {', '.join(dead[:6])}; fix them "
                           "or add observations that see them")
    sv = np.linalg.svd(J / cn, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
    if not np.isfinite(cond) or cond > 1e10:
        _, _, vt = np.linalg.svd(J / cn, full_matrices=False)
        worst = np.argsort(-np.abs(vt[-1]))[:3]
        raise RefusedError("the problem is degenerate (condition number "
                           f"{cond:.3g}): these parameters trade off against each other: "
                           f"{', '.join(_unknown_name(prob, i) for i in worst)}; fix some of them or add data")
    dof = max(n_res - n_unk, 1)
    chi2 = float(r @ r)
    s2 = max(chi2 / dof, 1.0)
    JtJ_inv = np.linalg.inv(J.T @ J)
    G = prob.n_globals
    sc = np.asarray(prob.scales)
    cov_g = JtJ_inv[:G, :G] * np.outer(sc, sc) * s2
    cam, att = unpack(prob, x)
    att = np.asarray(att)
    if prob.fit_frames:
        fs = np.sqrt(np.diag(JtJ_inv)[G:G + prob.n_frame_unknowns] * s2) * FRAME_SCALE_RAD
        att_sig = fs.reshape(prob.n_frames, 2)
    else:
        att_sig = np.zeros((prob.n_frames, 2))

    parts = {k: np.asarray(v) for k, v in residual_parts(x, prob, robust=False).items()}
    stats = {}
    ais_out = np.zeros(len(obs.a_frame), bool)
    ais_px = np.zeros((len(obs.a_frame), 2))
    hor_px = np.zeros(len(obs.h_frame))
    if "horizon" in parts:
        e = parts["horizon"]
        hor_px = e * np.asarray(prob.h_sigma_px)
        out = np.abs(e) > 3 * prob.cauchy_c
        stats["horizon"] = {"count": int(len(e)), "rms_px": float(np.sqrt(np.mean(hor_px[~out] ** 2))) if (~out).any() else None,
                            "median_abs_px": float(np.median(np.abs(hor_px))), "outliers": int(out.sum())}
    if "ais" in parts:
        q = np.asarray(ais_pixels(x, prob))
        ais_px = q - obs.a_q
        d = parts["ais"].reshape(-1, 2)
        norm = np.linalg.norm(d, axis=1)
        ais_out = (norm > 3 * prob.cauchy_c) | ~np.all(np.isfinite(q), axis=1)
        good = ~ais_out
        stats["ais"] = {"count": int(len(norm)), "outliers": int(ais_out.sum()),
                        "rms_px": float(np.sqrt(np.mean(np.sum(ais_px[good] ** 2, axis=1)))) if good.any() else None,
                        "rms_normalised": float(np.sqrt(np.mean(norm[good] ** 2))) if good.any() else None}
    if prob.n_bias:
        stats["horizon_bias_px"] = float(horizon_bias_px(prob, x))
        stats["horizon_bias_sigma_px"] = float(np.sqrt(JtJ_inv[-1, -1] * s2) * HORIZON_BIAS_SCALE_PX)
    stats.update({"chi2": chi2, "dof": int(dof), "residual_scale": float(np.sqrt(s2)),
                  "n_residuals": int(n_res), "n_unknowns": int(n_unk), "condition_number": cond})
    return FitResult(camera=cam, names=prob.names, covariance=cov_g, attitude_rad=att, attitude_sigma_rad=att_sig,
                     residual_scale=float(np.sqrt(s2)), stats=stats, ais_outlier=ais_out, ais_residual_px=ais_px,
                     horizon_residual_px=hor_px, condition_number=cond, obs=obs, steps=steps)


def _unknown_name(prob: Problem, i: int) -> str:
    if i < prob.n_globals:
        n = prob.names[i]
        return f"{n} [{UNITS[n]}]" if UNITS[n] else n
    j = i - prob.n_globals
    if j < prob.n_frame_unknowns:
        return f"frame {j // 2} ship {'pitch' if j % 2 == 0 else 'roll'}"
    j -= prob.n_frame_unknowns
    if j >= 2 * prob.n_vessels:
        return "horizon detector bias [px]"
    return f"vessel {j // 2} offset {'along' if j % 2 == 0 else 'across'} the line of sight"
