"""Solve the commissioning problem by Levenberg–Marquardt, and say how well it is known.

The LM is optimistix's ``LevenbergMarquardt`` written out (``_lm_solve``; optimistix itself is kept
as the reference, ``_lm_solve_optx``), so that JᵀJ is built once per accepted step from the
Jacobian's block structure (``problem.normal_equations``) and damping retries re-use it.

Stages (each a jit-compiled float64 LM solve from the previous stage's result; all stages are one
Problem structure with the unknowns a stage does not fit held, so one compiled solver serves the
whole fit):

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
                                      horizon_bias_px, make_problem, normal_equations, other_normal_equations,
                                      residual_parts, residuals, unpack)
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import UNITS, check_names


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


RESULT_TEXT = ("converged", "the maximum number of LM steps was reached")
LM_RTOL = LM_ATOL = 1e-7
COST_ROUNDING = 1e-14   # relative change of ½|r|² below which a step changes nothing (see _lm_solve)


def _result_text(res) -> str:
    """'converged', or why the solve stopped (the solvers' code: 0 converged, 1 out of steps)."""
    return RESULT_TEXT[int(res)]


def _jacobi_scale(H):
    """Column norms of J (√diag JᵀJ), floored at 1e-8 of the largest: z = D x has unit columns."""
    d = jnp.sqrt(jnp.diag(H))
    return jnp.maximum(d, 1e-8 * jnp.max(d))


# jitted inside the jitted solvers too: a nested jit is traced once for all its call sites (the
# start, the accepted-step branch, the covariance), not once per call site
_normal_equations = jax.jit(normal_equations)


def _lm_solve(problem: Problem, x0, max_steps: int):
    """Levenberg–Marquardt in Jacobi-scaled unknowns: (x, result code, number of steps).

    The algorithm is optimistix's ``LevenbergMarquardt`` (``_lm_solve_optx``, kept as the
    reference) step for step, written out so that J is built once per accepted step from its
    block structure (``normal_equations``) and every damping retry re-uses it:

    * unknowns z = D x, D the column norms of J at x0 (LM damps with λI, so it is only as good as
      the scaling: with columns of J that differ by orders of magnitude it stalled far from the
      minimum, χ² 21 000 against 1 350; this gives it MINPACK's scale invariance);
    * step δ = −(JᵀJ + λI)⁻¹ Jᵀr by Cholesky, λ = 1/s, s the trust-region "step size" (start 1);
    * ρ = (actual decrease of ½|r|²) / (predicted decrease −(gᵀδ + ½ δᵀJᵀJδ)): accept if ρ ≥ 0.01,
      then s × 3.5 if ρ > 0.99; reject and s × 0.25 if ρ < 0.01 (optimistix's ClassicalTrustRegion);
    * near the minimum the change of the cost is rounding noise (~1e-16 of it). optimistix's
      predicted decrease ½(|Jδ + r|² − |r|²) is rounding noise there too, of either sign, so it
      accepts such steps now and then and its Cauchy test ends the solve; the exact form
      gᵀδ + ½ δᵀJᵀJδ used here stays negative, and the solve rejected step after step (up to 50
      extra steps) until noise happened to lower the cost. A change within ``COST_ROUNDING`` of
      the cost therefore counts as no change (accepted, the damping kept);
    * stop after an accepted step with |δ_i| < atol + rtol |z_i| and |Δr_j| < atol + rtol |r_j|
      for every i, j (optimistix's Cauchy termination, max norm), atol = rtol = 1e-7, or after
      ``max_steps`` evaluations (the evaluation at x0 counts as one, as in optimistix).

    Why not optimistix itself: its Gauss–Newton step linearises at every trial point, accepted or
    not, and ``lx.Normal(lx.Cholesky())`` materialises J by one JVP per unknown and forms JᵀJ as a
    dense product (1.3 GFLOP at 200 frames) on every step: `python -m benchmarks calibrate` prints
    both solves and their step counts (0.38 s / 27 steps against 0.10 s / 25 here, session 4: about
    15 against 4 ms a step); it also took twice as long to trace (2.3 s against 1.3 s in a
    development measurement; tracing recurs in every new process, the persistent cache only skips
    the compile). Here a rejected step costs one
    residual evaluation and one Cholesky of the (n × n) damped normal matrix.

    Unknowns with ``problem.free`` = 0 are held at x0: their rows and columns of the damped matrix
    are replaced by the identity and their gradient by 0, so their step is exactly 0.
    """
    m = problem.free
    other = other_normal_equations(problem)
    r, H, g = _normal_equations(x0, problem, other)
    d = _jacobi_scale(H)
    n = x0.shape[0]
    eye = jnp.eye(n)
    hold = jnp.diag(1.0 - m)

    def scaled(H, g):
        """J's normal equations in z = D x, the held unknowns' rows and columns taken out."""
        return H / jnp.outer(d, d) * jnp.outer(m, m) + hold, g / d * m

    def converged(z, dz, r, dr):
        small = lambda a, b: jnp.max(jnp.abs(a) / (LM_ATOL + LM_RTOL * jnp.abs(b)), initial=0.0) < 1.0
        return small(dz, z) & small(dr, r)

    Hz, gz = scaled(H, g)
    z0 = x0 * d
    state = (z0, r, 0.5 * r @ r, Hz, gz, jnp.asarray(1.0), jnp.asarray(1), converged(z0, 0 * z0, r, r))

    def cond(state):
        *_, n_steps, done = state
        return ~done & (n_steps < max_steps)

    def body(state):
        z, r, cost, Hz, gz, s, n_steps, _ = state
        tiny = s <= jnp.finfo(s.dtype).eps
        lam = jnp.where(tiny, jnp.finfo(s.dtype).max, 1.0 / jnp.where(tiny, 1.0, s))
        L = jnp.linalg.cholesky(Hz + lam * eye)
        dz = -jax.scipy.linalg.cho_solve((L, True), gz)
        z_t = z + dz
        r_t = residuals(z_t / d, problem)
        cost_t = 0.5 * r_t @ r_t
        predicted = gz @ dz + 0.5 * dz @ (Hz @ dz)    # ½|J δ + r|² − ½|r|², < 0
        # a change of the cost within its rounding counts as no change (see the docstring)
        accept = cost_t - cost <= 0.01 * predicted + COST_ROUNDING * cost   # False for a NaN cost
        good = (cost_t - cost < 0.99 * predicted) & (predicted < 0)
        s = s * jnp.where(accept, jnp.where(good, 3.5, 1.0), 0.25)

        def accepted(_):
            _, H_t, g_t = _normal_equations(z_t / d, problem, other)
            return (z_t, r_t, cost_t, *scaled(H_t, g_t), converged(z_t, dz, r_t, r_t - r))

        def rejected(_):
            return z, r, cost, Hz, gz, jnp.asarray(False)

        z, r, cost, Hz, gz, done = jax.lax.cond(accept, accepted, rejected, None)
        return z, r, cost, Hz, gz, s, n_steps + 1, done

    z, *_, n_steps, done = jax.lax.while_loop(cond, body, state)
    return z / d, jnp.where(done, 0, 1), n_steps


def _lm_solve_optx(problem: Problem, x0, max_steps: int):
    """The same solve by optimistix's LevenbergMarquardt (the reference ``_lm_solve`` follows).

    Same Jacobi scaling and held unknowns; Cholesky on the normal equations, not QR (XLA's CPU QR
    of a 3 000 × 200 Jacobian took 0.46 s a step; in Jacobi-scaled unknowns the condition number is
    ~10³, so squaring it costs nothing that float64 cannot carry).
    """
    J = jax.jacfwd(residuals)(x0, problem)
    d = _jacobi_scale(J.T @ J)
    m = problem.free

    def x_of(z):
        return jnp.where(m > 0, z / d, x0)

    solver = optx.LevenbergMarquardt(rtol=LM_RTOL, atol=LM_ATOL, linear_solver=lx.Normal(lx.Cholesky()))
    sol = optx.least_squares(lambda z, args: residuals(x_of(z), args), solver, x0 * d, args=problem,
                             max_steps=max_steps, throw=False)
    # the written-out solver's code (0 converged, 1 out of steps): one result type for both
    return x_of(sol.value), jnp.where(sol.result == optx.RESULTS.successful, 0, 1), sol.stats["num_steps"]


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
_lm_solve_optx_jit = jax.jit(_lm_solve_optx, static_argnames=("max_steps",))
_jac = jax.jit(jax.jacfwd(residuals))


def _check_posed(obs: Observations, names, priors, fit_frames: bool):
    """Refuse problems that are ill-posed for reasons a user can fix, before any number is made."""
    n_h, n_a = len(obs.h_frame), len(obs.a_frame)
    if n_h == 0 and n_a == 0:
        raise RefusedError("no observations: give horizon points (--horizon) and/or AIS matches (--matches)")
    if n_h == 0 and "height" in names and "height" not in priors and n_a < 3:
        raise RefusedError("height cannot be fitted: no horizon and fewer than 3 AIS points; give a horizon, "
                           "more AIS matches, or a height prior (--prior height=M±S)")
    if "height" in names and "height" not in priors and n_a < 3:
        # the horizon's row is pitch + dip(height): with the attitude free, a horizon alone cannot
        # tell a higher camera from a more depressed one (seen: height 8e-6 m ± 2 m, exit 0)
        raise RefusedError(f"height cannot be fitted from the horizon alone ({n_a} AIS points): its dip trades with "
                           "pitch; give AIS matches (--matches), a height prior (--prior height=M±S), or fix height "
                           "(leave it out of --free)")
    if "yaw" in names and "yaw" not in priors and n_a == 0:
        raise RefusedError("yaw cannot be fitted without AIS points: the horizon looks the same whichever way the "
                           "camera points; give AIS matches (--matches), a yaw prior, or fix yaw (leave it out "
                           "of --free)")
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
    n_h = len(obs.h_frame)
    obs = obs.thin_horizon(settings.horizon_points_per_frame)
    _check_posed(obs, names, priors, fit_frames)
    say = progress or (lambda msg: None)
    if len(obs.h_frame) < n_h:   # (the counts below are of the points fitted)
        say(f"horizon: {len(obs.h_frame)} of the {n_h} points fitted, at most {settings.horizon_points_per_frame} "
            "per frame spread along it (neighbours are nearly redundant)")
    steps = []
    # Every stage is the same Problem structure — all of ``names``, all AIS points, padded sizes —
    # with the unknowns a stage does not fit held (Problem.free) and the points it does not use
    # weighted 0, so that the whole fit runs one compiled solver (tracing and compiling one LM
    # costs seconds per new process even with the persistent cache, which only skips the compile).
    # The same structure also means the same unknowns, relative to INIT: each stage starts from the
    # previous one's x (the first from INIT, x = 0); only the whitening camera and attitude, the
    # weights and what is held change.
    n_f = obs.n_frames
    x = None

    # 1. attitude from the horizon
    cam = init
    att = np.zeros((n_f, 2))
    if len(obs.h_frame) and fit_frames:
        att_names = tuple(n for n in ("pitch", "roll") if n in names)
        pa = make_problem(init, names, obs, fit_frames=True, settings=settings, cauchy_c=30.0,
                          a_weight=np.zeros(len(obs.a_frame)), fit=att_names, fit_offsets=False, pad=True)
        x, res, n = _lm_solve_jit(pa, jnp.zeros(pa.n_unknowns), max_steps)
        cam, att_j = _unpack_jit(pa, x)
        att = np.asarray(att_j)[:n_f]
        steps.append({"stage": "horizon attitude", "free": list(att_names), "lm_steps": int(n),
                      "result": _result_text(res)})
        say(f"stage 1: attitude from the horizon ({int(n)} LM steps)")

    # 2–4. full problem, robust scale graduated from wide to final; the AIS whitening is refreshed
    # at each stage's solution (the pixel σ of a range σ depends on where the point lands)
    # The higher-order lens terms (k3…, p1, p2) are freed only after the first full stage: from a
    # datasheet INIT they let LM wander off (seen: stuck at residual scale 4 with half the points
    # rejected), while from the core fit they are small corrections.
    core = tuple(n for n in names if n not in LATE_NAMES)
    stages = [(30.0, core or names), (10.0, names), (settings.cauchy_c, names)]
    for it, (c, stage_names) in enumerate(stages):
        prob = make_problem(init, names, obs, priors={k: v for k, v in priors.items() if k in stage_names},
                            settings=settings, fit_frames=fit_frames, white_camera=cam, white_attitude=att,
                            cauchy_c=c, fit=stage_names, pad=True)
        x, res, n = _lm_solve_jit(prob, jnp.zeros(prob.n_unknowns) if x is None else x, max_steps)
        if not np.all(np.isfinite(np.asarray(x))):
            raise RefusedError("the fit diverged (non-finite parameters); check INIT and the observations")
        cam, att_j = _unpack_jit(prob, x)
        att = np.asarray(att_j)[:n_f]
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
    # a parameter the data barely see comes out with any value and a σ to match; the condition
    # number (of the column-normalised Jacobian) misses it when it trades with nothing in particular
    sig = result.sigma()
    c = result.camera
    w, h = c.imagersize
    f = float(np.asarray(c.intrinsics)[0])
    limits = {"f": 0.25 * f, "fx": 0.25 * f, "fy": 0.25 * f, "cx": 0.25 * w, "cy": 0.25 * h,
              "height": max(0.5 * float(c.height_m), 1.0), "pitch": 5.0, "roll": 5.0, "yaw": 20.0,
              **{k_: 1.0 for k_ in ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")}}
    vague = [f"{n_} ± {sig[n_]:.3g} {UNITS[n_]}".rstrip() for n_ in result.names
             if n_ in limits and not sig[n_] <= limits[n_]]
    if vague:
        raise RefusedError(f"the observations do not determine {', '.join(vague)} (the fit's own 1-σ): free fewer "
                           "(--free), add priors, or add AIS matches spread over the image")
    n = len(result.ais_outlier)
    k = int(np.sum(result.ais_outlier))
    if n >= 6 and k > MAX_AIS_REJECTED * n:
        raise RefusedError(f"{k} of {n} AIS points disagree with the fitted camera (rejected as outliers): the "
                           "matches are mostly wrong or INIT is far off; check matches.csv (pred_u/pred_v) and INIT")


def _finish_arrays(prob: Problem, x):
    """Everything ``_finish`` needs from JAX, in one compiled call: residuals, JᵀJ, the unrobust
    residual parts, the AIS pixels, the camera and attitude."""
    r, H, _ = _normal_equations(x, prob, other_normal_equations(prob))
    q = ais_pixels(x, prob) if prob.a_q.shape[0] else jnp.zeros((0, 2))
    return r, H, residual_parts(x, prob, robust=False), q, unpack(prob, x)


_finish_arrays_jit = jax.jit(_finish_arrays)
_unpack_jit = jax.jit(unpack)
COND_BY_EIGENVALUES = 1e5  # below this, cond(J) from the eigenvalues of the normalised JᵀJ (see _finish)


def _data_rows_and_unknowns(prob: Problem, obs: Observations):
    """Boolean masks of the residual rows and the unknowns that belong to the data, not to padding."""
    G = prob.n_globals
    f_real = np.asarray(prob.f_weight) > 0
    v_real = np.asarray(prob.v_weight) > 0
    rows = [np.arange(prob.h_q.shape[0]) < len(obs.h_frame),
            np.repeat(np.arange(prob.a_q.shape[0]) < len(obs.a_frame), 2), np.ones(G, bool)]
    unknowns = [np.ones(G, bool)]
    if prob.fit_frames:
        rows += [np.repeat(f_real, 2), np.ones(2, bool)]
        unknowns.append(np.repeat(f_real, 2))
    rows.append(np.repeat(v_real, 2))
    unknowns.append(np.repeat(v_real, 2))
    rows.append(np.ones(prob.n_bias, bool))
    unknowns.append(np.ones(prob.n_bias, bool))
    return np.concatenate(rows), np.concatenate(unknowns)


def _finish(prob: Problem, x, obs: Observations, steps) -> FitResult:
    """Covariance, conditioning and residual statistics at the solution ``x`` of ``prob``.

    JᵀJ comes from the structured ``normal_equations`` (no dense J). The condition number of the
    column-normalised J is √(λ_max/λ_min) of the normalised JᵀJ when that is below
    ``COND_BY_EIGENVALUES`` (the eigenvalues of JᵀJ carry a relative error ~ ε·cond², 1e-6 there);
    above it, and for the refusal of a degenerate problem, the singular values of the dense J as
    before (a 4 000 × 400 SVD costs 60 ms single-threaded, seconds when OpenBLAS threads fight XLA's).
    """
    r, H, parts, q_all, (cam, att) = _finish_arrays_jit(prob, x)
    rows, keep = _data_rows_and_unknowns(prob, obs)
    r = np.asarray(r)[rows]
    H = np.asarray(H)[np.ix_(keep, keep)]
    pad_index = np.nonzero(keep)[0]     # unknown i of the data is unknown pad_index[i] of prob
    n_res, n_unk = int(rows.sum()), int(keep.sum())
    # column-normalised singular values: rank and conditioning independent of parameter units
    cn = np.sqrt(np.diag(H))
    if np.any(cn == 0):
        dead = [_unknown_name(prob, pad_index[i]) for i in np.nonzero(cn == 0)[0]]
        raise RefusedError(f"parameters not constrained by any observation: {', '.join(dead[:6])}; fix them "
                           "or add observations that see them")
    ev = np.linalg.eigvalsh(H / np.outer(cn, cn))
    cond = float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else np.inf
    if not cond < COND_BY_EIGENVALUES:
        J = np.asarray(_jac(x, prob))[np.ix_(rows, keep)]
        cn = np.linalg.norm(J, axis=0)
        sv = np.linalg.svd(J / cn, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        if not np.isfinite(cond) or cond > 1e10:
            _, _, vt = np.linalg.svd(J / cn, full_matrices=False)
            worst = np.argsort(-np.abs(vt[-1]))[:3]
            worst = ", ".join(_unknown_name(prob, pad_index[i]) for i in worst)
            raise RefusedError("the problem is degenerate (condition number "
                               f"{cond:.3g}): these parameters trade off against each other: "
                               f"{worst}; fix some of them or add data")
    dof = max(n_res - n_unk, 1)
    chi2 = float(r @ r)
    s2 = max(chi2 / dof, 1.0)
    JtJ_inv = np.linalg.inv(H)
    G = prob.n_globals
    n_f = obs.n_frames
    sc = np.asarray(prob.scales)
    cov_g = JtJ_inv[:G, :G] * np.outer(sc, sc) * s2
    att = np.asarray(att)[:n_f]
    if prob.fit_frames:
        fs = np.sqrt(np.diag(JtJ_inv)[G:G + 2 * n_f] * s2) * FRAME_SCALE_RAD
        att_sig = fs.reshape(n_f, 2)
    else:
        att_sig = np.zeros((n_f, 2))

    n_h, n_a = len(obs.h_frame), len(obs.a_frame)
    parts = {k: np.asarray(v) for k, v in parts.items()}
    c = float(prob.cauchy_c)
    stats = {}
    ais_out = np.zeros(n_a, bool)
    ais_px = np.zeros((n_a, 2))
    hor_px = np.zeros(n_h)
    if "horizon" in parts:
        e = parts["horizon"][:n_h]
        hor_px = e * np.asarray(prob.h_sigma_px)[:n_h]
        out = np.abs(e) > 3 * c
        stats["horizon"] = {"count": int(len(e)), "rms_px": float(np.sqrt(np.mean(hor_px[~out] ** 2))) if (~out).any() else None,
                            "median_abs_px": float(np.median(np.abs(hor_px))), "outliers": int(out.sum())}
    if "ais" in parts:
        q = np.asarray(q_all)[:n_a]
        ais_px = q - obs.a_q
        d = parts["ais"][:2 * n_a].reshape(-1, 2)
        norm = np.linalg.norm(d, axis=1)
        ais_out = (norm > 3 * c) | ~np.all(np.isfinite(q), axis=1)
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
