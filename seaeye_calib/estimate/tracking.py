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

The measurement σ is the detection's per-frame part — waterline pixel and this frame's attitude
(``range_points``' ``range_sigma_frame_m``): the calibration's part is the same in every frame,
filtering does not shrink it, and it is added back to the track's σ.

Association. Every track is predicted to the frame's time; a detection and a track may pair when
the normalised innovation d² = Δℓ² / (P_ℓ + R_ℓ) + Δb² / (P_b + R_b) is at most ``gate²``; among
the allowed pairs the assignment minimises Σ d² (``scipy.optimize.linear_sum_assignment``).
Detections left over start tracks; a track not updated for ``max_coast_s`` is dropped.
Detections without a finite range (at or above the horizon) are not tracked.

Times are seconds (the frames' UTC times; the frame count when a frame has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True)
class TrackerSettings:
    """gate: association gate in σ of the innovation (2 degrees of freedom: 4 ≈ 99.97 %).
    accel_mps2: 1-σ of a target's range acceleration (m/s²; relative motion of two ships).
    bearing_accel_dps2: 1-σ of its relative-bearing acceleration (deg/s²).
    rate_sigma_mps, bearing_rate_sigma_dps: 1-σ of a new track's range rate (m/s) and bearing rate.
    max_coast_s: a track not seen for this long is dropped.
    confirm_updates: a track is "tracking" (TTM status T) from this many updates, "acquiring" before."""

    gate: float = 4.0
    accel_mps2: float = 0.3
    bearing_accel_dps2: float = 0.05
    rate_sigma_mps: float = 15.0
    bearing_rate_sigma_dps: float = 1.0
    max_coast_s: float = 10.0
    confirm_updates: int = 3


@dataclass
class _Filter:
    """One constant-velocity Kalman filter: state x = (value, rate), covariance P (2×2)."""

    x: np.ndarray
    P: np.ndarray

    def predicted(self, dt: float, q: float) -> "_Filter":
        """The state dt seconds later, white acceleration of spectral density q (units²/s³)."""
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        return _Filter(F @ self.x, F @ self.P @ F.T + Q)

    def updated(self, z: float, r: float) -> "_Filter":
        """After a measurement z of the value with variance r."""
        s = self.P[0, 0] + r
        k = self.P[:, 0] / s
        x = self.x + k * (z - self.x[0])
        P = self.P - np.outer(k, self.P[0])
        return _Filter(x, 0.5 * (P + P.T))


@dataclass
class Track:
    id: int
    t: float                 # time of the state (s)
    t_seen: float            # last update (s)
    log_range: _Filter
    bearing: _Filter
    updates: int = 1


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
    """The tracks of one camera's frames, in time order. ``update`` once per frame."""

    settings: TrackerSettings = field(default_factory=TrackerSettings)
    tracks: list[Track] = field(default_factory=list)
    _next_id: int = 1

    def _q(self, range_m: float) -> tuple[float, float]:
        """Process noise densities of log-range and bearing for a target at ``range_m``."""
        st = self.settings
        return (st.accel_mps2 / max(range_m, 1.0)) ** 2, st.bearing_accel_dps2 ** 2

    def update(self, t: float, range_m, sigma_frame_m, bearing_deg, bearing_sigma_frame_deg,
               sigma_cal_m=None, bearing_sigma_cal_deg=None) -> list[TrackEstimate | None]:
        """Associate and filter one frame's detections (arrays (N,)); one ``TrackEstimate`` per
        detection in their order (None for one without a finite range or σ).

        ``sigma_frame_m`` / ``bearing_sigma_frame_deg``: the per-frame 1-σ (waterline, attitude);
        ``sigma_cal_m`` / ``bearing_sigma_cal_deg``: the calibration's (added to the track's σ)."""
        st = self.settings
        s = np.asarray(range_m, float)
        n = s.size
        ss, b, sb = (np.broadcast_to(np.asarray(a, float), (n,)) for a in
                     (sigma_frame_m, bearing_deg, bearing_sigma_frame_deg))
        sc = np.zeros(n) if sigma_cal_m is None else np.broadcast_to(np.asarray(sigma_cal_m, float), (n,))
        bc = np.zeros(n) if bearing_sigma_cal_deg is None else np.broadcast_to(
            np.asarray(bearing_sigma_cal_deg, float), (n,))
        ok = np.isfinite(s) & (s > 0) & np.isfinite(ss) & (ss > 0) & np.isfinite(b) & np.isfinite(sb) & (sb > 0)
        self.tracks = [tr for tr in self.tracks if t - tr.t_seen <= st.max_coast_s]
        idx = np.flatnonzero(ok)
        ell, r_ell = np.log(s[idx]), (ss[idx] / s[idx]) ** 2
        bb, r_b = b[idx], sb[idx] ** 2
        pred = []
        for tr in self.tracks:
            dt = max(t - tr.t, 0.0)
            q_ell, q_b = self._q(math.exp(tr.log_range.x[0]))
            pred.append((tr.log_range.predicted(dt, q_ell), tr.bearing.predicted(dt, q_b)))
        assigned: dict[int, int] = {}
        if pred and idx.size:
            d2 = np.empty((len(pred), idx.size))
            for i, (fl, fb) in enumerate(pred):
                db = (bb - fb.x[0] + 180.0) % 360.0 - 180.0
                d2[i] = (ell - fl.x[0]) ** 2 / (fl.P[0, 0] + r_ell) + db ** 2 / (fb.P[0, 0] + r_b)
            allowed = d2 <= st.gate ** 2
            rows, cols = linear_sum_assignment(np.where(allowed, d2, 1e12))
            assigned = {int(c): int(r) for r, c in zip(rows, cols) if allowed[r, c]}
        out: list[TrackEstimate | None] = [None] * n
        for k, j in enumerate(idx):
            if k in assigned:
                tr = self.tracks[assigned[k]]
                fl, fb = pred[assigned[k]]
                # the bearing measurement unwrapped next to the prediction
                z_b = fb.x[0] + (bb[k] - fb.x[0] + 180.0) % 360.0 - 180.0
                tr.log_range, tr.bearing = fl.updated(ell[k], r_ell[k]), fb.updated(z_b, r_b[k])
                tr.t = tr.t_seen = t
                tr.updates += 1
            else:
                q0 = st.rate_sigma_mps / s[j]
                tr = Track(self._next_id, t, t, _Filter(np.array([ell[k], 0.0]), np.diag([r_ell[k], q0 ** 2])),
                           _Filter(np.array([bb[k], 0.0]), np.diag([r_b[k], st.bearing_rate_sigma_dps ** 2])))
                self._next_id += 1
                self.tracks.append(tr)
            rng = math.exp(tr.log_range.x[0])
            out[j] = TrackEstimate(
                track=tr.id, updates=tr.updates, range_m=rng,
                range_sigma_m=math.hypot(rng * math.sqrt(tr.log_range.P[0, 0]), sc[j]),
                range_rate_mps=rng * float(tr.log_range.x[1]),
                rel_bearing_deg=float((tr.bearing.x[0] + 180.0) % 360.0 - 180.0),
                bearing_sigma_deg=math.hypot(math.sqrt(tr.bearing.P[0, 0]), bc[j]))
        return out
