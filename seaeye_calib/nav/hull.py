"""From the AIS antenna to the hull point the camera sees (AIS type 5/19/24 dimensions).

An AIS position is that of the vessel's GNSS antenna. Static data give the antenna's distances to
bow (A), stern (B), port (C) and starboard (D), so the hull is the rectangle, in the vessel's frame
(x forward along its true heading, y to starboard, origin at the antenna),

    x ∈ [−B, A],   y ∈ [−C, D].

Reference points (``reference``):

* ``"waterline"`` (default) — where the line of sight from the own ship to the hull centre enters
  the hull: the near-side waterline point below the middle of the vessel's detection box. Its
  bearing is the centre's bearing; its range is the centre's less the hull's half-depth along that
  line. The waterline is modelled as the rectangle with an elliptic bow (``waterline_exit_m``);
* ``"centre"`` — the centre of the rectangle, ((A − B)/2, (D − C)/2);
* ``"antenna"`` — no shift.

The shift needs the vessel's heading (true heading, else COG when moving) and A+B > 0, C+D > 0;
without them the antenna position is used and ``shifted`` is False. The offset is applied as a
geodesic from the antenna (``geodesy.offset``). ``extent_m`` is the depth of the hull along the line
of sight, L·|cos α| + W·|sin α| for aspect angle α (NaN when unknown); the range σ uses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.records import AisStatic

REFERENCES = ("waterline", "centre", "antenna")


@dataclass(slots=True)
class HullPoint:
    lat_deg: float
    lon_deg: float
    shifted: bool
    extent_m: float
    length_m: float


#: Length fraction of the elliptic bow of the waterline model (merchant ships: 0.2–0.3; small craft more).
BOW_FRACTION = 0.25


def waterline_exit_m(half_length_m: float, half_beam_m: float, ux: float, uy: float) -> float:
    """Distance from the hull centre along the unit direction (ux forward, uy to starboard) to the
    waterline: a rectangle aft of the bow, an elliptic bow over ``BOW_FRACTION`` of the length
    (semi-axes: the bow's length, the half beam), meeting the parallel sides tangentially."""
    hl, hb = half_length_m, half_beam_m
    t = min(hl / abs(ux) if ux else math.inf, hb / abs(uy) if uy else math.inf)
    lb = BOW_FRACTION * 2.0 * hl
    xb = hl - lb
    if t * ux <= xb or lb <= 0.0 or hb <= 0.0:
        return t
    # ((t ux − xb)/lb)² + (t uy / hb)² = 1, the larger root
    A = (ux / lb) ** 2 + (uy / hb) ** 2
    B = -2.0 * xb * ux / lb ** 2
    C = (xb / lb) ** 2 - 1.0
    return (-B + math.sqrt(max(B * B - 4.0 * A * C, 0.0))) / (2.0 * A)


def hull_point(lat_deg: float, lon_deg: float, heading_deg: float, static: AisStatic | None,
               reference: str, azimuth_to_own_deg: float, range_to_own_m: float) -> HullPoint:
    """The reference point of a vessel whose antenna is at (lat, lon).

    ``azimuth_to_own_deg`` / ``range_to_own_m``: azimuth and distance from the antenna to the own
    ship (the back azimuth of the own → antenna geodesic, ``azi2 + 180``).
    """
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
    length = static.length_m if static is not None else math.nan
    beam = static.beam_m if static is not None else math.nan
    have_heading = math.isfinite(heading_deg)
    extent = math.nan
    if have_heading and math.isfinite(length):
        aspect = math.radians(azimuth_to_own_deg - heading_deg)
        w = beam if math.isfinite(beam) else length / 6.0
        extent = length * abs(math.cos(aspect)) + w * abs(math.sin(aspect))
    if reference == "antenna" or static is None or not static.has_dimensions or not have_heading:
        return HullPoint(lat_deg, lon_deg, False, extent, length)
    a, b, c, d = static.to_bow_m, static.to_stern_m, static.to_port_m, static.to_starboard_m
    x, y = 0.5 * (a - b), 0.5 * (d - c)   # the centre, from the antenna
    if reference == "waterline":
        rel = math.radians(azimuth_to_own_deg - heading_deg)
        dx, dy = range_to_own_m * math.cos(rel) - x, range_to_own_m * math.sin(rel) - y   # centre → own
        dist = math.hypot(dx, dy)
        if dist > 0.0:
            t = waterline_exit_m(0.5 * (a + b), 0.5 * (c + d), dx / dist, dy / dist)
            if t < dist:   # (the own ship inside the hull: keep the centre)
                x, y = x + dx / dist * t, y + dy / dist * t
    lat, lon = geodesy.offset(lat_deg, lon_deg, heading_deg, x, y)
    return HullPoint(lat, lon, True, extent, length)
