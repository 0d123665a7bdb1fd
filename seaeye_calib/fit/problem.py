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
from seaeye_calib.jaxconfig import pad_rows, pad_to, padded_size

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
    """Static description of one solve: base camera, free names, priors, observation arrays.

    The arrays may be padded (``make_problem(pad=True)``) to bucketed lengths so that datasets of
    similar size share one compiled solver: padded observations have weight 0 (no residual, no
    Jacobian row), padded frames and vessels get unknowns that no observation sees, are held
    (``free`` 0) and are left out of the attitude gauge (``f_weight`` 0).
    """

    base: Camera
    names: tuple = eqx.field(static=True)
    scales: jnp.ndarray
    prior_mean: jnp.ndarray      # (G,) file units; NaN where no prior
    prior_sigma: jnp.ndarray     # (G,) file units; inf where no prior
    n_frames: int = eqx.field(static=True)   # F, padding included
    h_frame: jnp.ndarray
    h_q: jnp.ndarray
    h_sigma_px: jnp.ndarray
    h_weight: jnp.ndarray        # (N,) 1 for a horizon point, 0 for padding
    a_frame: jnp.ndarray
    a_q: jnp.ndarray
    a_range_m: jnp.ndarray
    a_bearing_rad: jnp.ndarray
    a_white: jnp.ndarray         # (M, 2, 2) whitening matrices of the AIS pixel residuals
    a_weight: jnp.ndarray        # (M,) 1 for a used point, 0 for one excluded from the fit (or padding)
    f_scale_px: jnp.ndarray      # focal length that converts the horizon angle residual to pixels
    cauchy_c: jnp.ndarray        # robust-loss scale in σ (traced: graduated without recompiling)
    a_vessel: jnp.ndarray        # (M,) index of each AIS point's vessel offset, 0 … V−1; −1: none
    vessel_sigma_m: jnp.ndarray  # prior σ of the vessel offsets (m)
    n_vessels: int = eqx.field(static=True)  # V, padding included
    fit_frames: bool = eqx.field(static=True)
    horizon_bias_sigma_px: jnp.ndarray   # prior σ of the horizon bias (px)
    n_bias: int = eqx.field(static=True)  # 1: the horizon bias is an unknown (the last one)
    f_weight: jnp.ndarray        # (F,) 1 for a frame of the data, 0 for padding (the gauge's weights)
    v_weight: jnp.ndarray        # (V,) 1 for a vessel of the data, 0 for padding
    free: jnp.ndarray            # (n_unknowns,) 1: solved for, 0: held at its start value

    def _replace_obs_empty(self) -> "Problem":
        """This problem without observations (for the prior and gauge residuals alone)."""
        z2, z1, zi = jnp.zeros((0, 2)), jnp.zeros(0), jnp.zeros(0, jnp.int32)
        return eqx.tree_at(lambda p: (p.h_frame, p.h_q, p.h_sigma_px, p.h_weight, p.a_frame, p.a_q, p.a_range_m,
                                      p.a_bearing_rad, p.a_white, p.a_weight, p.a_vessel),
                           self, (zi, z2, z1, z1, zi, z2, z1, z1, jnp.zeros((0, 2, 2)), z1, zi))

    @property
    def n_globals(self) -> int:
        return len(self.names)

    @property
    def n_frame_unknowns(self) -> int:
        return 2 * self.n_frames if self.fit_frames else 0

    @property
    def n_unknowns(self) -> int:
        return self.n_globals + self.n_frame_unknowns + 2 * self.n_vessels + self.n_bias


PAD_MINIMUM = {"horizon": 64, "ais": 16, "frames": 8, "vessels": 8}  # smallest padded sizes


