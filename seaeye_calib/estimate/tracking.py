"""Vessels followed from frame to frame: a Kalman filter per target in range and bearing.

One frame's range is as good as one waterline measurement: at 3–5 km a third of a pixel is ~10 %
of the range. A vessel moves smoothly, so the frames before it say as much again; a bridge display
(TTM, *tracked* target message) also wants a target to keep its number. This module pairs each
frame's ranged detections with the tracks of the frames before and filters them.

Model. Per track two independent constant-velocity Kalman filters:

* log-range ℓ = ln s with its rate: the error of a range from a waterline row is nearly
  proportional to s (to s² in metres per pixel, but the pixel σ shrinks with the hull), and a
  multiplicative error is symmetric in ℓ; process noise: white acceleration of σ ``accel_mps2``
  in metres, i.e. (σ_a / s)² in ℓ;
* relative bearing b (degrees) with its rate; process noise σ ``bearing_accel_dps2`` (the own
  ship's turns and yaw move every relative bearing).

Measurement. With the camera's height and effective Earth radius (``Tracker(height_m=, r_eff_m=)``,
as the runner builds it) a range is measured as the depression δ(s) of its ray
(geometry.earth.depression_of_range) with σ_δ = σ_s·|dδ/ds| at the measured range — the waterline
pixel's own error as an angle, the same whether the row lands high (a range far too far, with a
σ to match) or low (a little too near, a small σ) — through an iterated extended Kalman update,
δ linearised at the track's log-range (re-linearised 3 times at the updated one; tracks are kept
within 0.995 of the horizon distance, where δ stops telling ranges apart). Weighted by σ_s taken
at the measured range instead (log-range measurements, the mode without a camera), a far track
leaned near: −2 % after 30 frames at 7 km with 0.4 px noise (tests/test_tracking.py), and on the
thesis-sd demo 5–10 km tracks had 29.4 % median error (28.0 % now; frames 14.5 %: what is left
there is the frames' own error, which drifts as the detector's box bottoms do and no filter
removes).

The measurement σ is the detection's per-frame part — the waterline fit and this frame's attitude
(``range_points``' ``range_sigma_frame_m``): the kept part — the calibration's, the waterline
model's share that a vessel keeps frame after frame (a far hull's edge taken on the same wave
pattern) and the box centre's offset from the hull centre (bearing) — is the same in every
frame, filtering does not shrink it, and it is added back to the track's σ
(``range_sigma_kept_m``).

Association. Every track is predicted to the frame's time; a detection and a track may pair when
the normalised innovation d² = Δℓ² / (P_ℓ + R_ℓ) + Δb² / (P_b + R_b) — with the depression,
Δδ² / (H² P_ℓ + R_δ) in place of the first term — is at most ``gate²``; among
the allowed pairs the assignment minimises Σ d² with a track or detection left unpaired costing
gate² (``nav.assignment.gated_pairs``, the AIS matcher's).
Detections left over start tracks; a track not updated for ``max_coast_s`` is dropped.
Detections without a finite range (at or above the horizon) are not tracked.

Times are seconds (the frames' UTC times; else the runner's: a video's frame index over its frame
rate, else 1 s after the frame before).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from seaeye_calib.geometry import earth
from seaeye_calib.nav.assignment import gated_pairs
from seaeye_calib.nav.geodesy import wrap180


@dataclass(frozen=True)
class TrackerSettings:
    """gate: association gate in σ of the innovation (2 degrees of freedom: 4 ≈ 99.97 %).
    accel_mps2: 1-σ of a target's range acceleration (m/s²; relative motion of two ships).
    bearing_accel_dps2: 1-σ of its relative-bearing acceleration (deg/s²).
    rate_sigma_mps, bearing_rate_sigma_dps: 1-σ of a new track's range rate (m/s) and bearing rate.
    max_coast_s: a track not seen for this long is dropped.
    drift_sigma: a track's log-range restarts from the measurement when the running mean
        (halving weights) of its normalised innovations exceeds this (filter divergence).
    confirm_updates: a track is "tracking" (TTM status T) from this many updates, "acquiring" before."""

    gate: float = 4.0
    accel_mps2: float = 0.3
    bearing_accel_dps2: float = 0.05
    rate_sigma_mps: float = 15.0
    bearing_rate_sigma_dps: float = 1.0
    max_coast_s: float = 10.0
    drift_sigma: float = 2.0
    confirm_updates: int = 3


def _predict(x, P, dt, q):
    """One track's constant-velocity state x = (value, rate) with covariance P = (P₀₀, P₀₁, P₁₁)
    (float tuples), ``dt`` seconds later under white acceleration of spectral density q
    (units²/s³): x ← F x, P ← F P Fᵀ + q [[dt³/3, dt²/2], [dt²/2, dt]], F = [[1, dt], [0, 1]].
    Plain floats: the tracker runs per track, and on a frame's handful of tracks each numpy call
    costs more than its arithmetic."""
    (v, rate), (a, b, c) = x, P
    return (v + dt * rate, rate), (a + dt * (2.0 * b + dt * c) + q * dt ** 3 / 3.0,
                                   b + dt * c + q * (dt * dt) / 2.0, c + q * dt)


def _update(x, P, z, r, H=1.0, z_pred=None):
    """The (extended) Kalman update of one track's state x, covariance P (as ``_predict``'s) by a
    measurement z of variance r. With ``H`` = 1 (the default) the measurement is the value itself;
    else z is a function g of the value with slope H = g′ and predicted value ``z_pred`` (g(x₀) at
    the state; in an iterated update g(ℓⱼ) + H(ℓⱼ)(x₀ − ℓⱼ), linearised at ℓⱼ):
    S = H² P₀₀ + r, gain K = (P₀₀, P₀₁) H / S, x ← x + K (z − z_pred), P ← (I − K [H 0]) P."""
    (v, rate), (a, b, c) = x, P
    if z_pred is None:
        z_pred = v
    s = H * H * a + r
    nu = z - z_pred
    return (v + a * H / s * nu, rate + b * H / s * nu), (a * r / s, b * r / s, c - H * H * b * b / s)


def depression_rad(s_m, height_m: float, r_eff_m: float):
    """Depression below the horizontal (rad) of the sea point at surface distance s (m) and its
    slope dδ/ds (rad/m), numpy (a float: math, the tracker's per-track and per-detection calls):
    geometry.earth.depression_of_range's formula (tested against it and its JAX gradient),
    written again because it runs per frame on a handful of tracks, where a JAX call and its
    gradient cost more than the arithmetic: δ = atan2(N, D), N = h + R(1 − cos φ), D = R sin φ,
    φ = s/R; dδ/ds = (D sin φ − N cos φ) / (N² + D²), zero at the horizon."""
    if isinstance(s_m, float):
        m, phi = math, s_m / r_eff_m
    else:
        m, phi = np, np.asarray(s_m, float) / r_eff_m
        phi = np.where(np.isfinite(phi), phi, np.nan)
    sh = m.sin(0.5 * phi)
    sp = m.sin(phi)
    n = height_m + 2.0 * r_eff_m * (sh * sh)
    d = r_eff_m * sp
    return m.atan2(n, d), (d * sp - n * m.cos(phi)) / (n * n + d * d)


def _gated_pairs(d2, gate):
    """``nav.assignment.gated_pairs``: the (track, detection) pairs of the optimal gated assignment.
    When no track and no detection has two candidates within the gate, the pairs within it are
    that assignment (a pair costs d² ≤ gate against 2·gate for leaving both unpaired): the solver,
    whose call costs as much as the rest of the gate, is left out (most frames of a clip whose
    tracks have settled)."""
    rows, cols = (d2 <= gate).nonzero()
    if gate > 0 and len(set(rows.tolist())) == rows.size and len(set(cols.tolist())) == cols.size:
        return zip(rows.tolist(), cols.tolist())
    return gated_pairs(d2, gate)


def _floats(a, n: int) -> list[float]:
    """An argument of ``Tracker.update`` (None: 0; a number or (n,)) as n floats."""
    a = np.asarray(0.0 if a is None else a, float)
    return a.tolist() if a.shape == (n,) else np.broadcast_to(a, (n,)).tolist()


@dataclass(frozen=True)
class TrackEstimate:
    """A detection's track after this frame's update. Ranges in m, bearings in degrees, rates per s;
    σ include the calibration's share."""

    track: int
    updates: int
    range_m: float
    range_sigma_m: float
    range_rate_mps: float
    rel_bearing_deg: float
    bearing_sigma_deg: float


@dataclass(slots=True)
class _Track:
    """One track's state: its number, ``t`` (time of the state: its last update, s), ``updates``;
    ``L``, ``PL``: log-range filter (state, covariance as ``_predict``'s); ``B``, ``PB``: bearing's;
    ``drift``: the running mean of its normalised log-range innovations; ``kept``: Σ w,
    Σ w·(kept σ / range) over the log-range measurements and Σ w, Σ w·(kept σ) over the bearing
    ones, w their inverse variances: the track's estimate is their weighted mean, so the error they
    all share is the weighted mean of theirs (not the last detection's)."""

    id: int
    t: float
    updates: int
    L: tuple
    PL: tuple
    B: tuple
    PB: tuple
    drift: float
    kept: list


@dataclass
class Tracker:
    """The tracks of one camera's frames, in time order. ``update`` once per frame.

    State: ``_tracks``, one ``_Track`` each, in plain floats (the filters run per track: on a
    frame's handful of tracks each numpy call costs more than its arithmetic); as arrays over the
    tracks: ``ids`` (T,), their numbers, and ``L``, ``PL`` (T, 2), (T, 3), the log-range filters.
    Times must not go back: a frame earlier than the last one starts afresh (a new clip,
    ``reset``)."""

    settings: TrackerSettings = field(default_factory=TrackerSettings)
    height_m: float | None = None
    r_eff_m: float | None = None
    _tracks: list[_Track] = field(default_factory=list, init=False)
    _next_id: int = 1
    _s_horizon: float = field(init=False, default=math.inf)   # the camera's horizon distance (m)

    def __post_init__(self):
        if self.height_m is not None and self.r_eff_m is not None:
            self._s_horizon = float(earth.horizon_distance_m(self.height_m, self.r_eff_m))

    @property
    def _ell_max(self) -> float:
        """Tracks are kept within 0.995 of the horizon distance (inf without a camera)."""
        return math.log(0.995 * self._s_horizon)

    @property
    def n_tracks(self) -> int:
        return len(self._tracks)

    @property
    def ids(self) -> np.ndarray:
        return np.array([tr.id for tr in self._tracks], int)

    @property
    def L(self) -> np.ndarray:
        return np.array([tr.L for tr in self._tracks], float).reshape(-1, 2)

    @property
    def PL(self) -> np.ndarray:
        return np.array([tr.PL for tr in self._tracks], float).reshape(-1, 3)

    def reset(self) -> None:
        """No tracks (the numbering goes on: a number is never given twice)."""
        self._tracks = []

    def _start_log_range(self, ell, r_ell):
        """A log-range filter (state, covariance) started at a measurement ``ell`` of variance
        ``r_ell`` (kept short of the horizon), rate 0 with the σ of ``rate_sigma_mps`` (relative to
        the range)."""
        ell = min(ell, self._ell_max)
        rate_sigma = self.settings.rate_sigma_mps / math.exp(ell)
        return (ell, 0.0), (r_ell, 0.0, rate_sigma * rate_sigma)

    def update(self, t: float, range_m, sigma_frame_m, bearing_deg, bearing_sigma_frame_deg,
               sigma_kept_m=None, bearing_sigma_kept_deg=None) -> list[TrackEstimate | None]:
        """Associate and filter one frame's detections (arrays (N,)); one ``TrackEstimate`` per
        detection in their order (None for one without a finite range or σ).

        ``sigma_frame_m`` / ``bearing_sigma_frame_deg``: the per-frame 1-σ (waterline fit, attitude);
        ``sigma_kept_m`` / ``bearing_sigma_kept_deg``: the part every frame shares (calibration,
        waterline model; added to the track's σ)."""
        st, t = self.settings, float(t)
        s = np.atleast_1d(np.asarray(range_m, float))
        n = s.size
        s = s.tolist()
        ss, b, sb, sc, bc = (_floats(a, n) for a in (sigma_frame_m, bearing_deg, bearing_sigma_frame_deg,
                                                     sigma_kept_m, bearing_sigma_kept_deg))
        tracks = self._tracks
        if tracks and t < max(tr.t for tr in tracks):
            tracks = []
        tracks = self._tracks = [tr for tr in tracks if t - tr.t <= st.max_coast_s]
        ell_max = self._ell_max
        depr = math.isfinite(ell_max)   # (a camera's height and Earth radius given)
        h_m, r_eff = (float(self.height_m), float(self.r_eff_m)) if depr else (None, None)
        # the detections with a finite range and σ: (index, log-range ℓ and its variance, the range
        # measurement z — ℓ, or the depression — and its variance, bearing and its variance, the
        # terms of the kept σ: 1/r_ℓ, kept σ / range / r_ℓ, 1/r_b, kept σ / r_b)
        dets = []
        for j in range(n):
            sj, ssj, sbj = s[j], ss[j], sb[j]
            if not (math.isfinite(sj) and sj > 0 and math.isfinite(ssj) and ssj > 0 and math.isfinite(b[j])
                    and math.isfinite(sbj) and sbj > 0):
                continue
            ell, q = math.log(sj), ssj / sj
            r_ell = q * q
            if depr:
                # the range measured as the depression of its ray: a waterline pixel's error is the
                # same angle whether it lands high (far, towards the horizon) or low (near), while a
                # range's σ taken at the measured range is far larger for the high one — weighted by
                # those, a track leaned towards the too-near ranges (thesis-sd demo, 5–10 km: tracks
                # 29 % median error against the frames' own 15 %)
                # (beyond the horizon δ(s) turns back: such a range would read as a nearer one)
                if not sj < self._s_horizon:
                    continue
                z, slope = depression_rad(sj, h_m, r_eff)
                q = ssj * slope
                r = q * q
                if not (math.isfinite(r) and r > 0):
                    continue
            else:
                z, r = ell, r_ell
            r_b = sbj * sbj
            dets.append((j, ell, r_ell, z, r, b[j], r_b, [1.0 / r_ell, sc[j] / sj / r_ell, 1.0 / r_b, bc[j] / r_b]))
        # every track predicted to this frame: (log-range filter, bearing filter, predicted measurement
        # g and its slope H), with the depression H = dδ/dℓ = s·dδ/ds (kept short of the horizon,
        # where a pixel says nothing of the range)
        pred = []
        q_b = st.bearing_accel_dps2 ** 2
        for tr in tracks:
            dt = max(t - tr.t, 0.0)
            q = st.accel_mps2 / max(math.exp(tr.L[0]), 1.0)
            (ell, rate), PL = _predict(tr.L, tr.PL, dt, q * q)
            if depr:
                ell = min(ell, ell_max)
                s_p = math.exp(ell)
                g, H = depression_rad(s_p, h_m, r_eff)
                H = H * s_p
            else:
                g, H = ell, 1.0
            pred.append(((ell, rate), PL, *_predict(tr.B, tr.PB, dt, q_b), g, H))
        tr_of = [-1] * len(dets)
        if pred and dets:
            # the normalised innovations d² of every track and detection (the one tracks × detections
            # step: numpy)
            g, H, p_l, b_p, p_b = np.array([(p[4], p[5], p[1][0], p[2][0], p[3][0]) for p in pred]).T[:, :, None]
            z, r, bb, r_b = np.array([(d[3], d[4], d[5], d[6]) for d in dets]).T
            db = wrap180(bb - b_p)
            d2 = (z - g) ** 2 / (H * H * p_l + r) + db ** 2 / (p_b + r_b)
            for i_tr, j_det in _gated_pairs(d2, st.gate ** 2):
                tr_of[j_det] = i_tr
        # the paired tracks updated (the bearing measurement unwrapped next to the prediction) …
        pairs = [(dets[k], tracks[i], pred[i]) for k, i in enumerate(tr_of) if i >= 0]
        db = wrap180(np.array([d[5] - p[2][0] for d, _, p in pairs])).tolist() if pairs else []
        for (d, tr, p), db_k in zip(pairs, db):
            _, ell, r_ell, z, r, _, r_b, kn = d
            Lp, PLp, Bp, PBp, zp, H = p
            # a track whose innovations keep one sign is wrong, not unlucky (an early, confidently
            # wrong waterline holds a filter whose later measurements are less certain): it restarts
            # from this measurement, keeping its number
            nu = (z - zp) / math.sqrt(H * H * PLp[0] + r)
            tr.drift = 0.5 * tr.drift + 0.5 * nu
            # with the depression an iterated update: linearised at the prediction, then 3 times
            # again at the updated range (a far-off prediction's slope overshoots),
            # z_pred = g(ℓⱼ) + H(ℓⱼ)·(ℓ_pred − ℓⱼ)
            for it in range(4 if depr else 1):
                (lj, rate), PL = _update(Lp, PLp, z, r, H, zp)
                lj = min(lj, ell_max)
                if it < 3 and depr:
                    s_j = math.exp(lj)
                    gj, H = depression_rad(s_j, h_m, r_eff)
                    H = H * s_j
                    zp = gj + H * (Lp[0] - lj)
            tr.L, tr.PL = (lj, rate), PL
            # the information each measurement gave the log-range: H²/r (1/r_ℓ without the depression)
            w_l = H * H / r
            kp = tr.kept
            tr.kept = [kp[0] + w_l, kp[1] + w_l * kn[1] / kn[0], kp[2] + kn[2], kp[3] + kn[3]]
            if abs(tr.drift) > st.drift_sigma:
                tr.L, tr.PL = self._start_log_range(ell, r_ell)
                tr.drift = 0.0
                tr.kept[:2] = kn[:2]
            tr.B, tr.PB = _update(Bp, PBp, Bp[0] + db_k, r_b)
            tr.t = t
            tr.updates += 1
        # (a track not paired keeps its last state and time: predicted from there next frame)
        # a new track for each detection left over
        for k, (_, ell, r_ell, _, _, bb, r_b, kn) in enumerate(dets):
            if tr_of[k] < 0:
                tr_of[k] = len(tracks)
                tracks.append(_Track(self._next_id, t, 1, *self._start_log_range(ell, r_ell), (bb, 0.0),
                                     (r_b, 0.0, st.bearing_rate_sigma_dps ** 2), 0.0, kn))
                self._next_id += 1
        # σ: the filter's and the kept share's in quadrature (one hypot for all)
        est = [tracks[i] for i in tr_of]
        hyp = np.hypot(np.sqrt([[tr.PL[0] for tr in est], [tr.PB[0] for tr in est]]),
                       [[tr.kept[1] / tr.kept[0] for tr in est], [tr.kept[3] / tr.kept[2] for tr in est]]).tolist()
        out: list[TrackEstimate | None] = [None] * n
        for k, (d, tr) in enumerate(zip(dets, est)):
            rng = math.exp(tr.L[0])
            out[d[0]] = TrackEstimate(track=tr.id, updates=tr.updates, range_m=rng, range_sigma_m=rng * hyp[0][k],
                                      range_rate_mps=rng * tr.L[1], rel_bearing_deg=wrap180(tr.B[0]),
                                      bearing_sigma_deg=hyp[1][k])
        return out
