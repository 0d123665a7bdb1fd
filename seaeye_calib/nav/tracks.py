"""One track per MMSI from AIS position reports; a target's position at any time.

SYNOPSIS

    tracks, stats = build_tracks(log.positions)
    st = tracks[244660274].at(1586295600.0)
    st.lat_deg, st.lon_deg, st.mode, st.age_s        # 52.85…, 5.71…, 'interpolated', 2.0

Building (``build_tracks``): reports without a time are skipped; the rest are sorted by fix time
per MMSI (they arrive out of order across receivers); a report repeated by several receivers (same
fix time, within 1 m) is kept once; two different positions at the same fix time are a *conflict*
(the first is kept). A single report that jumps away from both neighbours faster than
``max_speed_kn`` while the neighbours agree with each other is an *outlier* and dropped. The gate
uses a cheap distance (``geodesy.approx_distance_m``); reported positions never do.

Position at time t (``TargetTrack.at``), ``mode`` says how it was obtained:

* ``report`` — t is a report's fix time;
* ``interpolated`` — between two reports at most ``max_interp_gap_s`` apart: along the geodesic
  from one to the other, at the fraction (t − t0)/(t1 − t0) of its length;
* ``held`` — the nearest report (at most ``max_hold_s`` away) is of a vessel at anchor / moored or
  slower than 0.5 kn: its position holds (such vessels report every 3 minutes);
* ``extrapolated`` — at most ``max_extrap_s`` after the last (or before the first) usable report:
  along its COG (or heading) at its SOG, by the geodesic direct problem;
* otherwise None.

``age_s`` is the time from t to the nearest report used (0 for ``report``).
Heading at t: true heading interpolated as an angle (across 359° → 0°) when both reports have one,
else the available one, else COG when moving (≥ 1 kn); NaN otherwise.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.records import AisPosition

KN = 1852.0 / 3600.0  # m/s per knot


@dataclass(frozen=True)
class TrackOptions:
    max_interp_gap_s: float = 360.0   # two missed 3-minute reports of a slow vessel
    max_extrap_s: float = 30.0
    max_hold_s: float = 400.0
    stationary_sog_kn: float = 0.5
    max_speed_kn: float = 60.0        # outlier gate


@dataclass(slots=True)
class TargetState:
    """A target at one time (positions in degrees, speed in knots, angles in degrees true)."""

    mmsi: int
    time_s: float
    lat_deg: float
    lon_deg: float
    mode: str            # "report", "interpolated", "held", "extrapolated"
    age_s: float
    sog_kn: float
    cog_deg: float
    heading_deg: float   # true heading if known, else COG when moving, else NaN
    accuracy: bool

    @property
    def extrapolated(self) -> bool:
        return self.mode == "extrapolated"


@dataclass
class TrackStats:
    reports: int = 0
    untimed: int = 0
    duplicates: int = 0
    conflicts: int = 0
    outliers: int = 0
    tracks: int = 0


def _circular_mix(a_deg: float, b_deg: float, w: float) -> float:
    """Angle (degrees, [0, 360)) a fraction w of the way from a to b along the shorter arc."""
    return geodesy.wrap360(a_deg + w * geodesy.wrap180(b_deg - a_deg))


class TargetTrack:
    """Reports of one MMSI, sorted by fix time. Build with ``build_tracks``."""

    def __init__(self, mmsi: int, reports: list[AisPosition], options: TrackOptions):
        self.mmsi = mmsi
        self.reports = reports
        self.times = [r.time_s for r in reports]
        self.options = options
        self._segments: dict[int, geodesy.Segment] = {}

    def __len__(self) -> int:
        return len(self.reports)

    @property
    def t_first(self) -> float:
        return self.times[0]

    @property
    def t_last(self) -> float:
        return self.times[-1]

    def _segment(self, i: int) -> geodesy.Segment:
        seg = self._segments.get(i)
        if seg is None:
            a, b = self.reports[i], self.reports[i + 1]
            seg = self._segments[i] = geodesy.Segment(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        return seg

    def at(self, t: float) -> TargetState | None:
        """The target at time ``t`` (UNIX s), or None (see the module docstring)."""
        o = self.options
        times = self.times
        i = bisect.bisect_right(times, t)   # reports[i-1].time <= t < reports[i].time
        if i > 0 and times[i - 1] == t:
            r = self.reports[i - 1]
            return self._state(r, t, r.lat_deg, r.lon_deg, "report", 0.0, r.sog_kn, r.cog_deg, _heading(r))
        if 0 < i < len(times) and times[i] - times[i - 1] <= o.max_interp_gap_s:
            a, b = self.reports[i - 1], self.reports[i]
            w = (t - a.time_s) / (b.time_s - a.time_s)
            lat, lon = self._segment(i - 1).point(w)
            hdg = _mix(_heading(a), _heading(b), w, _circular_mix)
            sog = _mix(a.sog_kn, b.sog_kn, w, lambda x, y, w: x + w * (y - x))
            cog = _mix(a.cog_deg, b.cog_deg, w, _circular_mix)
            age = min(t - a.time_s, b.time_s - t)
            return TargetState(self.mmsi, t, lat, lon, "interpolated", age, sog, cog, hdg,
                               a.accuracy and b.accuracy)
        # outside the reports, or in a gap too long to interpolate: the nearest report
        cands = []
        if i > 0:
            cands.append(self.reports[i - 1])
        if i < len(times):
            cands.append(self.reports[i])
        r = min(cands, key=lambda r: abs(t - r.time_s))
        dt = t - r.time_s
        age = abs(dt)
        if r.stationary:
            if age <= o.max_hold_s:
                return self._state(r, t, r.lat_deg, r.lon_deg, "held", age, r.sog_kn, r.cog_deg, _heading(r))
            return None
        if age > o.max_extrap_s:
            return None
        course = r.cog_deg if not math.isnan(r.cog_deg) else r.heading_deg
        if math.isnan(course) or math.isnan(r.sog_kn):
            return None
        lat, lon = geodesy.direct(r.lat_deg, r.lon_deg, course, r.sog_kn * KN * dt)
        return self._state(r, t, lat, lon, "extrapolated", age, r.sog_kn, r.cog_deg, _heading(r))

    def _state(self, r, t, lat, lon, mode, age, sog, cog, hdg):
        return TargetState(self.mmsi, t, lat, lon, mode, age, sog, cog, hdg, r.accuracy)


def _mix(x: float, y: float, w: float, blend) -> float:
    """Blend two values that may be NaN: both known → blend; one known → that one."""
    if math.isnan(x):
        return y
    if math.isnan(y):
        return x
    return blend(x, y, w)


def _heading(r: AisPosition) -> float:
    if not math.isnan(r.heading_deg):
        return r.heading_deg
    if r.sog_kn >= 1.0 and not math.isnan(r.cog_deg):
        return r.cog_deg
    return math.nan


def build_tracks(positions: list[AisPosition], options: TrackOptions | None = None
                 ) -> tuple[dict[int, TargetTrack], TrackStats]:
    """Tracks by MMSI (see the module docstring) and counts of what was set aside."""
    options = options or TrackOptions()
    stats = TrackStats(reports=len(positions))
    by_mmsi: dict[int, list[AisPosition]] = {}
    for p in positions:
        if math.isnan(p.time_s):
            stats.untimed += 1
            continue
        by_mmsi.setdefault(p.mmsi, []).append(p)
    tracks = {}
    for mmsi, reps in by_mmsi.items():
        reps.sort(key=lambda r: (r.time_s, r.rx_time_s if not math.isnan(r.rx_time_s) else 0.0))
        kept = _dedupe(reps, stats)
        kept = _drop_outliers(kept, options, stats)
        tracks[mmsi] = TargetTrack(mmsi, kept, options)
    stats.tracks = len(tracks)
    return tracks, stats


def _dedupe(reps, stats):
    kept = [reps[0]]
    for r in reps[1:]:
        last = kept[-1]
        if r.time_s == last.time_s:
            if geodesy.approx_distance_m(r.lat_deg, r.lon_deg, last.lat_deg, last.lon_deg) <= 1.0:
                stats.duplicates += 1
            else:
                stats.conflicts += 1
            continue
        kept.append(r)
    return kept


def _drop_outliers(reps, options, stats):
    if len(reps) < 3:
        return reps
    lat = np.array([r.lat_deg for r in reps])
    lon = np.array([r.lon_deg for r in reps])
    t = np.array([r.time_s for r in reps])
    vmax = options.max_speed_kn * KN

    def speed(i, j):
        d = np.hypot(np.radians((lon[j] - lon[i] + 180.0) % 360.0 - 180.0) * np.cos(np.radians(0.5 * (lat[i] + lat[j]))),
                     np.radians(lat[j] - lat[i])) * 6371000.0
        return d / np.maximum(t[j] - t[i], 1e-3)

    idx = np.arange(1, len(reps) - 1)
    bad = (speed(idx - 1, idx) > vmax) & (speed(idx, idx + 1) > vmax) & (speed(idx - 1, idx + 1) <= vmax)
    if not bad.any():
        return reps
    drop = set((idx[bad]).tolist())
    stats.outliers += len(drop)
    return [r for k, r in enumerate(reps) if k not in drop]

