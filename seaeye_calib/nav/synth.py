"""Synthetic navigation logs with known truth, for tests and benchmarks of the nav layer.

A ``Scene`` is an own ship and vessels, each moving along a geodesic at constant speed (or at rest);
``Scene.vessel_at`` / ``Scene.own_at`` give the true position (and course) at any time.
``synth_nmea_lines`` writes what a ship's logger would record of it: AIS class A position reports
(types 1/3) at the ITU-R M.1371 rates (10 s below 14 kn, 6 s below 23 kn, 2 s above, 3 min at
anchor), class B (type 18) every 30 s, static data (type 5; type 24 A+B) every 6 minutes, and own
ship GGA, RMC, VTG and HDT at 1 Hz. Every line carries a receive time — a TAG block ``c:`` (default)
or an ISO prefix — that lags the fix by a random 0.2–1.5 s; AIS positions are quantised by the
encoding (1/600000°, 0.1 kn, 0.1°), exactly as real reports are. AIS encoding is pyais's.

This is a test fixture generator, not the simulator of commissioning datasets (``seaeye_calib.sim``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from geographiclib.geodesic import Geodesic
from pyais.encode import encode_dict

from seaeye_calib.nav.framing import nmea_checksum
from seaeye_calib.nav.timeutil import format_iso_utc

KN = 1852.0 / 3600.0
_WGS84 = Geodesic.WGS84
_MASK = Geodesic.LATITUDE | Geodesic.LONGITUDE | Geodesic.AZIMUTH | Geodesic.LONG_UNROLL


@dataclass
class Mover:
    """Something moving along a geodesic from (lat0, lon0) at time t0 with initial azimuth cog0."""

    lat0: float
    lon0: float
    cog0_deg: float
    sog_kn: float
    t0: float

    def __post_init__(self):
        self._line = _WGS84.Line(self.lat0, self.lon0, self.cog0_deg)

    def at(self, t: float) -> tuple[float, float, float]:
        """(lat, lon, course over ground) at time t."""
        g = self._line.Position(self.sog_kn * KN * (t - self.t0), _MASK)
        return g["lat2"], (g["lon2"] + 180.0) % 360.0 - 180.0, g["azi2"] % 360.0


@dataclass
class Vessel:
    mmsi: int
    mover: Mover
    cls: str = "A"             # "A" or "B"
    status: int = 0            # 0 under way, 1 at anchor, 5 moored
    dims: tuple = (60, 20, 6, 6)   # to bow, stern, port, starboard (m)
    name: str = ""
    heading_offset_deg: float = 0.0  # heading − COG (drift angle)


@dataclass
class Scene:
    own: Mover
    vessels: list[Vessel] = field(default_factory=list)

    def own_at(self, t):
        return self.own.at(t)

    def vessel_at(self, mmsi, t):
        v = next(v for v in self.vessels if v.mmsi == mmsi)
        return v.mover.at(t)


def make_scene(n_vessels: int = 50, *, seed: int = 0, t0: float = 1591005600.0, lat: float = 52.9,
               lon: float = 5.3, radius_m: float = 15000.0, own_sog_kn: float = 12.0,
               own_cog_deg: float = 30.0, n_anchored: int | None = None, n_class_b: int | None = None) -> Scene:
    """A random scene: vessels scattered within ``radius_m`` of the own ship at ``t0``."""
    rng = np.random.default_rng(seed)
    own = Mover(lat, lon, own_cog_deg, own_sog_kn, t0)
    n_anchored = n_vessels // 5 if n_anchored is None else n_anchored
    n_class_b = n_vessels // 5 if n_class_b is None else n_class_b
    vessels = []
    for k in range(n_vessels):
        r = radius_m * math.sqrt(rng.uniform(0.01, 1.0))
        g = _WGS84.Direct(lat, lon, rng.uniform(0, 360), r)
        anchored = k < n_anchored
        cls = "B" if n_anchored <= k < n_anchored + n_class_b else "A"
        sog = 0.0 if anchored else (rng.uniform(3, 9) if cls == "B" else rng.uniform(4, 26))
        length = rng.uniform(15, 40) if cls == "B" else rng.uniform(60, 300)
        beam = length / rng.uniform(5, 8)
        a = length * rng.uniform(0.6, 0.9)
        c = beam * rng.uniform(0.3, 0.7)
        dims = (round(a), round(length - a), round(c), round(beam - c))
        vessels.append(Vessel(
            mmsi=244000000 + 1000 * k + int(rng.integers(0, 999)),
            mover=Mover(g["lat2"], g["lon2"], rng.uniform(0, 360), sog, t0),
            cls=cls, status=1 if anchored else 0, dims=dims, name=f"VESSEL {k}",
            heading_offset_deg=float(rng.normal(0, 2.0)) if sog > 0 else float(rng.uniform(0, 360))))
    return Scene(own, vessels)


def report_interval_s(v: Vessel) -> float:
    if v.status in (1, 5) and v.mover.sog_kn < 3:
        return 180.0
    if v.cls == "B":
        return 30.0
    s = v.mover.sog_kn
    return 10.0 if s < 14 else (6.0 if s < 23 else 2.0)


def _nmea(body: str) -> str:
    return f"${body}*{nmea_checksum(body.encode()):02X}"


def _ddmm(value: float, deg_digits: int) -> tuple[str, bool]:
    neg = value < 0
    value = abs(value)
    deg = int(value)
    minutes = (value - deg) * 60.0
    text = f"{deg:0{deg_digits}d}{minutes:08.5f}"
    if text[deg_digits:deg_digits + 2] == "60":  # rounding to 60.00000
        text = f"{deg + 1:0{deg_digits}d}{0.0:08.5f}"
    return text, neg


def own_ship_sentences(lat, lon, cog, sog, heading, t) -> list[str]:
    """GGA, RMC, VTG, HDT for one GPS epoch at time t (UNIX s)."""
    import datetime as dt
    d = dt.datetime.fromtimestamp(t, dt.timezone.utc)
    hms = d.strftime("%H%M%S") + f".{int(round((t % 1) * 100)) % 100:02d}"
    la, south = _ddmm(lat, 2)
    lo, west = _ddmm(lon, 3)
    ns, ew = ("S" if south else "N"), ("W" if west else "E")
    return [
        _nmea(f"GPGGA,{hms},{la},{ns},{lo},{ew},1,09,1.0,5.0,M,45.8,M,,"),
        _nmea(f"GPRMC,{hms},A,{la},{ns},{lo},{ew},{sog:.2f},{cog:.1f},{d.strftime('%d%m%y')},,,A"),
        _nmea(f"GPVTG,{cog:.1f},T,,M,{sog:.2f},N,{sog * 1.852:.2f},K,A"),
        _nmea(f"HEHDT,{heading:.1f},T"),
    ]


#: The other sentences a GPS receiver writes each second, as in gpsd's real capture ais-nmea.log
#: (satellites, DOP): read and ignored by match, but part of a real log's sentence mix.
GPS_EXTRA = [
    "GPGSA,A,3,11,32,14,28,22,03,10,08,17,,,,2.02,1.03,1.74",
    "GPGSV,3,1,10,03,39,230,23,08,31,170,31,10,08,058,31,11,65,149,31",
    "GPGSV,3,2,10,14,43,097,39,17,18,316,30,22,66,224,34,27,04,155,",
    "GPGSV,3,3,10,28,26,288,31,32,38,065,41",
]


def gll_sentence(lat, lon, t) -> str:
    import datetime as dt
    d = dt.datetime.fromtimestamp(t, dt.timezone.utc)
    hms = d.strftime("%H%M%S") + f".{int(round((t % 1) * 100)) % 100:02d}"
    la, south = _ddmm(lat, 2)
    lo, west = _ddmm(lon, 3)
    return _nmea(f"GPGLL,{la},{'S' if south else 'N'},{lo},{'W' if west else 'E'},{hms},A,A")


def _tag(rx: float) -> str:
    body = f"c:{rx:.3f}"
    return f"\\{body}*{nmea_checksum(body.encode()):02X}\\"


def synth_nmea_lines(scene: Scene, t_start: float, duration_s: float, *, seed: int = 0,
                     time_style: str = "tag", latency_s: tuple = (0.2, 1.5), own_heading_offset_deg: float = 0.0,
                     shuffle_fraction: float = 0.0, gps_extra: bool = False) -> list[str]:
    """Lines of an NMEA log of ``scene`` from ``t_start`` for ``duration_s`` seconds, sorted by
    receive time (a ``shuffle_fraction`` of them then swapped with a random neighbour up to 20 lines
    away, as merged receivers do). ``time_style``: "tag" (TAG block c:) or "iso" (ISO prefix).
    ``gps_extra``: also GLL, GSA and 3 GSV each second, the full sentence set of a real GPS receiver
    (gpsd's capture ais-nmea.log has exactly these)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, str]] = []
    t_end = t_start + duration_s
    # own ship at whole seconds
    for k in range(int(math.floor(duration_s)) + 1):
        t = math.floor(t_start) + k
        lat, lon, cog = scene.own_at(t)
        hdg = (cog + own_heading_offset_deg) % 360.0
        sentences = own_ship_sentences(lat, lon, cog, scene.own.sog_kn, hdg, t)
        if gps_extra:
            sentences += [_nmea(b) for b in GPS_EXTRA] + [gll_sentence(lat, lon, t)]
        for j, s in enumerate(sentences):
            out.append((t + 0.05 + 0.01 * j, s))
    for v in scene.vessels:
        dt_rep = report_interval_s(v)
        t = math.floor(t_start + rng.uniform(0, dt_rep))
        while t < t_end:
            lat, lon, cog = v.mover.at(t)
            sog = v.mover.sog_kn
            hdg = round((cog + v.heading_offset_deg) % 360.0) % 360
            fields = {"mmsi": v.mmsi, "lat": lat, "lon": lon, "speed": round(sog, 1),
                      "course": round(cog, 1) % 360.0, "heading": hdg, "second": int(t % 60), "accuracy": 1}
            if v.cls == "A":
                fields.update(type=3 if v.status else 1, status=v.status)
            else:
                fields.update(type=18)
            rx = t + rng.uniform(*latency_s)
            for s in encode_dict(fields, talker_id="AI", sentence_type="VDM", radio_channel="A"):
                out.append((rx, s))
            t += dt_rep
        # static data every 6 minutes
        t = t_start + rng.uniform(0, 360.0)
        while t < t_end:
            a, b, c, d = v.dims
            if v.cls == "A":
                msgs = [{"type": 5, "mmsi": v.mmsi, "shipname": v.name, "to_bow": a, "to_stern": b,
                         "to_port": c, "to_starboard": d, "ship_type": 70}]
            else:
                msgs = [{"type": 24, "partno": 0, "mmsi": v.mmsi, "shipname": v.name},
                        {"type": 24, "partno": 1, "mmsi": v.mmsi, "ship_type": 37, "to_bow": a, "to_stern": b,
                         "to_port": c, "to_starboard": d}]
            for m in msgs:
                for s in encode_dict(m, talker_id="AI", sentence_type="VDM", radio_channel="B", seq_id=1):
                    out.append((t, s))
                t += 0.001
            t += 360.0
    out.sort(key=lambda x: x[0])
    if shuffle_fraction > 0:
        n = len(out)
        for i in rng.choice(n, int(shuffle_fraction * n), replace=False):
            j = int(min(n - 1, max(0, i + rng.integers(-20, 21))))
            out[i], out[j] = out[j], out[i]
    if time_style == "tag":
        return [_tag(rx) + s for rx, s in out]
    if time_style == "iso":
        return [f"{format_iso_utc(rx)} {s}" for rx, s in out]
    raise ValueError(f"time_style must be 'tag' or 'iso', got {time_style!r}")
