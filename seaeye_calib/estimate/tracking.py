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
    """Constant-velocity states x (T, 2) = (value, rate) with covariances P (T, 3) = (P₀₀, P₀₁, P₁₁),
    ``dt`` (T,) seconds later under white acceleration of spectral density q (T,) (units²/s³):
    x ← F x, P ← F P Fᵀ + q [[dt³/3, dt²/2], [dt²/2, dt]], F = [[1, dt], [0, 1]]. Written out
    element by element (vectorised over the tracks: a frame's worth of 2×2 products as numpy
    calls cost more than the rest of the runner's ranging)."""
    a, b, c = P.T
    x = np.stack([x[:, 0] + dt * x[:, 1], x[:, 1]], 1)
    P = np.stack([a + dt * (2.0 * b + dt * c) + q * dt ** 3 / 3.0, b + dt * c + q * dt ** 2 / 2.0, c + q * dt], 1)
    return x, P


def _update(x, P, z, r, H=None, z_pred=None):
    """The (extended) Kalman update of states (T, 2), covariances (T, 3) by measurements z (T,) of
    variances r (T,). Without ``H`` the measurement is the value itself; with it, z is a function
    g of the value with slope H = g′ (T,) and predicted value ``z_pred`` (g(x₀) at the state; in
    an iterated update g(ℓⱼ) + H(ℓⱼ)(x₀ − ℓⱼ), linearised at ℓⱼ):
    S = H² P₀₀ + r, gain K = (P₀₀, P₀₁) H / S, x ← x + K (z − z_pred), P ← (I − K [H 0]) P."""
    a, b, c = P.T
    if H is None:
        H, z_pred = np.ones_like(a), x[:, 0]
    s = H * H * a + r
    nu = z - z_pred
    x = np.stack([x[:, 0] + a * H / s * nu, x[:, 1] + b * H / s * nu], 1)
    P = np.stack([a * r / s, b * r / s, c - H * H * b * b / s], 1)
    return x, P


def depression_rad(s_m, height_m: float, r_eff_m: float):
    """Depression below the horizontal (rad) of the sea point at surface distance s (m) and its
    slope dδ/ds (rad/m), numpy: geometry.earth.depression_of_range's formula (tested against it and
    its JAX gradient), written again because it runs per frame on a handful of tracks, where a
    JAX call and its gradient cost more than the arithmetic: δ = atan2(N, D),
    N = h + R(1 − cos φ), D = R sin φ, φ = s/R; dδ/ds = (D sin φ − N cos φ) / (N² + D²), zero at
    the horizon."""
    phi = np.asarray(s_m, float) / r_eff_m
    phi = np.where(np.isfinite(phi), phi, np.nan)
    n = height_m + 2.0 * r_eff_m * np.sin(0.5 * phi) ** 2
    d = r_eff_m * np.sin(phi)
    return np.arctan2(n, d), (d * np.sin(phi) - n * np.cos(phi)) / (n * n + d * d)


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


