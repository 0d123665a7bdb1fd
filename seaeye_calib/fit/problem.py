"""The commissioning least-squares problem: unknowns, residuals, priors (pure JAX).

Unknowns, all as one normalised vector x (LM damps every component alike, so each is divided by a
typical scale):

* the free global parameters (``--free`` names, geometry/parameters.py file units), x_g = (p − p0) / scale;
* per frame with observations: the ship's pitch and roll offset from level (rad), x_f = Δ / 0.1°;
* per AIS vessel (MMSI): a constant offset of its reported point along and across the line of sight
  (m), x_v = Δ / 5 m, with a prior σ (``Settings.vessel_offset_sigma_m``). A vessel's GNSS error and
  the AIS reference point's place on its hull hold for minutes, so its ~100 reports over a
  commissioning run share one error; treated as independent they would pull the fit by √100 times
  their weight (seen: one near boat's +7 m moved the fitted height along the fy·h valley);
* on request (``Settings.horizon_bias_sigma_px`` > 0, with AIS points), the horizon detector's bias
  b (px, > 0: the detected horizon lies below the geometric one), x_b = b / 1 px, with that prior
  σ. In haze the far sea fades into the sky, so the sea–sky edge is found below the true horizon
  (0.1–0.2 px on simulated frames). Horizon points alone cannot tell b from the mount pitch: with b
  free, the pitch comes from the AIS points. That pays only when their waterlines are better than
  the horizon: with exact waterlines (simulated truth boxes) held at 0, b became a pitch error that
  the AIS points paid for with the height (−0.7 m, 5σ, on 4 of 5 seeds; fitted: 0.01–0.06 m); with
  the detector's waterlines (biased by a pixel or more) fitting b moved the height of the fullhd
  demo from −0.18 to −1.60 m. Hence off by default.

Residuals (every one normalised by its σ, so that an honest model gives χ²/dof ≈ 1):

* horizon point (u, v) of frame i: ((δ_dip − depression of the pixel's ray in that frame's level
  frame) · f + b) / σ_h — the elevation of the ray plus the dip, in pixels (DESIGN §5);
* AIS point: W (project(sea point at (s, b) seen with frame i's attitude) − q_detected), W the
  whitening of the 2×2 pixel covariance J_sb diag(σ_s², σ_b²) J_sbᵀ + σ_det² I — the AIS range and
  bearing σ mapped to pixels (a range σ of 8 m is 1.8 px at 350 m, 0.02 px at 3 km);
* priors: (p − p_prior) / σ_prior for each global with a prior; the per-frame offsets have a weak
  prior (σ 5°) and their mean is held at zero (the mean ship attitude belongs to the mount: without
  this gauge the mount pitch/roll and the offsets trade off exactly).

A robust Cauchy transform r ↦ sign(r) c √(log(1 + (r/c)²)) is applied per observation (on the norm
of the AIS pixel residual), so that mismatched AIS targets and horizon outliers cannot drag the fit.
Its scale c is graduated by the solver (wide first, so that a poor INIT does not make every point
look like an outlier; then the final c).
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.fit.observations import Observations
from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import check_names, get_params, with_params

# typical scale of each parameter (file units): the size of a step the fit takes
SCALES = {"f": 5.0, "fx": 5.0, "fy": 5.0, "cx": 2.0, "cy": 2.0, "k1": 0.01, "k2": 0.005, "k3": 0.002,
          "k4": 0.01, "k5": 0.005, "k6": 0.002, "p1": 5e-4, "p2": 5e-4, "height": 0.5, "pitch": 0.05,
          "roll": 0.05, "yaw": 0.05, "refraction": 0.02}
FRAME_SCALE_RAD = np.radians(0.1)
VESSEL_SCALE_M = 5.0
HORIZON_BIAS_SCALE_PX = 1.0
FRAME_PRIOR_SIGMA_RAD = np.radians(5.0)
GAUGE_SIGMA_RAD = np.radians(1e-3)
INVALID_RESIDUAL = 100.0  # normalised residual of an observation the model cannot project
HORIZON_CLAMP = 0.9999    # AIS ranges beyond this fraction of the horizon distance are seen at it


@dataclass(frozen=True)
class Settings:
    """How the residuals are weighted; defaults are what a commissioning engineer can expect."""

    detection_sigma_px: float = 0.5     # waterline pixel noise of a matched detection
    cauchy_c: float = 3.0               # robust-loss scale, in σ
    horizon_points_per_frame: int = 16  # horizon points kept per frame for the fit
    vessel_offset_sigma_m: float = 10.0  # prior σ of each vessel's constant offset; 0: no offsets
    vessel_offset_min_points: int = 5    # a vessel with fewer AIS points gets no offset (its error is white)
    horizon_bias_sigma_px: float = 0.0   # prior σ of the horizon detector's bias; 0: not fitted
    horizon_bias_min_ais: int = 20       # fitted only with at least this many AIS points


class Problem(eqx.Module):
    """Static description of one solve: base camera, free names, priors, observation arrays."""

    base: Camera
    names: tuple = eqx.field(static=True)
    scales: jnp.ndarray
    prior_mean: jnp.ndarray      # (G,) file units; NaN where no prior
    prior_sigma: jnp.ndarray     # (G,) file units; inf where no prior
    n_frames: int = eqx.field(static=True)
    h_frame: jnp.ndarray
    h_q: jnp.ndarray
    h_sigma_px: jnp.ndarray
    a_frame: jnp.ndarray
    a_q: jnp.ndarray
    a_range_m: jnp.ndarray
    a_bearing_rad: jnp.ndarray
    a_white: jnp.ndarray         # (M, 2, 2) whitening matrices of the AIS pixel residuals
    a_weight: jnp.ndarray        # (M,) 1 for a used point, 0 for one excluded from the fit
    f_scale_px: jnp.ndarray      # focal length that converts the horizon angle residual to pixels
    cauchy_c: jnp.ndarray        # robust-loss scale in σ (traced: graduated without recompiling)
    a_vessel: jnp.ndarray        # (M,) index of each AIS point's vessel offset, 0 … V−1; −1: none
    vessel_sigma_m: jnp.ndarray  # prior σ of the vessel offsets (m)
    n_vessels: int = eqx.field(static=True)
    fit_frames: bool = eqx.field(static=True)
    horizon_bias_sigma_px: jnp.ndarray   # prior σ of the horizon bias (px)
    n_bias: int = eqx.field(static=True)  # 1: the horizon bias is an unknown (the last one)

    def _replace_obs_empty(self) -> "Problem":
        """This problem without observations (for the prior and gauge residuals alone)."""
        z2, z1, zi = jnp.zeros((0, 2)), jnp.zeros(0), jnp.zeros(0, jnp.int32)
        return eqx.tree_at(lambda p: (p.h_frame, p.h_q, p.h_sigma_px, p.a_frame, p.a_q, p.a_range_m,
                                      p.a_bearing_rad, p.a_white, p.a_weight),
                           self, (zi, z2, z1, zi, z2, z1, z1, jnp.zeros((0, 2, 2)), z1))

    @property
    def n_globals(self) -> int:
        return len(self.names)

    @property
    def n_frame_unknowns(self) -> int:
        return 2 * self.n_frames if self.fit_frames else 0

    @property
    def n_unknowns(self) -> int:
        return self.n_globals + self.n_frame_unknowns + 2 * self.n_vessels + self.n_bias


def make_problem(base: Camera, names, obs: Observations, *, priors: dict | None = None,
                 settings: Settings = Settings(), fit_frames: bool = True,
                 a_weight: np.ndarray | None = None, white_camera: Camera | None = None,
                 white_attitude: np.ndarray | None = None, cauchy_c: float | None = None,
                 horizon_bias: bool = True) -> Problem:
    """Build the Problem. ``priors``: {name: (mean, σ)} in file units.

    ``horizon_bias``: fit the horizon detector's bias, when ``settings`` allow it and there are both
    horizon points and enough AIS points to tell it from the pitch.

    The AIS whitening is computed at ``white_camera`` (default ``base``) and per-frame attitude
    ``white_attitude`` ((F, 2) rad): callers refresh it after a solve, since the pixel σ of a range σ
    depends on where the point lands.
    """
    names = tuple(names)
    check_names(names, base.lensmodel)
    priors = priors or {}
    pm = np.array([priors[n][0] if n in priors else np.nan for n in names], float)
    ps = np.array([priors[n][1] if n in priors else np.inf for n in names], float)
    wc = white_camera if white_camera is not None else base
    att = np.zeros((obs.n_frames, 2)) if white_attitude is None else np.asarray(white_attitude)
    white = ais_whitening(wc, obs, att, settings.detection_sigma_px)
    vessel, n_vessels = vessel_index(obs.a_mmsi, settings)
    n_bias = int(horizon_bias and settings.horizon_bias_sigma_px > 0 and len(obs.h_frame) > 0
                 and len(obs.a_frame) >= settings.horizon_bias_min_ais)
    return Problem(base=base, names=names, scales=jnp.array([SCALES[n] for n in names], float),
                   prior_mean=jnp.asarray(pm), prior_sigma=jnp.asarray(ps), n_frames=obs.n_frames,
                   h_frame=jnp.asarray(obs.h_frame, jnp.int32), h_q=jnp.asarray(obs.h_q, float),
                   h_sigma_px=jnp.asarray(obs.h_sigma_px, float), a_frame=jnp.asarray(obs.a_frame, jnp.int32),
                   a_q=jnp.asarray(obs.a_q, float), a_range_m=jnp.asarray(obs.a_range_m, float),
                   a_bearing_rad=jnp.asarray(obs.a_bearing_rad, float), a_white=jnp.asarray(white),
                   a_weight=jnp.asarray(np.ones(len(obs.a_frame)) if a_weight is None else a_weight, float),
                   f_scale_px=jnp.asarray(float(base.intrinsics[1])), cauchy_c=jnp.asarray(float(cauchy_c or settings.cauchy_c)),
                   a_vessel=jnp.asarray(vessel, jnp.int32), vessel_sigma_m=jnp.asarray(float(settings.vessel_offset_sigma_m)),
                   n_vessels=n_vessels, fit_frames=fit_frames,
                   horizon_bias_sigma_px=jnp.asarray(float(settings.horizon_bias_sigma_px)), n_bias=n_bias)


def vessel_index(mmsi: np.ndarray, settings: Settings) -> tuple[np.ndarray, int]:
    """(M,) index 0 … V−1 of each AIS point's offset (V vessels with ≥ min points), and V.

    Points of vessels with too few points get index −1: no offset.
    """
    if settings.vessel_offset_sigma_m <= 0 or len(mmsi) == 0:
        return np.full(len(mmsi), -1), 0
    ids, inv, counts = np.unique(mmsi, return_inverse=True, return_counts=True)
    many = counts >= settings.vessel_offset_min_points
    new = np.cumsum(many) - 1
    return np.where(many[inv], new[inv], -1), int(many.sum())


def ais_whitening(cam: Camera, obs: Observations, attitude_rad: np.ndarray, detection_sigma_px: float):
    """(M, 2, 2) W with Wᵀ W = C⁻¹, C the pixel covariance of each AIS point (see module docstring)."""
    if len(obs.a_frame) == 0:
        return np.zeros((0, 2, 2))
    sp = jnp.asarray(attitude_rad[obs.a_frame, 0])
    sr = jnp.asarray(attitude_rad[obs.a_frame, 1])

    def q_of(s, b, p, r):
        return _sea_pixel(cam, s, b, p, r)

    J = jax.vmap(jax.jacfwd(q_of, argnums=(0, 1)))(jnp.asarray(obs.a_range_m), jnp.asarray(obs.a_bearing_rad), sp, sr)
    J = np.stack([np.asarray(J[0]), np.asarray(J[1])], axis=-1)  # (M, 2, 2): d(u, v)/d(s, b)
    D = np.zeros((len(obs.a_frame), 2, 2))
    D[:, 0, 0] = obs.a_range_sigma_m ** 2
    D[:, 1, 1] = obs.a_bearing_sigma_rad ** 2
    C = J @ D @ np.swapaxes(J, -1, -2) + detection_sigma_px ** 2 * np.eye(2)
    C = np.where(np.isfinite(C), C, 1e12 * np.eye(2))  # a point that does not project: no weight
    L = np.linalg.cholesky(C)
    return np.linalg.inv(L)  # W = L⁻¹: |W r|² = rᵀ C⁻¹ r


def unpack(problem: Problem, x):
    """(camera, (F, 2) ship pitch/roll rad) of the normalised unknown vector x."""
    g = x[:problem.n_globals]
    p0 = get_params(problem.base, problem.names)
    cam = with_params(problem.base, problem.names, p0 + problem.scales * g)
    if problem.fit_frames:
        att = x[problem.n_globals:problem.n_globals + problem.n_frame_unknowns].reshape(problem.n_frames, 2) * FRAME_SCALE_RAD
    else:
        att = jnp.zeros((problem.n_frames, 2))
    return cam, att


def vessel_offsets_m(problem: Problem, x):
    """(V, 2) offsets of each vessel's AIS point along / across the line of sight (m)."""
    k = problem.n_globals + problem.n_frame_unknowns
    return x[k:k + 2 * problem.n_vessels].reshape(problem.n_vessels, 2) * VESSEL_SCALE_M


