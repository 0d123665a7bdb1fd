"""AIS targets seen from the own ship at a given time: range, azimuth, relative bearing, σ.

SYNOPSIS

    own = OwnShipTrack.from_log(log)
    tracks, _ = build_tracks(log.positions)
    statics = latest_statics(log.statics)
    st = own_state_at(own, t)                 # OwnState, or a str saying why not
    for tg in targets_at(st, tracks, statics):
        tg.mmsi, tg.range_m, tg.rel_bearing_deg, tg.range_sigma_m, tg.mode

Range and azimuth are GeographicLib's geodesic inverse (WGS84) from the own ship's GNSS position
to the target's reference point (``hull.py``); relative bearing = azimuth − own heading in
(−180°, 180°], clockwise from the bow. The own-ship antenna is taken as the camera's position: a
camera–antenna offset of a few metres is inside the fitted height/yaw and the σ model.
``geolocate_reports`` is the per-report form (each report at its own fix time, antenna position):
the shape of the thesis's pairing, used by the benchmark and the real-log checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.hull import hull_point
from seaeye_calib.nav.ownship import OwnShipTrack
from seaeye_calib.nav.records import AisPosition, AisStatic
from seaeye_calib.nav.sigma import SigmaModel, bearing_sigma_deg, range_sigma_m
from seaeye_calib.nav.tracks import TargetTrack


@dataclass(slots=True)
class OwnState:
    time_s: float
    lat_deg: float
    lon_deg: float
    heading_deg: float
    heading_source: str   # "heading", "cog", "fixed"
    hdop: float


@dataclass(slots=True)
class Target:
    """One AIS target at one time, seen from the own ship (degrees, metres, knots)."""

    mmsi: int
    time_s: float
    mode: str               # tracks.TargetState.mode
    age_s: float
    lat_deg: float          # reference point (hull.py)
    lon_deg: float
    antenna_lat_deg: float
    antenna_lon_deg: float
    range_m: float
    azimuth_deg: float      # true, [0, 360)
    rel_bearing_deg: float  # (−180, 180], + to starboard
    range_sigma_m: float
    bearing_sigma_deg: float
    sog_kn: float
    heading_deg: float      # the target's heading (NaN if unknown)
    shifted: bool           # reference point moved from the antenna (hull.py)
    length_m: float         # NaN if unknown
    extent_m: float         # hull depth along the line of sight, NaN if unknown


@dataclass(frozen=True)
class TargetOptions:
    reference: str = "waterline"
    max_range_m: float = 60000.0   # targets beyond this (cheap distance) are not considered
    sigma: SigmaModel = field(default_factory=SigmaModel)


def latest_statics(statics: list[AisStatic]) -> dict[int, AisStatic]:
    """Per MMSI the static record to use: the latest with antenna offsets, else the latest with a
    hull length, else the latest; a name from any record (type 24 part A) is kept."""
    best: dict[int, AisStatic] = {}
    names: dict[int, str] = {}

    def rank(s):
        return (2 if s.has_dimensions else (1 if math.isfinite(s.length_m) else 0),
                s.rx_time_s if math.isfinite(s.rx_time_s) else -math.inf)

    for s in statics:
        if s.name:
            names[s.mmsi] = s.name
        if s.mmsi not in best or rank(s) >= rank(best[s.mmsi]):
            best[s.mmsi] = s
    for m, s in best.items():
        if not s.name and m in names:
            s.name = names[m]
    return best


def own_state_at(own: OwnShipTrack, t: float) -> OwnState | str:
    """The own ship at time t, or a short reason ("no own-ship position", "no own-ship heading")."""
    pos = own.position_at(t)
    if pos is None:
        return "no own-ship position"
    hdg, src = own.heading_at(t)
    if src is None:
        return "no own-ship heading"
    return OwnState(t, pos[0], pos[1], hdg, src, own.hdop_at(t))


def targets_at(own: OwnState, tracks: dict[int, TargetTrack], statics: dict[int, AisStatic],
               options: TargetOptions | None = None) -> list[Target]:
    """Every AIS target with a position at ``own.time_s`` within ``options.max_range_m``."""
    options = options or TargetOptions()
    t = own.time_s
    out = []
    for mmsi, track in tracks.items():
        if t < track.t_first - 400.0 or t > track.t_last + 400.0:
            continue
        st = track.at(t)
        if st is None:
            continue
        if geodesy.approx_distance_m(own.lat_deg, own.lon_deg, st.lat_deg, st.lon_deg) > options.max_range_m:
            continue
        s0, _azi1, azi2 = geodesy.inverse(own.lat_deg, own.lon_deg, st.lat_deg, st.lon_deg)
        static = statics.get(mmsi)
        hp = hull_point(st.lat_deg, st.lon_deg, st.heading_deg, static, options.reference, azi2 + 180.0, s0)
        if hp.shifted:
            rng, azi = geodesy.range_azimuth(own.lat_deg, own.lon_deg, hp.lat_deg, hp.lon_deg)
        else:
            rng, azi = s0, geodesy.wrap360(_azi1)
        sigma = range_sigma_m(options.sigma, mode=st.mode, age_s=st.age_s, sog_kn=st.sog_kn,
                              accurate=st.accuracy, own_hdop=own.hdop, shifted=hp.shifted, extent_m=hp.extent_m)
        b_sigma = bearing_sigma_deg(options.sigma, range_m=rng, mode=st.mode, age_s=st.age_s, sog_kn=st.sog_kn,
                                    accurate=st.accuracy, own_hdop=own.hdop, heading_source=own.heading_source,
                                    beam_m=static.beam_m if static is not None else math.nan)
        out.append(Target(mmsi, t, st.mode, st.age_s, hp.lat_deg, hp.lon_deg, st.lat_deg, st.lon_deg, rng, azi,
                          geodesy.relative_bearing_deg(azi, own.heading_deg), sigma, b_sigma, st.sog_kn,
                          st.heading_deg, hp.shifted, hp.length_m, hp.extent_m))
    return out


@dataclass(slots=True)
class Geolocated:
    mmsi: int
    time_s: float
    range_m: float
    azimuth_deg: float
    rel_bearing_deg: float   # NaN without an own-ship heading
    own_lat_deg: float
    own_lon_deg: float


def geolocate_reports(positions: list[AisPosition], own: OwnShipTrack) -> list[Geolocated]:
    """Range, azimuth and relative bearing of every timed report's antenna position at its fix time
    (own ship interpolated to that time); reports without an own-ship position are left out."""
    out = []
    append = out.append
    inverse = geodesy.WGS84.Inverse
    mask = geodesy._INV_MASK
    position_at, heading_at = own.position_at, own.heading_at
    wrap360, wrap180 = geodesy.wrap360, geodesy.wrap180
    for p in positions:
        t = p.time_s
        if t != t:  # NaN
            continue
        pos = position_at(t)
        if pos is None:
            continue
        g = inverse(pos[0], pos[1], p.lat_deg, p.lon_deg, mask)
        azi = wrap360(g["azi1"])
        hdg, src = heading_at(t)
        append(Geolocated(p.mmsi, t, g["s12"], azi, wrap180(azi - hdg) if src is not None else math.nan,
                          pos[0], pos[1]))
    return out
