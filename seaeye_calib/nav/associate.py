"""Associate AIS targets with detections, frame by frame: predict, estimate attitude, gate, assign.

For each frame: every candidate target i (range r_i, relative bearing b_i, σ_r, σ_b) is projected
with the camera guess to a waterline pixel q_i(θ), where θ = (δpitch, δroll, δheading) is the frame's
ship attitude and own-heading correction (radians; δheading = true − measured heading). The
detections d_j are the detector's waterline pixels. The pixel covariance of a prediction is

    Σ_i = σ_r² ∂q/∂r ∂q/∂rᵀ + σ_b² ∂q/∂b ∂q/∂bᵀ + (σ_det² + σ_model²) I

(derivatives by central differences through the geometry core), and d²_ij = (d_j − q_i)ᵀ Σ_i⁻¹ (d_j − q_i).

Attitude (``estimate_attitude``): the ship pitches and rolls, and the camera guess may be off by a
degree, so predictions can sit tens of pixels from their vessels. Each (candidate, detection) pair
proposes the θ that maps one onto the other (linearised, with a Gaussian prior on θ); each proposal
is scored by the truncated χ² (MSAC) of all candidates against their nearest detections. One pair
cannot tell roll, so proposals are made at each roll of a grid (±2.5σ of its prior, the frame
re-linearised exactly at each). The best is refined by least squares over its inliers and the frame
re-projected exactly at it (three times).
Frames are solved in two passes: the second centres the prior on the median attitude of the frames
that had at least three matches in the first (the camera's mount error and gyro bias are common to
all frames) with a tighter heading prior. With a rough camera guess the first pass runs through a
searched global pixel correction and the second through one fitted to the first's matches
(``correction.py``), refitted once more from the second's.

Assignment: d² > ``gate_chi2`` is forbidden; ``scipy.optimize.linear_sum_assignment`` minimises the
total d², leaving a candidate or a detection unmatched costing the gate; an assigned pair is
dropped as *ambiguous* when the best assignment without it, pairing one of the two with something
else, is less than ``ambiguity_margin`` worse — a wrong vessel is worse than no vessel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from seaeye_calib.nav.assignment import assign, d2_matrix, quad_form
from seaeye_calib.nav.correction import Correction, fit_correction
from seaeye_calib.nav.visibility import predict_px


@dataclass(frozen=True)
class AssociationOptions:
    gate_chi2: float = 13.8              # χ²(2 dof) 99.9 %
    detection_sigma_px: float = 1.5
    model_sigma_px: float = 2.0          # what the camera guess gets wrong beyond attitude
    estimate_attitude: bool = True
    prior_sigma_deg: tuple = (3.0, 5.0, 2.0)   # pass 1: per-frame δpitch, δroll, δheading
    pass2_sigma_deg: tuple = (1.5, 3.0, 0.3)   # pass 2, around the median of pass 1
    ambiguity_margin: float = 4.0
    min_inliers_common: int = 3
    known_attitude_sigma_deg: float = 0.3      # σ of a frame's measured pitch/roll
    fit_correction: bool = True                # global pixel correction of the guess (correction.py)
    corrected_sigma_px: float = 2.0            # model σ once corrected
    min_matches_correction: int = 10
    min_frames_correction: int = 3
    roll_grid: int = 11                        # roll values searched, ±2.5 σ of its prior


@dataclass
class FrameInput:
    """One frame: candidates (N) and detections (M, 2)."""

    range_m: np.ndarray
    rel_bearing_deg: np.ndarray
    range_sigma_m: np.ndarray
    bearing_sigma_deg: np.ndarray
    det_px: np.ndarray
    attitude_rad: tuple | None = None   # (pitch, roll) measured elsewhere (the runner's horizon), or None


@dataclass
class FrameResult:
    pairs: list = field(default_factory=list)       # (candidate index, detection index, d²)
    pred_px: np.ndarray | None = None               # (N, 2) at the final attitude
    theta_rad: tuple = (0.0, 0.0, 0.0)              # δpitch, δroll, δheading
    ambiguous: list = field(default_factory=list)   # (candidate index, detection index)
    n_inliers: int = 0
    correction: Correction | None = None            # the global pixel correction used (correction.py)


# ------------------------------------------------------------------------------ predictions
_H_ANG = 1e-5   # rad, finite-difference steps
_H_REL = 1e-4   # relative step in range


def _linearise(camera, frames: list[FrameInput], thetas: list[np.ndarray], corr: Correction | None = None):
    """Per frame: q (N, 2), J_theta (N, 2, 3), dq/dr (N, 2), dq/db (N, 2, per radian) at θ, in one
    batched call of the geometry core; through the global pixel correction when given."""
    lin = _linearise_raw(camera, frames, thetas)
    if corr is None:
        return lin
    out = []
    for q, J, dqdr, dqdb in lin:
        D = corr.jacobian(q)
        out.append((corr.apply(q), np.einsum("nij,njk->nik", D, J), np.einsum("nij,nj->ni", D, dqdr),
                    np.einsum("nij,nj->ni", D, dqdb)))
    return out


def _linearise_raw(camera, frames: list[FrameInput], thetas: list[np.ndarray]):
    rs, bs, ps, rls, hs = [], [], [], [], []
    sizes = []
    for fr, th in zip(frames, thetas):
        n = len(fr.range_m)
        sizes.append(n)
        r = fr.range_m
        b = fr.rel_bearing_deg
        dr = _H_REL * r
        db = math.degrees(_H_ANG)
        p, rl, h = th
        variants = [(r, b, p, rl, h),
                    (r, b, p + _H_ANG, rl, h), (r, b, p - _H_ANG, rl, h),
                    (r, b, p, rl + _H_ANG, h), (r, b, p, rl - _H_ANG, h),
                    (r, b, p, rl, h + _H_ANG), (r, b, p, rl, h - _H_ANG),
                    (r + dr, b, p, rl, h), (r - dr, b, p, rl, h),
                    (r, b + db, p, rl, h), (r, b - db, p, rl, h)]
        for vr, vb, vp, vrl, vh in variants:
            rs.append(vr)
            bs.append(vb)
            ps.append(np.full(n, vp))
            rls.append(np.full(n, vrl))
            hs.append(np.full(n, vh))
    if not rs or sum(sizes) == 0:
        return [(np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros((0, 2)), np.zeros((0, 2))) for _ in frames]
    q_all = predict_px(camera, np.concatenate(rs), np.concatenate(bs), np.concatenate(ps), np.concatenate(rls),
                       np.concatenate(hs))
    out, k = [], 0
    for fr, n in zip(frames, sizes):
        qs = [q_all[k + i * n:k + (i + 1) * n] for i in range(11)]
        k += 11 * n
        J = np.stack([(qs[1] - qs[2]), (qs[3] - qs[4]), (qs[5] - qs[6])], axis=-1) / (2 * _H_ANG)
        dqdr = (qs[7] - qs[8]) / (2 * _H_REL * fr.range_m)[:, None]
        dqdb = (qs[9] - qs[10]) / (2 * _H_ANG)
        out.append((qs[0], J, dqdr, dqdb))
    return out


def _cov(fr: FrameInput, dqdr, dqdb, options) -> np.ndarray:
    """(N, 2, 2) pixel covariance of the predictions from the range and bearing σ, plus detection σ²."""
    sr = np.asarray(fr.range_sigma_m, float)[:, None, None]
    sb = np.radians(np.asarray(fr.bearing_sigma_deg, float))[:, None, None]
    cov = sr ** 2 * np.einsum("ni,nj->nij", dqdr, dqdr) + sb ** 2 * np.einsum("ni,nj->nij", dqdb, dqdb)
    return cov + options.detection_sigma_px ** 2 * np.eye(2)


def _weights(fr: FrameInput, dqdr, dqdb, options, model_sigma_px: float) -> np.ndarray:
    """(N, 2, 2) inverse pixel covariances (NaN-safe: unseen candidates get zero weight)."""
    cov = _cov(fr, dqdr, dqdb, options) + model_sigma_px ** 2 * np.eye(2)
    bad = ~np.isfinite(cov).all(axis=(1, 2))
    cov[bad] = np.eye(2)
    W = np.linalg.inv(cov)
    W[bad] = 0.0
    return W


def _msac(d2, gate):
    """Truncated χ² cost of each candidate's best detection (candidates without a prediction excluded)."""
    best = np.min(d2, axis=-1) if d2.shape[-1] else np.full(d2.shape[:-1], gate)
    return np.minimum(best, gate)