def make_problem(base: Camera, names, obs: Observations, *, priors: dict | None = None,
                 settings: Settings = Settings(), fit_frames: bool = True,
                 a_weight: np.ndarray | None = None, white_camera: Camera | None = None,
                 white_attitude: np.ndarray | None = None, cauchy_c: float | None = None,
                 horizon_bias: bool = True, fit: tuple | None = None, fit_offsets: bool = True,
                 pad: bool = False) -> Problem:
    """Build the Problem. ``priors``: {name: (mean, σ)} in file units.

    ``horizon_bias``: fit the horizon detector's bias, when ``settings`` allow it and there are both
    horizon points and enough AIS points to tell it from the pitch.

    The AIS whitening is computed at ``white_camera`` (default ``base``) and per-frame attitude
    ``white_attitude`` ((F, 2) rad): callers refresh it after a solve, since the pixel σ of a range
    σ depends on where the point lands.

    ``fit``: the names among ``names`` that the solver moves (default all; the others are held at
    their start value); ``fit_offsets`` False holds the vessel offsets and the horizon bias too.
    Holding instead of leaving names out keeps every stage of ``fit_camera`` one compiled function.
    ``pad``: pad observations, frames and vessels to ``padded_size`` (see ``Problem``).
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
    n_h, n_a, n_f = len(obs.h_frame), len(obs.a_frame), obs.n_frames
    if pad:
        N, M, F, V = (padded_size(n, PAD_MINIMUM[k]) for n, k in ((n_h, "horizon"), (n_a, "ais"), (n_f, "frames"),
                                                                   (n_vessels, "vessels")))
    else:
        N, M, F, V = n_h, n_a, n_f, n_vessels
    w_a = np.ones(n_a) if a_weight is None else np.asarray(a_weight, float)
    fit = names if fit is None else tuple(fit)
    free = np.concatenate([[float(n in fit) for n in names],
                           np.repeat((np.arange(F) < n_f).astype(float), 2) if fit_frames else [],
                           np.repeat((np.arange(V) < n_vessels) & fit_offsets, 2).astype(float),
                           [float(fit_offsets)] * n_bias])
    f64 = lambda a: _device(a, np.float64)
    i32 = lambda a: _device(a, np.int32)
    return Problem(base=base, names=names, scales=f64([SCALES[n] for n in names]),
                   prior_mean=f64(pm), prior_sigma=f64(ps), n_frames=F,
                   h_frame=i32(pad_rows(obs.h_frame, N)), h_q=f64(pad_rows(obs.h_q, N)),
                   h_sigma_px=f64(pad_rows(obs.h_sigma_px, N)), h_weight=f64(np.arange(N) < n_h),
                   a_frame=i32(pad_rows(obs.a_frame, M)), a_q=f64(pad_rows(obs.a_q, M)),
                   a_range_m=f64(pad_rows(obs.a_range_m, M)), a_bearing_rad=f64(pad_rows(obs.a_bearing_rad, M)),
                   a_white=f64(pad_rows(white, M)), a_weight=f64(pad_to(w_a, M, 0.0)),
                   f_scale_px=f64(np.asarray(base.intrinsics)[1]), cauchy_c=f64(cauchy_c or settings.cauchy_c),
                   a_vessel=i32(np.concatenate([vessel, np.full(M - n_a, -1)])),
                   vessel_sigma_m=f64(settings.vessel_offset_sigma_m),
                   n_vessels=V, fit_frames=fit_frames,
                   horizon_bias_sigma_px=f64(settings.horizon_bias_sigma_px), n_bias=n_bias,
                   f_weight=f64(np.arange(F) < n_f), v_weight=f64(np.arange(V) < n_vessels), free=f64(free))


def _device(a, dtype):
    """A numpy value as a JAX array of ``dtype``, converted on the host: ``jnp.asarray`` compiles a
    small conversion kernel per new shape and dtype, 5–20 ms each in a fresh process."""
    return jax.device_put(np.asarray(a, dtype))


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
    M = len(obs.a_frame)
    n = padded_size(M, PAD_MINIMUM["ais"])  # one compilation for similar counts
    args = [_device(pad_rows(a, n), np.float64) for a in (obs.a_range_m, obs.a_bearing_rad, attitude_rad[obs.a_frame, 0],
                                                      attitude_rad[obs.a_frame, 1])]
    J = np.asarray(_pixel_by_range_bearing(cam, *args))[:M]  # (M, 2, 2): d(u, v)/d(s, b)
    D = np.zeros((len(obs.a_frame), 2, 2))
    D[:, 0, 0] = obs.a_range_sigma_m ** 2
    D[:, 1, 1] = obs.a_bearing_sigma_rad ** 2
    C = J @ D @ np.swapaxes(J, -1, -2) + detection_sigma_px ** 2 * np.eye(2)
    C[:, 1, 1] += obs.a_v_sigma_px ** 2   # a fallback waterline's row (observations.py)
    C = np.where(np.isfinite(C), C, 1e12 * np.eye(2))  # a point that does not project: no weight
    L = np.linalg.cholesky(C)
    return np.linalg.inv(L)  # W = L⁻¹: |W r|² = rᵀ C⁻¹ r


@jax.jit
def _pixel_by_range_bearing(cam: Camera, s_m, b_rad, p, r):
    """(M, 2, 2) d(u, v)/d(range, bearing) of each sea point's pixel."""
    R = camgeom.R_level_cam(cam, p, r)
    one = lambda s, b, R: _sea_pixel(cam, s[None], b[None], R[None])[0]
    J = jax.vmap(jax.jacfwd(one, argnums=(0, 1)))(s_m, b_rad, R)
    return jnp.stack(J, axis=-1)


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
        R = _frame_rotations(cam, att)[problem.h_frame]
        e = camgeom.horizon_elevation_residual_rad(cam, problem.h_q, R=R) * problem.f_scale_px
        e = (e + horizon_bias_px(problem, x)) / problem.h_sigma_px
        # a point whose ray became invalid (lens fold) costs as much as a gross outlier: never 0, or
        # the solver would learn to push observations out of the model's valid region
        e = jnp.where(jnp.isfinite(e), e, INVALID_RESIDUAL) * problem.h_weight
        out["horizon"] = _cauchy(e, problem.cauchy_c) if robust else e
    if problem.a_q.shape[0]:
        q = ais_pixels(x, problem)
        e = q - problem.a_q
        W = problem.a_white
        # W e written out per component (a batched 2×2 product is slow on CPU: camera._apply)
        d = jnp.stack([W[:, 0, 0] * e[:, 0] + W[:, 0, 1] * e[:, 1], W[:, 1, 0] * e[:, 0] + W[:, 1, 1] * e[:, 1]], -1)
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
        # the gauge: the mean attitude over the data's frames (padding frames have weight 0)
        mean_att = jnp.sum(att * problem.f_weight[:, None], axis=0) / jnp.sum(problem.f_weight)
        out["frames"] = jnp.concatenate([att.reshape(-1) / FRAME_PRIOR_SIGMA_RAD, mean_att / GAUGE_SIGMA_RAD])
    if problem.n_vessels:
        out["vessels"] = vessel_offsets_m(problem, x).reshape(-1) / problem.vessel_sigma_m
    if problem.n_bias:
        out["horizon_bias"] = horizon_bias_px(problem, x)[None] / problem.horizon_bias_sigma_px
    return out