@dataclass
class Tracker:
    """The tracks of one camera's frames, in time order. ``update`` once per frame.

    State, one row per track: ``ids``, ``t`` (time of its state: its last update, s), ``updates``;
    ``L``, ``PL``: log-range filter (state, covariance); ``B``, ``PB``: bearing's; ``kept`` (N, 4):
    Σ w, Σ w·(kept σ / range) over the log-range measurements and Σ w, Σ w·(kept σ) over the
    bearing ones, w their inverse variances: the track's estimate is their weighted mean, so the
    error they all share is the weighted mean of theirs (not the last detection's). Times must not
    go back: a frame earlier than the last one starts afresh (a new clip, ``reset``)."""

    settings: TrackerSettings = field(default_factory=TrackerSettings)
    height_m: float | None = None
    r_eff_m: float | None = None
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    updates: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    L: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    PL: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    B: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    PB: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    drift: np.ndarray = field(default_factory=lambda: np.zeros(0))   # mean normalised log-range innovation
    kept: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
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
        return self.ids.size

    def reset(self) -> None:
        """No tracks (the numbering goes on: a number is never given twice)."""
        self._keep(np.zeros(self.n_tracks, bool))

    def _keep(self, keep):
        for name in ("ids", "t", "updates", "L", "PL", "B", "PB", "drift", "kept"):
            setattr(self, name, getattr(self, name)[keep])

    def _start_log_range(self, ell, r_ell):
        """Log-range filters (state, covariance) started at measurements ``ell`` of variance ``r_ell``
        (kept short of the horizon), rate 0 with the σ of ``rate_sigma_mps`` (relative to the range)."""
        ell = np.minimum(ell, self._ell_max)
        rate_var = (self.settings.rate_sigma_mps / np.exp(ell)) ** 2
        z = np.zeros(ell.size)
        return np.stack([ell, z], 1), np.stack([r_ell, z, rate_var], 1)

    def update(self, t: float, range_m, sigma_frame_m, bearing_deg, bearing_sigma_frame_deg,
               sigma_kept_m=None, bearing_sigma_kept_deg=None) -> list[TrackEstimate | None]:
        """Associate and filter one frame's detections (arrays (N,)); one ``TrackEstimate`` per
        detection in their order (None for one without a finite range or σ).

        ``sigma_frame_m`` / ``bearing_sigma_frame_deg``: the per-frame 1-σ (waterline fit, attitude);
        ``sigma_kept_m`` / ``bearing_sigma_kept_deg``: the part every frame shares (calibration,
        waterline model; added to the track's σ)."""
        st = self.settings
        s = np.atleast_1d(np.asarray(range_m, float))
        n = s.size
        ss, b, sb, sc, bc = (np.broadcast_to(np.asarray(0.0 if a is None else a, float), (n,)) for a in
                             (sigma_frame_m, bearing_deg, bearing_sigma_frame_deg, sigma_kept_m, bearing_sigma_kept_deg))
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(s) & (s > 0) & np.isfinite(ss) & (ss > 0) & np.isfinite(b) & np.isfinite(sb) & (sb > 0)
        if self.n_tracks and t < self.t.max():
            self.reset()
        live = t - self.t <= st.max_coast_s
        if not live.all():
            self._keep(live)
        ell_max = self._ell_max
        depr = math.isfinite(ell_max)   # (a camera's height and Earth radius given)
        if depr:
            # the range measured as the depression of its ray: a waterline pixel's error is the
            # same angle whether it lands high (far, towards the horizon) or low (near), while a
            # range's σ taken at the measured range is far larger for the high one — weighted by
            # those, a track leaned towards the too-near ranges (thesis-sd demo, 5–10 km: tracks
            # 29 % median error against the frames' own 15 %)
            with np.errstate(invalid="ignore", over="ignore"):
                z_d, slope = depression_rad(s, self.height_m, self.r_eff_m)
                r_d = (ss * slope) ** 2
                # (beyond the horizon δ(s) turns back: such a range would read as a nearer one)
                ok &= np.isfinite(r_d) & (r_d > 0) & (s < self._s_horizon)
        idx = np.flatnonzero(ok)
        ell, r_ell = np.log(s[idx]), (ss[idx] / s[idx]) ** 2
        bb, r_b = b[idx], sb[idx] ** 2
        kept_new = np.stack([1.0 / r_ell, sc[idx] / s[idx] / r_ell, 1.0 / r_b, bc[idx] / r_b], 1)
        # every track predicted to this frame
        dt = np.maximum(t - self.t, 0.0)
        L, PL = _predict(self.L, self.PL, dt, (st.accel_mps2 / np.maximum(np.exp(self.L[:, 0]), 1.0)) ** 2)
        B, PB = _predict(self.B, self.PB, dt, np.full(dt.shape, st.bearing_accel_dps2 ** 2))
        if depr:
            # each track's predicted depression and its slope in log-range, H = dδ/dℓ = s·dδ/ds
            # (kept short of the horizon, where a pixel says nothing of the range)
            L[:, 0] = np.minimum(L[:, 0], ell_max)
            g, H = depression_rad(np.exp(L[:, 0]), self.height_m, self.r_eff_m)
            H = H * np.exp(L[:, 0])
            z_m, r_m = z_d[idx], r_d[idx]
        else:
            g, H, z_m, r_m = L[:, 0], np.ones(self.n_tracks), ell, r_ell
        tr_of = np.full(idx.size, -1)
        if self.n_tracks and idx.size:
            db = wrap180(bb[None, :] - B[:, :1])
            d2 = (z_m[None, :] - g[:, None]) ** 2 / (H[:, None] ** 2 * PL[:, :1] + r_m) + db ** 2 / (PB[:, :1] + r_b)
            for i_tr, j_det in gated_pairs(d2, st.gate ** 2):
                tr_of[j_det] = i_tr
        # the paired tracks updated (the bearing measurement unwrapped next to the prediction) …
        k = np.flatnonzero(tr_of >= 0)
        i = tr_of[k]
        # a track whose innovations keep one sign is wrong, not unlucky (an early, confidently wrong
        # waterline holds a filter whose later measurements are less certain): it restarts from this
        # measurement, keeping its number
        nu = (z_m[k] - g[i]) / np.sqrt(H[i] ** 2 * PL[i, 0] + r_m[k])
        self.drift[i] = 0.5 * self.drift[i] + 0.5 * nu
        # with the depression an iterated update: linearised at the prediction, then 3 times again
        # at the updated range (a far-off prediction's slope overshoots), z_pred = g(ℓⱼ) + H(ℓⱼ)·(ℓ_pred − ℓⱼ)
        Hi, zp = H[i], g[i]
        for it in range(4 if depr else 1):
            self.L[i], self.PL[i] = _update(L[i], PL[i], z_m[k], r_m[k], Hi, zp)
            self.L[i, 0] = np.minimum(self.L[i, 0], ell_max)
            if it < 3 and depr:
                lj = self.L[i, 0]
                gj, Hi = depression_rad(np.exp(lj), self.height_m, self.r_eff_m)
                Hi = Hi * np.exp(lj)
                zp = gj + Hi * (L[i, 0] - lj)
        # the information each measurement gave the log-range: H²/r (1/r_ℓ without the depression)
        w_l = Hi ** 2 / r_m[k]
        self.kept[i] += np.stack([w_l, w_l * kept_new[k, 1] / kept_new[k, 0], kept_new[k, 2], kept_new[k, 3]], 1)
        restart = i[np.abs(self.drift[i]) > st.drift_sigma]
        kr = k[np.abs(self.drift[i]) > st.drift_sigma]
        if restart.size:
            self.L[restart], self.PL[restart] = self._start_log_range(ell[kr], r_ell[kr])
            self.drift[restart] = 0.0
            self.kept[restart, :2] = kept_new[kr, :2]
        self.B[i], self.PB[i] = _update(B[i], PB[i], B[i, 0] + wrap180(bb[k] - B[i, 0]), r_b[k])
        self.t[i] = t
        self.updates[i] += 1
        # (a track not paired keeps its last state and time: predicted from there next frame)
        # a new track for each detection left over
        new = np.flatnonzero(tr_of < 0)
        m = new.size
        if m:
            ids = np.arange(self._next_id, self._next_id + m)
            self._next_id += m
            L0, PL0 = self._start_log_range(ell[new], r_ell[new])
            self.ids = np.concatenate([self.ids, ids])
            self.t = np.concatenate([self.t, np.full(m, t)])
            self.updates = np.concatenate([self.updates, np.ones(m, int)])
            self.L = np.concatenate([self.L, L0])
            self.PL = np.concatenate([self.PL, PL0])
            self.B = np.concatenate([self.B, np.stack([bb[new], np.zeros(m)], 1)])
            self.PB = np.concatenate([self.PB, np.stack([r_b[new], np.zeros(m), np.full(m, st.bearing_rate_sigma_dps ** 2)], 1)])
            self.drift = np.concatenate([self.drift, np.zeros(m)])
            self.kept = np.concatenate([self.kept, kept_new[new]])
            tr_of[new] = self.n_tracks - m + np.arange(m)
        out: list[TrackEstimate | None] = [None] * n
        rng = np.exp(self.L[tr_of, 0])
        kp = self.kept[tr_of]
        sig_s = rng * np.hypot(np.sqrt(self.PL[tr_of, 0]), kp[:, 1] / kp[:, 0])
        sig_b = np.hypot(np.sqrt(self.PB[tr_of, 0]), kp[:, 3] / kp[:, 2])
        for k, j in enumerate(idx):
            r = int(tr_of[k])
            out[j] = TrackEstimate(track=int(self.ids[r]), updates=int(self.updates[r]), range_m=float(rng[k]),
                                   range_sigma_m=float(sig_s[k]), range_rate_mps=float(rng[k] * self.L[r, 1]),
                                   rel_bearing_deg=float(wrap180(self.B[r, 0])), bearing_sigma_deg=float(sig_b[k]))
        return out