# ------------------------------------------------------------------------------ one frame
def _solve_theta(q, J, W, det, pairs, prior_mean, P):
    """Least-squares θ over (i, j) pairs, linearised at the current prediction, with prior (mean, P)."""
    A = P.copy()
    g = P @ prior_mean
    for i, j in pairs:
        JW = J[i].T @ W[i]
        A += JW @ J[i]
        g += JW @ (det[j] - q[i])
    return np.linalg.solve(A, g)


def _hypotheses(q, J, W, det, prior_mean, P, gate):
    """Best θ increment over single-pair proposals (and 'no change'), by MSAC + prior: (Δθ, cost)."""
    ok = np.isfinite(q).all(axis=1)
    idx = np.flatnonzero(ok)
    M = len(det)
    if len(idx) == 0 or M == 0:
        return np.zeros(3), float(gate) * len(idx)
    Jv, Wv, qv = J[idx], W[idx], q[idx]
    A = np.einsum("nki,nkl,nlj->nij", Jv, Wv, Jv) + P          # (n, 3, 3)
    Ainv = np.linalg.inv(A)
    e = det[None, :, :] - qv[:, None, :]                       # (n, M, 2)
    g = np.einsum("nki,nkl,nml->nmi", Jv, Wv, e) + (P @ prior_mean)[None, None, :]
    th = np.einsum("nij,nmj->nmi", Ainv, g).reshape(-1, 3)     # (n*M, 3) absolute increments
    th = np.vstack([prior_mean[None, :], np.zeros((1, 3)), th])
    # score every proposal: residuals of all candidates to all detections (in blocks, for memory)
    cost = np.empty(len(th))
    block = max(1, 200000 // max(1, len(idx) * M))
    for a in range(0, len(th), block):
        t = th[a:a + block]
        pred = qv[None, :, :] + np.einsum("nij,hj->hni", Jv, t)    # (h, n, 2)
        ee = det[None, None, :, :] - pred[:, :, None, :]           # (h, n, M, 2)
        d2 = quad_form(ee, Wv)                                         # (h, n, M)
        dp = t - prior_mean[None, :]
        cost[a:a + block] = np.minimum(d2.min(axis=2), gate).sum(axis=1) + np.einsum("hi,ij,hj->h", dp, P, dp)
    i = int(np.argmin(cost))
    return th[i], float(cost[i])


def associate(camera, frames: list[FrameInput], options: AssociationOptions | None = None) -> list[FrameResult]:
    """Associate candidates with detections in every frame (see the module docstring)."""
    options = options or AssociationOptions()
    gate = options.gate_chi2
    if not options.estimate_attitude:
        thetas = [np.array([*(fr.attitude_rad or (0.0, 0.0)), 0.0]) for fr in frames]
        lin = _linearise(camera, frames, thetas)
        out = []
        for fr, th, (q, J, dqdr, dqdb) in zip(frames, thetas, lin):
            d2 = d2_matrix(q, _weights(fr, dqdr, dqdb, options, options.model_sigma_px), fr.det_px.reshape(-1, 2))
            pairs, amb = assign(d2, gate, options.ambiguity_margin)
            out.append(FrameResult(pairs, q, tuple(th), amb, len(pairs)))
        return out
    P1 = np.diag(1.0 / np.radians(options.prior_sigma_deg) ** 2)
    P2 = np.diag(1.0 / np.radians(options.pass2_sigma_deg) ** 2)
    sigma = options.model_sigma_px
    corr0 = None
    if options.fit_correction and sigma > options.corrected_sigma_px:
        # a rough guess: search the correction's scale and radial term first (all frames at once)
        corr0 = _search_correction(camera, frames, options, P1, sigma)
    results = _pass(camera, frames, options, [np.zeros(3) for _ in frames], P1, corr0, sigma)
    corr = None
    if options.fit_correction:
        corr, results = _with_correction(camera, frames, options, results, corr0, sigma)
        if corr is not None:
            sigma = min(sigma, options.corrected_sigma_px)
    common = _common_attitude(frames, results, options)
    results = _pass(camera, frames, options, [common.copy() for _ in frames], P2, corr, sigma)
    if corr is not None:   # once more, from the larger set of matches
        corr2, res2 = _with_correction(camera, frames, options, results, corr, sigma)
        if corr2 is not None:
            corr = corr2
            common = _common_attitude(frames, res2, options)
            results = _pass(camera, frames, options, [common.copy() for _ in frames], P2, corr, sigma)
    return results


def _search_correction(camera, frames, options, P, sigma, max_frames: int = 12, roll_steps: int = 5):
    """Coordinate search of the correction's scale s (= s_x = s_y) and k₁ over grids, each value
    scored by the summed MSAC cost of the best single-pair proposals of up to ``max_frames`` frames
    (those with the most candidates × detections), at ``roll_steps`` rolls of the prior."""
    rank = sorted(range(len(frames)), key=lambda k: -len(frames[k].range_m) * len(frames[k].det_px))
    use = [k for k in rank[:max_frames] if len(frames[k].range_m) and len(frames[k].det_px)]
    if len(use) < options.min_frames_correction:
        return None
    grid = np.linspace(-2.0, 2.0, roll_steps)
    sub, starts = [], []
    for k in use:
        for g in grid:
            sub.append(frames[k])
            starts.append(np.array([0.0, g / math.sqrt(P[1, 1]), 0.0]))
    raw = _linearise_raw(camera, sub, starts)
    Ph = P.copy()
    Ph[1, 1] = 1e12
    base = Correction.identity(camera)

    def cost(sc, k1):
        corr = Correction(base.cx, base.cy, base.f, sc, sc, k1, 0.0)
        per = {}
        for (q, J, dqdr, dqdb), fr, th in zip(raw, sub, starts):
            D = corr.jacobian(q)
            qc, Jc = corr.apply(q), np.einsum("nij,njk->nik", D, J)
            W = _weights(fr, np.einsum("nij,nj->ni", D, dqdr), np.einsum("nij,nj->ni", D, dqdb), options, sigma)
            c = _hypotheses(qc, Jc, W, fr.det_px.reshape(-1, 2), np.zeros(3), Ph, options.gate_chi2)[1]
            c += th[1] ** 2 * P[1, 1]
            per[id(fr)] = min(per.get(id(fr), math.inf), c)
        return sum(per.values())

    sc, k1 = 1.0, 0.0
    for _ in range(2):
        sc = min(np.linspace(0.75, 1.35, 13), key=lambda x: cost(x, k1))
        k1 = min(np.linspace(-0.5, 0.2, 8), key=lambda x: cost(sc, x))
    return Correction(base.cx, base.cy, base.f, float(sc), float(sc), float(k1), 0.0)


def _common_attitude(frames, results, options) -> np.ndarray:
    """Median attitude of the frames with enough matches (the heading also over measured frames)."""
    confident = [r.theta_rad for r, fr in zip(results, frames)
                 if r.n_inliers >= options.min_inliers_common and fr.attitude_rad is None]
    measured = [r.theta_rad[2] for r, fr in zip(results, frames)
                if r.n_inliers >= options.min_inliers_common and fr.attitude_rad is not None]
    common = np.median(np.array(confident), axis=0) if confident else np.zeros(3)
    if measured:
        common[2] = np.median(np.array(measured + [c[2] for c in confident]))
    return common


def _with_correction(camera, frames, options, results, corr0, sigma):
    """Fit the global pixel correction from ``results``' matches; (correction, results with the
    frames' attitudes moved by the fit) or (None, results) when there is too little to fit."""
    with_pairs = [k for k, r in enumerate(results) if r.pairs]
    n_pairs = sum(len(results[k].pairs) for k in with_pairs)
    if len(with_pairs) < options.min_frames_correction or n_pairs < options.min_matches_correction:
        return None, results
    thetas = [np.array(results[k].theta_rad) for k in with_pairs]
    sub = [frames[k] for k in with_pairs]
    lin = _linearise_raw(camera, sub, thetas)
    data = []
    for fr, res, (q, J, dqdr, dqdb) in zip(sub, (results[k] for k in with_pairs), lin):
        C = _cov(fr, dqdr, dqdb, options)
        ii = [i for i, _, _ in res.pairs]
        jj = [j for _, j, _ in res.pairs]
        data.append((q[ii], J[ii], C[ii], fr.det_px.reshape(-1, 2)[jj]))
    start = corr0 if corr0 is not None else Correction.identity(camera)
    final = options.corrected_sigma_px
    schedule = [sigma] + ([max(final, 0.5 * sigma), final] if sigma > final else [])
    corr, dth, kept = fit_correction(start, data, sigma_schedule=schedule, gate_chi2=options.gate_chi2,
                                     theta_prior_rad=np.radians(options.prior_sigma_deg))
    if kept < max(options.min_matches_correction, 0.5 * n_pairs):
        return None, results
    moved = list(results)
    for k, d in zip(with_pairs, dth):
        r = results[k]
        moved[k] = FrameResult(r.pairs, r.pred_px, tuple(np.array(r.theta_rad) + d), r.ambiguous, r.n_inliers, corr)
    return corr, moved


def _pass(camera, frames, options, prior_means, P, corr=None, sigma=None):
    sigma = options.model_sigma_px if sigma is None else sigma
    gate = options.gate_chi2
    n_f = len(frames)
    dets = [fr.det_px.reshape(-1, 2) for fr in frames]
    thetas, Ps = [], []
    for k, fr in enumerate(frames):
        th = np.array(prior_means[k], float)
        Pf = P.copy()
        if fr.attitude_rad is not None:   # a measured attitude: the prior sits on it, tightly
            th[:2] = fr.attitude_rad
            Pf[0, 0] = Pf[1, 1] = 1.0 / math.radians(options.known_attitude_sigma_deg) ** 2
        prior_means[k] = th.copy()
        thetas.append(th)
        Ps.append(Pf)
    # proposals: a single (candidate, detection) pair fixes pitch and heading but not roll, so roll
    # is searched on a grid around its prior (exactly re-linearised at each value), pitch and heading
    # proposed from every pair, and everything scored by MSAC with the prior
    grid = np.linspace(-2.5, 2.5, options.roll_grid) if options.roll_grid > 1 else np.zeros(1)
    starts, owners = [], []
    for k, fr in enumerate(frames):
        sig_roll = 1.0 / math.sqrt(Ps[k][1, 1])
        for g in (grid if fr.attitude_rad is None else np.zeros(1)):
            th = thetas[k].copy()
            th[1] += g * sig_roll
            starts.append(th)
            owners.append(k)
    lin_all = _linearise(camera, [frames[k] for k in owners], starts, corr)
    best = [(math.inf, thetas[k]) for k in range(n_f)]
    for (q, J, dqdr, dqdb), k, th0 in zip(lin_all, owners, starts):
        W = _weights(frames[k], dqdr, dqdb, options, sigma)
        Ph = Ps[k].copy()
        Ph[1, 1] = 1e12   # roll held at the grid value for the proposals
        prior_delta = np.array(prior_means[k]) - th0
        prior_delta[1] = 0.0
        delta, cost = _hypotheses(q, J, W, dets[k], prior_delta, Ph, gate)
        dr = th0[1] - prior_means[k][1]
        cost += dr * dr * Ps[k][1, 1]
        if cost < best[k][0]:
            best[k] = (cost, th0 + delta)
    thetas = [b[1] for b in best]
    # refine: re-linearise at θ, assign, least squares over the inliers; three times
    for _ in range(3):
        lin = _linearise(camera, frames, thetas, corr)
        for k in range(n_f):
            q, J, dqdr, dqdb = lin[k]
            W = _weights(frames[k], dqdr, dqdb, options, sigma)
            d2 = d2_matrix(q, W, dets[k])
            pairs, amb = assign(d2, gate, options.ambiguity_margin)
            use = [(i, j) for i, j, _ in pairs] + amb
            if use:
                delta = _solve_theta(q, J, W, dets[k], use, np.array(prior_means[k]) - thetas[k], Ps[k])
                thetas[k] = thetas[k] + delta
    lin = _linearise(camera, frames, thetas, corr)
    results = []
    for k in range(n_f):
        q, J, dqdr, dqdb = lin[k]
        W = _weights(frames[k], dqdr, dqdb, options, sigma)
        d2 = d2_matrix(q, W, dets[k])
        pairs, amb = assign(d2, gate, options.ambiguity_margin)
        results.append(FrameResult(pairs, q, tuple(float(x) for x in thetas[k]), amb, len(pairs), corr))
    return results