def _frame_rotations(cam: Camera, att):
    """(F, 3, 3) camera → level rotation of each frame (mount and that frame's ship attitude).

    Built per frame and gathered per point (the geometry core takes them as ``R``): the
    residuals' derivatives by the mount angles and the frames' attitude then pass through F
    rotations, not one per point (a third of the cost of the horizon Jacobian at 16 points a frame).
    """
    return camgeom.R_level_cam(cam, att[:, 0], att[:, 1])


def ais_pixels(x, problem: Problem):
    """(M, 2) pixels where the model puts each AIS point (its vessel's offset applied), NaN where
    it cannot be seen."""
    cam, att = unpack(problem, x)
    s_m, b_rad = problem.a_range_m, problem.a_bearing_rad
    if problem.n_vessels:
        has = problem.a_vessel >= 0
        off = jnp.where(has[:, None], vessel_offsets_m(problem, x)[jnp.maximum(problem.a_vessel, 0)], 0.0)
        s_m = s_m + off[:, 0]
        b_rad = b_rad + off[:, 1] / problem.a_range_m
    return _sea_pixel(cam, s_m, b_rad, _frame_rotations(cam, att)[problem.a_frame])


def _sea_pixel(cam: Camera, s_m, b_rad, R):
    """``camgeom.range_bearing_to_pixel`` with ranges beyond the horizon seen at it, each point's
    rotation ``R`` (M, 3, 3) given.

    A sea point beyond the horizon has no pixel, and an invalid residual is a constant: the cost
    then steps as the height moves a far point across the horizon distance, and LM sat on that
    step (seen: the same height to 1e-7 m from any start, 0.6 m off). Such a point's hull is seen
    at the horizon: clamped there, its residual is continuous in every unknown.
    """
    s_m = jnp.minimum(s_m, HORIZON_CLAMP * camgeom.horizon_distance_m(cam))
    return camgeom.range_bearing_to_pixel(cam, s_m, b_rad, R=R)


def _obs_parts(x, problem: Problem):
    parts = residual_parts(x, problem)
    return jnp.concatenate([parts[k] for k in ("horizon", "ais") if k in parts] or [jnp.zeros(0)])