def horizon_bias_px(problem: Problem, x):
    """The horizon detector's bias (px; 0 when not fitted)."""
    return x[-1] * HORIZON_BIAS_SCALE_PX if problem.n_bias else jnp.zeros(())


def _cauchy(r, c):
    """sign(r) c √(log(1 + (r/c)²)): ≈ r for small r, grows only logarithmically for outliers.

    Gradient-safe at r = 0 (where √ has an infinite slope): there the identity branch is taken.
    """
    small = jnp.abs(r) < 1e-6 * c
    r_safe = jnp.where(small, c, r)
    return jnp.where(small, r, jnp.sign(r_safe) * c * jnp.sqrt(jnp.log1p((r_safe / c) ** 2)))


def residual_parts(x, problem: Problem, robust: bool = True):
    """Normalised residuals by kind: dict of 1-D arrays (horizon, ais (2 per point), prior, frames)."""
    cam, att = unpack(problem, x)
    out = {}
    if problem.h_q.shape[0]:
        p, r = att[problem.h_frame, 0], att[problem.h_frame, 1]
        e = camgeom.horizon_elevation_residual_rad(cam, problem.h_q, p, r) * problem.f_scale_px
        e = (e + horizon_bias_px(problem, x)) / problem.h_sigma_px
        # a point whose ray became invalid (lens fold) costs as much as a gross outlier: never 0, or
        # the solver would learn to push observations out of the model's valid region
        e = jnp.where(jnp.isfinite(e), e, INVALID_RESIDUAL)
        out["horizon"] = _cauchy(e, problem.cauchy_c) if robust else e
    if problem.a_q.shape[0]:
        q = ais_pixels(x, problem)
        d = jnp.einsum("mij,mj->mi", problem.a_white, q - problem.a_q)
        d = jnp.where(jnp.isfinite(d), d, INVALID_RESIDUAL) * problem.a_weight[:, None]
        if robust:
            n = jnp.sqrt(jnp.sum(d * d, axis=-1))
            n_safe = jnp.where(n > 1e-12, n, 1.0)
            scale = jnp.where(n > 1e-12, _cauchy(n_safe, problem.cauchy_c) / n_safe, 1.0)
            d = d * scale[:, None]
        out["ais"] = d.reshape(-1)
    g = x[:problem.n_globals]
    p0 = get_params(problem.base, problem.names)
    has = jnp.isfinite(problem.prior_sigma)
    out["prior"] = jnp.where(has, (p0 + problem.scales * g - jnp.where(has, problem.prior_mean, 0.0))
                             / jnp.where(has, problem.prior_sigma, 1.0), 0.0)
    if problem.fit_frames:
        out["frames"] = jnp.concatenate([att.reshape(-1) / FRAME_PRIOR_SIGMA_RAD,
                                         jnp.mean(att, axis=0) / GAUGE_SIGMA_RAD])
    if problem.n_vessels:
        out["vessels"] = vessel_offsets_m(problem, x).reshape(-1) / problem.vessel_sigma_m
    if problem.n_bias:
        out["horizon_bias"] = horizon_bias_px(problem, x)[None] / problem.horizon_bias_sigma_px
    return out


