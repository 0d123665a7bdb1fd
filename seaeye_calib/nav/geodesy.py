"""Geodesics on the WGS84 ellipsoid, by GeographicLib (Karney 2013), with the toolkit's conventions.

All angles in degrees (latitude north +, longitude east +, azimuths clockwise from true north),
distances in metres along the ellipsoid surface. GeographicLib's Python implementation is accurate
to ~15 nm and 1e-12° on WGS84; these wrappers add no arithmetic of their own except angle wrapping.

SYNOPSIS

    s_m, azi_deg = range_azimuth(52.8423, 5.7058, 52.9, 5.8)        # own ship → target
    b_deg = relative_bearing_deg(azi_deg, heading_deg=30.0)          # (−180, 180], + to starboard
    lat, lon = direct(52.8423, 5.7058, azi_deg, 1000.0)              # 1 km along that azimuth
    seg = Segment(lat1, lon1, lat2, lon2); seg.point(0.25)           # a quarter of the way along
"""

from __future__ import annotations

import math

import numpy as np

from geographiclib.geodesic import Geodesic

WGS84 = Geodesic.WGS84
_INV_MASK = Geodesic.DISTANCE | Geodesic.AZIMUTH
_POS_MASK = Geodesic.LATITUDE | Geodesic.LONGITUDE | Geodesic.LONG_UNROLL


def wrap180(deg):
    """Angle(s) in degrees wrapped into (−180, 180] (NaN stays NaN): a float for a number, an
    array for an array. The project's one wrap (bearings, headings, bearing errors)."""
    if isinstance(deg, (float, int)):   # (the NMEA readers call it per sentence: no numpy there)
        x = math.fmod(deg, 360.0)
        if x > 180.0:
            x -= 360.0
        elif x <= -180.0:
            x += 360.0
        return x
    return 180.0 - np.mod(180.0 - np.asarray(deg, float), 360.0)


def wrap360(deg: float) -> float:
    """Angle in [0, 360)."""
    x = math.fmod(deg, 360.0)
    if x < 0.0:
        x += 360.0
    return 0.0 if x >= 360.0 else x


def inverse(lat1: float, lon1: float, lat2: float, lon2: float) -> tuple[float, float, float]:
    """Geodesic inverse problem: ``(s12_m, azi1_deg, azi2_deg)`` from point 1 to point 2.

    ``azi1`` is the azimuth of the geodesic at point 1, ``azi2`` its forward azimuth at point 2, both
    in (−180, 180] as GeographicLib returns them.
    """
    g = WGS84.Inverse(lat1, lon1, lat2, lon2, _INV_MASK)
    return g["s12"], g["azi1"], g["azi2"]


def range_azimuth(lat1: float, lon1: float, lat2: float, lon2: float) -> tuple[float, float]:
    """Distance (m) and true azimuth in [0, 360) of point 2 seen from point 1."""
    g = WGS84.Inverse(lat1, lon1, lat2, lon2, _INV_MASK)
    return g["s12"], wrap360(g["azi1"])


def relative_bearing_deg(azimuth_deg: float, heading_deg: float) -> float:
    """Relative bearing = azimuth − heading, in (−180, 180], clockwise (+ to starboard) from the bow."""
    return wrap180(azimuth_deg - heading_deg)


def direct(lat1: float, lon1: float, azi1_deg: float, s12_m: float) -> tuple[float, float]:
    """Geodesic direct problem: the point ``s12_m`` metres from point 1 along azimuth ``azi1_deg``.

    Longitude is returned in (−180, 180].
    """
    g = WGS84.Direct(lat1, lon1, azi1_deg, s12_m, Geodesic.LATITUDE | Geodesic.LONGITUDE)
    return g["lat2"], g["lon2"]


def offset(lat: float, lon: float, heading_deg: float, forward_m: float, starboard_m: float) -> tuple[float, float]:
    """The point ``forward_m`` ahead and ``starboard_m`` to starboard of (lat, lon) for a vessel
    heading ``heading_deg`` (a geodesic of length hypot(forward, starboard) at azimuth
    heading + atan2(starboard, forward))."""
    d = math.hypot(forward_m, starboard_m)
    if d == 0.0:
        return lat, lon
    return direct(lat, lon, heading_deg + math.degrees(math.atan2(starboard_m, forward_m)), d)


class Segment:
    """The geodesic between two points, for repeated interpolation along it."""

    __slots__ = ("lat1", "lon1", "lat2", "lon2", "_line", "length_m")

    def __init__(self, lat1: float, lon1: float, lat2: float, lon2: float):
        self.lat1, self.lon1, self.lat2, self.lon2 = lat1, lon1, lat2, lon2
        self._line = WGS84.InverseLine(lat1, lon1, lat2, lon2, Geodesic.STANDARD | Geodesic.DISTANCE_IN)
        self.length_m = self._line.s13

    def point(self, fraction: float) -> tuple[float, float]:
        """(lat, lon) at ``fraction`` of the length from point 1 (0 → point 1, 1 → point 2; values
        outside [0, 1] extend the geodesic)."""
        if fraction == 0.0:
            return self.lat1, self.lon1
        if fraction == 1.0:
            return self.lat2, self.lon2
        g = self._line.Position(fraction * self.length_m, _POS_MASK)
        return g["lat2"], _wrap_lon(g["lon2"])

    def azimuth_at(self, fraction: float) -> float:
        """Forward azimuth of the geodesic (degrees, (−180, 180]) at ``fraction`` of its length."""
        g = self._line.Position(fraction * self.length_m, Geodesic.AZIMUTH)
        return g["azi2"]


def interpolate(lat1: float, lon1: float, lat2: float, lon2: float, fraction: float) -> tuple[float, float]:
    """(lat, lon) at ``fraction`` of the geodesic from point 1 to point 2."""
    return Segment(lat1, lon1, lat2, lon2).point(fraction)


def _wrap_lon(lon: float) -> float:
    return wrap180(lon)


def approx_distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """A cheap distance for plausibility gates only (equirectangular on a 6 371 km sphere; within
    ~0.5% below 100 km away from the poles). Never used for a range that is reported."""
    phi = math.radians(0.5 * (lat1 + lat2))
    dx = math.radians(wrap180(lon2 - lon1)) * math.cos(phi)
    dy = math.radians(lat2 - lat1)
    return 6371000.0 * math.hypot(dx, dy)