def _other_parts(x, problem: Problem):
    parts = residual_parts(x, problem._replace_obs_empty())
    return jnp.concatenate([parts[k] for k in ("prior", "frames", "vessels", "horizon_bias") if k in parts])


def _row_frame_vessel(problem: Problem):
    """Frame and vessel index (−1: none) of each observation residual (horizon rows, then u, v of
    each AIS point)."""
    zi = jnp.zeros(0, jnp.int32)
    n_h = problem.h_q.shape[0]
    frame = jnp.concatenate([problem.h_frame if n_h else zi,
                             jnp.repeat(problem.a_frame, 2) if problem.a_q.shape[0] else zi])
    vessel = jnp.concatenate([jnp.full(n_h, -1, jnp.int32),
                              jnp.repeat(problem.a_vessel, 2) if problem.a_q.shape[0] else zi])
    return frame, vessel


def _seeds(problem: Problem):
    """(K, n) tangents whose J·t are the K columns of the compressed observation Jacobian.

    Rows: a unit vector per global; if frames are fitted, ones on every frame's pitch, then on
    every frame's roll; if vessels, ones on every vessel's along-, then across-offset; the bias.
    Each observation depends on one frame and at most one vessel, so J times "ones over all
    frames' pitch" is, row by row, the derivative by that row's own frame's pitch (graph colouring
    of a block-sparse Jacobian: K = G + 5 tangents instead of G + 2F + 2V + 1).
    """
    n, G, F, V = problem.n_unknowns, problem.n_globals, problem.n_frame_unknowns // 2, problem.n_vessels
    rows = list(np.eye(G, n))
    for start, count in ((G, F), (G + 2 * F, V)):
        for k in range(2 if count else 0):
            rows.append(np.zeros(n))
            rows[-1][start + k:start + 2 * count:2] = 1.0
    if problem.n_bias:
        rows.append(np.eye(n)[-1])
    return jnp.asarray(np.reshape(rows, (-1, n)))


def obs_jacobian(x, problem: Problem):
    """(r, C): the observation residuals (horizon, AIS) and their compressed Jacobian (rows, K).

    Column blocks of C: the G globals; d/d(own frame's pitch, roll) if frames are fitted; d/d(own
    vessel's along, across offset) if there are vessel offsets (0 on rows without one); d/d bias if
    fitted. Computed as K = G + 5 forward-mode tangents (``_seeds``) in one batched pass.
    """
    r, lin = jax.linearize(lambda xx: _obs_parts(xx, problem), x)
    return r, jax.vmap(lin)(_seeds(problem)).T


def other_normal_equations(problem: Problem):
    """(J, JᵀJ) of the prior, attitude-prior, gauge, vessel and bias residuals: (n_other, n), (n, n).

    These are linear in x (x is an affine reparametrisation of the file-unit parameters, and each
    of these residuals is a scaled difference or a mean of them), so both are constants of the
    problem: the solver computes them once per solve (a test checks the linearity).
    """
    J = jax.jacfwd(_other_parts)(jnp.zeros(problem.n_unknowns), problem)
    return J, J.T @ J