def ais_pixels(x, problem: Problem):
    """(M, 2) pixels where the model puts each AIS point (its vessel's offset applied), NaN where
    it cannot be seen."""
    cam, att = unpack(problem, x)
    p, r = att[problem.a_frame, 0], att[problem.a_frame, 1]
    s_m, b_rad = problem.a_range_m, problem.a_bearing_rad
    if problem.n_vessels:
        has = problem.a_vessel >= 0
        off = jnp.where(has[:, None], vessel_offsets_m(problem, x)[jnp.maximum(problem.a_vessel, 0)], 0.0)
        s_m = s_m + off[:, 0]
        b_rad = b_rad + off[:, 1] / problem.a_range_m
    return _sea_pixel(cam, s_m, b_rad, p, r)


def _sea_pixel(cam: Camera, s_m, b_rad, p, r):
    """``range_bearing_to_pixel`` with ranges beyond the horizon seen at it.

    A sea point beyond the horizon has no pixel, and an invalid residual is a constant: the cost
    then steps as the height moves a far point across the horizon distance, and LM sat on that
    step (seen: the same height to 1e-7 m from any start, 0.6 m off). Such a point's hull is seen
    at the horizon: clamped there, its residual is continuous in every unknown.
    """
    s_m = jnp.minimum(s_m, HORIZON_CLAMP * camgeom.horizon_distance_m(cam))
    return camgeom.range_bearing_to_pixel(cam, s_m, b_rad, p, r)


