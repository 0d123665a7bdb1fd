"""Own ship: position and heading at any time, from GGA/RMC/GLL/VDO fixes and HDT/THS/VDO headings.

SYNOPSIS

    own = OwnShipTrack.from_log(log)
    own.position_at(t)   # (lat_deg, lon_deg) or None
    own.heading_at(t)    # (heading_deg, source) with source "heading", "cog", "fixed"; or (NaN, None)

Position: fixes at the same time from several sentences (GGA, RMC and GLL of one GPS epoch) are
one fix; preference GGA > RMC > GLL. The own ship's AIS (!AIVDO) is used only when the log has no
GPS sentence (and its heading only when there is no HDT/THS). Between two fixes at most ``max_fix_gap_s`` apart the
position is interpolated along the geodesic; up to ``max_extrap_s`` beyond the first/last fix it is
extrapolated along the course over ground at the speed over ground (RMC/VTG), or held when no
course is known and the ship is slower than 0.5 kn. Otherwise None.

Heading: true heading (HDT, THS, or VDO) interpolated as an angle (across 359° → 0°) between two
readings at most ``max_heading_gap_s`` apart, or the nearest reading within ``max_heading_gap_s / 2``.
Without one, the course over ground (RMC/VTG, within ``max_heading_gap_s``) stands in when the
ship makes at least ``cog_min_sog_kn`` (source "cog": a ship's course differs from its heading by
leeway and current, so such frames are flagged). ``fixed_heading_deg`` overrides all (a shore or
moored camera whose bow direction is known), as ``fixed_position_deg`` overrides the position.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.records import NavLog
from seaeye_calib.nav.tracks import KN

_PREFERENCE = {"GGA": 0, "RMC": 1, "GLL": 2, "VDO": 3}


@dataclass(frozen=True)
class OwnShipOptions:
    max_fix_gap_s: float = 10.0
    max_extrap_s: float = 5.0
    max_heading_gap_s: float = 5.0
    cog_min_sog_kn: float = 3.0
    fixed_heading_deg: float | None = None
    fixed_position_deg: tuple | None = None   # (lat, lon) of a camera that does not move (shore, moored)


class OwnShipTrack:
    def __init__(self, fixes, headings, courses, options: OwnShipOptions | None = None):
        """``fixes``: (t, lat, lon, hdop); ``headings``: (t, heading_deg); ``courses``: (t, cog, sog);
        any order."""
        self.options = options or OwnShipOptions()
        fixes = sorted(f for f in fixes if math.isfinite(f[0]))
        self.fix_t = [f[0] for f in fixes]
        self.fix_lat = [f[1] for f in fixes]
        self.fix_lon = [f[2] for f in fixes]
        self.fix_hdop = [f[3] for f in fixes]
        self._exact = {f[0]: (f[1], f[2]) for f in fixes}   # AIS fix times are whole seconds, like GPS epochs
        hd = sorted(h for h in headings if math.isfinite(h[0]) and math.isfinite(h[1]))
        self.hdg_t = [h[0] for h in hd]
        self.hdg = [h[1] for h in hd]
        cs = sorted(c for c in courses if math.isfinite(c[0]))
        self.crs_t = [c[0] for c in cs]
        self.cog = [c[1] for c in cs]
        self.sog = [c[2] for c in cs]
        self._segments: dict[int, geodesy.Segment] = {}

    @classmethod
    def from_log(cls, log: NavLog, options: OwnShipOptions | None = None) -> "OwnShipTrack":
        # the own ship's AIS (!AIVDO) stands in only when there is no GPS sentence at all
        gps = any(f.kind != "VDO" for f in log.own_fixes)
        gyro = any(h.kind != "VDO" for h in log.own_headings)
        best: dict[float, tuple] = {}
        for f in log.own_fixes:
            if not math.isfinite(f.time_s) or (gps and f.kind == "VDO"):
                continue
            key = round(f.time_s, 3)
            rank = _PREFERENCE.get(f.kind, 9)
            if key not in best or rank < best[key][0]:
                best[key] = (rank, (f.time_s, f.lat_deg, f.lon_deg, f.hdop))
        fixes = [v[1] for v in best.values()]
        headings = [(h.time_s, h.heading_deg) for h in log.own_headings if not (gyro and h.kind == "VDO")]
        courses = [(c.time_s, c.cog_deg, c.sog_kn) for c in log.own_courses]
        return cls(fixes, headings, courses, options)

    def __len__(self) -> int:
        return len(self.fix_t)

    @property
    def time_span(self) -> tuple[float, float] | None:
        return (self.fix_t[0], self.fix_t[-1]) if self.fix_t else None

    # ------------------------------------------------------------------------------- position
    def position_at(self, t: float) -> tuple[float, float] | None:
        """Own-ship (lat_deg, lon_deg) at UNIX time ``t``, or None."""
        if self.options.fixed_position_deg is not None:
            return self.options.fixed_position_deg
        exact = self._exact.get(t)
        if exact is not None:
            return exact
        ft = self.fix_t
        n = len(ft)
        if n == 0:
            return None
        i = bisect.bisect_right(ft, t)
        if i > 0 and ft[i - 1] == t:
            return self.fix_lat[i - 1], self.fix_lon[i - 1]
        o = self.options
        if 0 < i < n and ft[i] - ft[i - 1] <= o.max_fix_gap_s:
            seg = self._segments.get(i - 1)
            if seg is None:
                seg = self._segments[i - 1] = geodesy.Segment(self.fix_lat[i - 1], self.fix_lon[i - 1],
                                                              self.fix_lat[i], self.fix_lon[i])
            return seg.point((t - ft[i - 1]) / (ft[i] - ft[i - 1]))
        j = i - 1 if i == n or (i > 0 and t - ft[i - 1] <= ft[i] - t) else i
        dt = t - ft[j]
        if abs(dt) > o.max_extrap_s:
            return None
        cog, sog = self._course_near(ft[j])
        if math.isnan(sog) or (sog >= 0.5 and math.isnan(cog)):
            return None
        if sog < 0.5:
            return self.fix_lat[j], self.fix_lon[j]
        return geodesy.direct(self.fix_lat[j], self.fix_lon[j], cog, sog * KN * dt)

    def hdop_at(self, t: float) -> float:
        """HDOP of the nearest fix (NaN when unknown)."""
        if not self.fix_t:
            return math.nan
        i = min(bisect.bisect_left(self.fix_t, t), len(self.fix_t) - 1)
        if i > 0 and abs(self.fix_t[i - 1] - t) < abs(self.fix_t[i] - t):
            i -= 1
        return self.fix_hdop[i]

    def _course_near(self, t: float) -> tuple[float, float]:
        ct = self.crs_t
        if not ct:
            return math.nan, math.nan
        i = bisect.bisect_left(ct, t)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(ct) and abs(ct[j] - t) <= self.options.max_heading_gap_s:
                if best is None or abs(ct[j] - t) < abs(ct[best] - t):
                    best = j
        if best is None:
            return math.nan, math.nan
        return self.cog[best], self.sog[best]

    # -------------------------------------------------------------------------------- heading
    def heading_at(self, t: float) -> tuple[float, str | None]:
        """(true heading in degrees [0, 360), source) at ``t``; (NaN, None) when unknown."""
        o = self.options
        if o.fixed_heading_deg is not None:
            return geodesy.wrap360(o.fixed_heading_deg), "fixed"
        ht = self.hdg_t
        n = len(ht)
        if n:
            i = bisect.bisect_right(ht, t)
            if i > 0 and ht[i - 1] == t:
                return self.hdg[i - 1], "heading"
            if 0 < i < n and ht[i] - ht[i - 1] <= o.max_heading_gap_s:
                w = (t - ht[i - 1]) / (ht[i] - ht[i - 1])
                a, b = self.hdg[i - 1], self.hdg[i]
                return geodesy.wrap360(a + w * geodesy.wrap180(b - a)), "heading"
            for j in (i - 1, i):
                if 0 <= j < n and abs(ht[j] - t) <= 0.5 * o.max_heading_gap_s:
                    return self.hdg[j], "heading"
        cog, sog = self._course_near(t)
        if not math.isnan(cog) and sog >= o.cog_min_sog_kn:
            return cog, "cog"
        return math.nan, None