def normal_equations(x, problem: Problem, other):
    """(r, H, g): all residuals r (``residuals``), H = JᵀJ and g = Jᵀr, from the compressed Jacobian.

    J's observation rows are nonzero only in the globals, their own frame's two columns and their
    own vessel's two columns, so with C = [C_d | C_a | C_o] (dense columns: globals and bias; the
    frame pair; the vessel pair) the blocks of JᵀJ are
        dense–dense C_dᵀ C_d;  dense–frame f: Σ_{i∈f} C_d,iᵀ C_a,i;  frame f: Σ_{i∈f} C_a,iᵀ C_a,i
    (block diagonal), the same for vessels, and frame f–vessel v: Σ_{i∈f,v} C_a,iᵀ C_o,i. Building
    them costs O(rows·G²) instead of the O(rows·n²) of a dense JᵀJ (1.3 GFLOP at 200 frames).
    ``other``: ``other_normal_equations(problem)``.
    """
    G, F, V, nb = problem.n_globals, problem.n_frame_unknowns // 2, problem.n_vessels, problem.n_bias
    n = problem.n_unknowns
    r_obs, C = obs_jacobian(x, problem)
    frame, vessel = _row_frame_vessel(problem)
    k = G
    Ca = C[:, k:k + 2] if F else None
    k += 2 if F else 0
    Co = C[:, k:k + 2] if V else None
    k += 2 if V else 0
    Cd = jnp.concatenate([C[:, :G], C[:, k:k + nb]], axis=1)   # globals, then bias
    D = G + nb
    # blocks in the order (dense, frames, vessels); permuted to x's order (globals, frames,
    # vessels, bias) at the end
    blocks = [[Cd.T @ Cd]]
    grads = [Cd.T @ r_obs]
    seg = jax.ops.segment_sum
    if F:
        H_da = seg(Cd[:, :, None] * Ca[:, None, :], frame, F).transpose(1, 0, 2).reshape(D, 2 * F)
        A = seg(Ca[:, :, None] * Ca[:, None, :], frame, F)                     # (F, 2, 2)
        H_aa = (A[:, :, None, :] * jnp.eye(F)[:, None, :, None]).reshape(2 * F, 2 * F)
        blocks[0].append(H_da)
        blocks.append([H_da.T, H_aa])
        grads.append(seg(Ca * r_obs[:, None], frame, F).reshape(-1))
    if V:
        v_id = jnp.where(vessel >= 0, vessel, V)  # rows without a vessel go to a dropped segment
        H_do = seg(Cd[:, :, None] * Co[:, None, :], v_id, V + 1)[:V].transpose(1, 0, 2).reshape(D, 2 * V)
        B = seg(Co[:, :, None] * Co[:, None, :], v_id, V + 1)[:V]
        H_oo = (B[:, :, None, :] * jnp.eye(V)[:, None, :, None]).reshape(2 * V, 2 * V)
        blocks[0].append(H_do)
        if F:
            fv = jnp.where(vessel >= 0, frame * V + vessel, F * V)
            X = seg(Ca[:, :, None] * Co[:, None, :], fv, F * V + 1)[:F * V].reshape(F, V, 2, 2)
            H_ao = X.transpose(0, 2, 1, 3).reshape(2 * F, 2 * V)
            blocks[1].append(H_ao)
            blocks.append([H_do.T, H_ao.T, H_oo])
        else:
            blocks.append([H_do.T, H_oo])
        grads.append(seg(Co * r_obs[:, None], v_id, V + 1)[:V].reshape(-1))
    H_obs = jnp.block(blocks)
    g_obs = jnp.concatenate(grads)
    # (dense, frames, vessels) → (globals, frames, vessels, bias)
    perm = np.r_[np.arange(G), np.arange(D, n), np.arange(G, D)]
    r_other = _other_parts(x, problem)
    J_other, H_other = other
    H = H_obs[perm][:, perm] + H_other
    g = g_obs[perm] + J_other.T @ r_other
    return jnp.concatenate([r_obs, r_other]), H, g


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
    frame's attitude and own vessel's offsets only (``obs_jacobian``).

    jacfwd pushes one tangent per unknown (G globals + 2F frame angles + …) through the whole
    model — with 100 frames that is 200 passes through the lens unprojection that would give zeros
    but for one frame each. Here the observation block comes from the K = G + 5 columns of the
    compressed Jacobian, and the cheap prior/gauge part is differentiated directly. Under jacfwd
    (vmap over t) the compressed Jacobian does not depend on t, so it is computed once.
    """
    x, problem = primals
    t, _ = tangents
    G, F, V, nb = problem.n_globals, problem.n_frame_unknowns // 2, problem.n_vessels, problem.n_bias
    r_obs, C = obs_jacobian(x, problem)
    r_other, dy_other = jax.jvp(lambda xx: _other_parts(xx, problem), (x,), (t,))
    frame, vessel = _row_frame_vessel(problem)
    dy_obs = C[:, :G] @ t[:G]
    k = G
    if F:
        t_a = t[G:G + 2 * F].reshape(F, 2)[frame]
        dy_obs = dy_obs + C[:, k] * t_a[:, 0] + C[:, k + 1] * t_a[:, 1]
        k += 2
    if V:
        t_o = jnp.where(vessel[:, None] >= 0, t[G + 2 * F:G + 2 * F + 2 * V].reshape(V, 2)[jnp.maximum(vessel, 0)], 0.0)
        dy_obs = dy_obs + C[:, k] * t_o[:, 0] + C[:, k + 1] * t_o[:, 1]
        k += 2
    if nb:
        dy_obs = dy_obs + C[:, k] * t[-1]
    return jnp.concatenate([r_obs, r_other]), jnp.concatenate([dy_obs, dy_other])