def _obs_parts(x, problem: Problem):
    parts = residual_parts(x, problem)
    return jnp.concatenate([parts[k] for k in ("horizon", "ais") if k in parts] or [jnp.zeros(0)])


def _other_parts(x, problem: Problem):
    parts = residual_parts(x, problem._replace_obs_empty())
    return jnp.concatenate([parts[k] for k in ("prior", "frames", "vessels", "horizon_bias") if k in parts])


@jax.custom_jvp
def residuals(x, problem: Problem):
    """All normalised, robustified residuals as one vector (the function LM minimises).

    Order: horizon, AIS (u, v per point), priors, frame attitude priors and gauge, vessel offsets,
    horizon bias.
    """
    return jnp.concatenate([_obs_parts(x, problem), _other_parts(x, problem)])


@residuals.defjvp
def _residuals_jvp(primals, tangents):
    """J·t that knows the Jacobian's structure: an observation depends on the globals and on its own
    frame's attitude only.

    jacfwd pushes one tangent per unknown (G globals + 2F frame angles) through the whole model —
    with 100 frames that is 200 passes through the lens unprojection that would give zeros but for
    one frame each. Here the observation block is built from G + 2 passes (the globals, then every
    frame's pitch and roll at once: each residual sees only its own frame, so a tangent of ones over
    all frames yields each residual's own derivative), and the cheap prior/gauge part is
    differentiated directly. Under jacfwd (vmap over t) these blocks do not depend on t, so they are
    computed once, not once per tangent.
    """
    x, problem = primals
    t, _ = tangents
    y = residuals(x, problem)
    g_n, f_n, v_n = problem.n_globals, problem.n_frame_unknowns, 2 * problem.n_vessels
    _, dy_other = jax.jvp(lambda xx: _other_parts(xx, problem), (x,), (t,))
    g, a, o, b = x[:g_n], x[g_n:g_n + f_n], x[g_n + f_n:g_n + f_n + v_n], x[g_n + f_n + v_n:]

    def f_obs(gg, aa, oo, bb=b):
        return _obs_parts(jnp.concatenate([gg, aa, oo, bb]), problem)

    n_obs = y.shape[0] - dy_other.shape[0]
    J_g = jax.jacfwd(f_obs, argnums=0)(g, a, o) if g_n else jnp.zeros((n_obs, 0))
    dy_obs = J_g @ t[:g_n]
    if f_n:
        ones_p = jnp.zeros((problem.n_frames, 2)).at[:, 0].set(1.0).reshape(-1)
        ones_r = jnp.zeros((problem.n_frames, 2)).at[:, 1].set(1.0).reshape(-1)
        _, col_p = jax.jvp(lambda aa: f_obs(g, aa, o), (a,), (ones_p,))
        _, col_r = jax.jvp(lambda aa: f_obs(g, aa, o), (a,), (ones_r,))
        frame_of = jnp.concatenate([problem.h_frame if problem.h_q.shape[0] else jnp.zeros(0, jnp.int32),
                                    jnp.repeat(problem.a_frame, 2) if problem.a_q.shape[0] else jnp.zeros(0, jnp.int32)])
        t_a = t[g_n:g_n + f_n].reshape(problem.n_frames, 2)
        dy_obs = dy_obs + col_p * t_a[frame_of, 0] + col_r * t_a[frame_of, 1]
    if v_n:
        # each AIS residual sees only its own vessel's offsets; horizon residuals none
        ones_s = jnp.zeros((problem.n_vessels, 2)).at[:, 0].set(1.0).reshape(-1)
        ones_c = jnp.zeros((problem.n_vessels, 2)).at[:, 1].set(1.0).reshape(-1)
        _, col_s = jax.jvp(lambda oo: f_obs(g, a, oo), (o,), (ones_s,))
        _, col_c = jax.jvp(lambda oo: f_obs(g, a, oo), (o,), (ones_c,))
        n_h = problem.h_q.shape[0]
        vessel_of = jnp.concatenate([jnp.zeros(n_h, jnp.int32), jnp.repeat(jnp.maximum(problem.a_vessel, 0), 2)])
        t_o = t[g_n + f_n:g_n + f_n + v_n].reshape(problem.n_vessels, 2)
        in_ais = jnp.arange(n_obs) >= n_h
        dy_obs = dy_obs + jnp.where(in_ais, col_s * t_o[vessel_of, 0] + col_c * t_o[vessel_of, 1], 0.0)
    if problem.n_bias:   # one column (horizon residuals only)
        _, col_b = jax.jvp(lambda bb: f_obs(g, a, o, bb), (b,), (jnp.ones(1),))
        dy_obs = dy_obs + col_b * t[-1]
    return y, jnp.concatenate([dy_obs, dy_other])
