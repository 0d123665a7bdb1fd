"""The NMEA 0183 log of a simulated run: AIS as a receiver hears it, and the own ship's sensors.

Every line carries an NMEA 4.0 TAG block with the receiver's UNIX time, ``\\c:1591005600.040*hh\\``
(multi-sentence messages also a group ``g:1-2-17``), and lines are in receiving order.

AIS (ITU-R M.1371 reporting intervals; payloads encoded with pyais):

* class A (types 1, with some 2 and 3): every 10 s at 0–14 kn, 6 s at 14–23 kn, 2 s above, 3⅓ s /
  2 s while altering course, 3 min at anchor; each interval varies ±10 % (the SOTDMA selection
  interval); static and voyage data (type 5, two sentences) every 6 min;
* class B "CS" (type 18): every 30 s above 2 kn, 3 min below; static data as type 24 part A and,
  5–30 s later, part B, every 6 min;
* a few vessels carry no AIS at all (they are in truth.json with ``mmsi`` null).

A report's position is that of the GNSS antenna at the fix, a whole UTC second (the report's
``second`` field), plus a Gauss–Markov GNSS error (per-vessel horizontal RMS 5–10 m, correlation time
60 s). The receiver hears it 0.2–1.5 s after the fix (``c:``). The antenna sits where the static
data's A/B/C/D say (``vessels``). The first static message of every vessel falls in the log's
pre-roll, before the first frame.

Own ship: $GPGGA, $GPRMC and $GPVTG at 1 Hz (fix at each whole second, heard 0.10–0.25 s later;
position = the camera, GNSS error σ 1.5 m per axis, correlated over 2 min), $HEHDT at 1 Hz half a
second later (true heading at that time plus 0.05° noise, 0.1° resolution), and the ship's own AIS
reports as !AIVDO (type 1 and type 5) unless disabled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pyais import encode_dict

from seaeye_calib.sim.motion import KN, body_offset_position, gauss_markov_2d, offset_position
from seaeye_calib.sim.scenario import S_AIS, S_OWN_NAV, Scenario, rng_for


def nmea_checksum(body: str) -> str:
    """XOR of the characters between the start delimiter and ``*`` (two upper-case hex digits)."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def with_checksum(body: str, start: str = "$") -> str:
    """``$body*hh`` (or ``!body*hh``)."""
    return f"{start}{body}*{nmea_checksum(body)}"


def tag_block(t_unix: float, group: tuple[int, int, int] | None = None) -> str:
    """TAG block with the receiver time ``c:`` (and a sentence group ``g:k-n-id``)."""
    body = f"c:{t_unix:.3f}" if group is None else f"g:{group[0]}-{group[1]}-{group[2]},c:{t_unix:.3f}"
    return f"\\{body}*{nmea_checksum(body)}\\"


def _latlon_nmea(lat: float, lon: float) -> str:
    la, lo = abs(lat), abs(lon)
    dla, dlo = int(la), int(lo)
    mla, mlo = (la - dla) * 60.0, (lo - dlo) * 60.0
    if round(mla, 5) >= 60.0:
        dla, mla = dla + 1, 0.0
    if round(mlo, 5) >= 60.0:
        dlo, mlo = dlo + 1, 0.0
    return (f"{dla:02d}{mla:08.5f},{'N' if lat >= 0 else 'S'},"
            f"{dlo:03d}{mlo:08.5f},{'E' if lon >= 0 else 'W'}")


def _hhmmss(t_unix: float) -> tuple[str, str]:
    from datetime import datetime, timezone
    d = datetime.fromtimestamp(round(t_unix, 2), tz=timezone.utc)
    return d.strftime("%H%M%S") + f".{int(round(d.microsecond / 1e4)) % 100:02d}", d.strftime("%d%m%y")


@dataclass
class AisTruth:
    """One AIS position report as sent, with what was true at its fix."""

    vessel_id: int
    mmsi: int
    msg_type: int
    t_fix_unix: float
    t_rx_unix: float
    second: int
    antenna_lat: float
    antenna_lon: float
    reported_lat: float
    reported_lon: float
    centre_lat: float
    centre_lon: float
    heading_deg: float
    cog_deg: float
    sog_kn: float
    error_east_m: float
    error_north_m: float


class _Log:
    def __init__(self):
        self.entries: list[tuple[float, int, str]] = []
        self._n = 0
        self._gid = 0

    def add(self, t_rx_unix: float, sentences: list[str]):
        t = round(t_rx_unix, 3)
        if len(sentences) == 1:
            self.entries.append((t, self._n, tag_block(t) + sentences[0]))
            self._n += 1
            return
        self._gid = self._gid % 9999 + 1
        for k, s in enumerate(sentences, 1):
            self.entries.append((t, self._n, tag_block(t, (k, len(sentences), self._gid)) + s))
            self._n += 1

    def lines(self) -> list[str]:
        return [e[2] for e in sorted(self.entries)]


def class_a_interval_s(sog_kn: float, turning: bool, anchored: bool) -> float:
    """ITU-R M.1371 Table 1 reporting interval of a class A station."""
    if anchored:  # at anchor or moored and not moving faster than 3 kn
        return 180.0
    if sog_kn > 23.0:
        return 2.0
    if sog_kn > 14.0:
        return 2.0 if turning else 6.0
    return 10.0 / 3.0 if turning else 10.0


def class_b_interval_s(sog_kn: float) -> float:
    """Class B "CS" reporting interval: 30 s above 2 kn, 3 minutes otherwise."""
    return 30.0 if sog_kn > 2.0 else 180.0


def _rot_deg_per_min(track, t: float) -> float:
    h1 = np.interp(t + 1.0, track.t0 + track.dt * np.arange(len(track.heading_deg)), track.heading_deg)
    h0 = np.interp(t - 1.0, track.t0 + track.dt * np.arange(len(track.heading_deg)), track.heading_deg)
    return float((h1 - h0) / 2.0 * 60.0)


def _fix_times(rng, t_start: float, t_end: float, interval_fn, t0_unix: float):
    """Transmission schedule → whole-second fix times (log seconds) in [0, t_end]."""
    out = []
    t = t_start
    while t < t_end:
        t_fix = math.floor(t0_unix + t) - t0_unix
        if t_fix >= 0.0:
            out.append(t_fix)
        t += interval_fn(t) * (1.0 + rng.uniform(-0.1, 0.1))
    return sorted(set(out))


def build_log(scn: Scenario) -> tuple[list[str], list[AisTruth]]:
    """All lines of nmea.log (in receiving order) and the truth of every AIS position report."""
    opt = scn.options
    log = _Log()
    truth: list[AisTruth] = []
    t0u, t_end = scn.t0_unix, scn.t_end
    rng = rng_for(opt.seed, S_AIS)
    chan = {"A": "B", "B": "A"}
    for p in scn.fleet:
        v = p.vessel
        if not v.has_ais:
            continue
        vr = np.random.default_rng([opt.seed, S_AIS, v.vessel_id])
        ch = "A" if vr.uniform() < 0.5 else "B"
        x_ant, y_ant = v.antenna_xy_m
        if v.ais_class == "A":
            def interval(t, p=p):
                sog = float(p.track.at(t)[4]) / KN
                return class_a_interval_s(sog, abs(_rot_deg_per_min(p.track, t)) > 5.0, p.anchored)
        else:
            def interval(t, p=p):
                return class_b_interval_s(float(p.track.at(t)[4]) / KN)
        t_first = vr.uniform(0.0, interval(0.0))
        fixes = _fix_times(vr, t_first, t_end, interval, t0u)
        err = gauss_markov_2d(vr, np.array(fixes), v.gps_rms_m / math.sqrt(2.0), opt.gps_tau_s)
        dgps = vr.uniform() < 0.5
        radio_base = int(vr.integers(0, 1 << 16))
        for k, t_fix in enumerate(fixes):
            t_rx = t_fix + vr.uniform(*opt.ais_latency_s)
            if t_rx > t_end:
                continue
            lat, lon, hdg, cog, sog = (float(x) for x in p.track.at(t_fix))
            alat, alon = body_offset_position(lat, lon, hdg, x_ant, y_ant)
            rlat, rlon = offset_position(alat, alon, err[k, 0], err[k, 1])
            sog_kn = sog / KN
            second = int(round(t0u + t_fix)) % 60
            if p.anchored:
                sog_rep, cog_rep = round(abs(vr.normal(0.0, 0.05)), 1), round(vr.uniform(0.0, 359.9), 1)
            else:
                sog_rep = round(max(0.0, sog_kn + vr.normal(0.0, 0.1)), 1)
                cog_rep = round((cog + vr.normal(0.0, 0.4)) % 360.0, 1) % 360.0
            if v.ais_class == "A":
                u = vr.uniform()
                mtype = 1 if u < 0.85 else (3 if u < 0.95 else 2)
                rot = _rot_deg_per_min(p.track, t_fix)
                d = dict(msg_type=mtype, mmsi=v.mmsi, status=1 if p.anchored else 0,
                         turn=float(np.clip(round(rot), -708, 708)), speed=sog_rep, accuracy=dgps,
                         lon=rlon, lat=rlat, course=cog_rep, heading=int(round(hdg)) % 360, second=second,
                         maneuver=0, raim=False, radio=(radio_base + 37 * k) % (1 << 19))
            else:
                mtype = 18
                d = dict(msg_type=18, mmsi=v.mmsi, speed=sog_rep, accuracy=dgps, lon=rlon, lat=rlat,
                         course=cog_rep, heading=511, second=second, cs=True, display=False, dsc=True,
                         band=True, msg22=True, assigned=False, raim=False, radio=(radio_base + 11 * k) % (1 << 19))
            log.add(t0u + t_rx, encode_dict(d, talker_id="AI", sentence_type="VDM", radio_channel=ch))
            ch = chan[ch]
            truth.append(AisTruth(v.vessel_id, v.mmsi, mtype, t0u + t_fix, round(t0u + t_rx, 3), second, alat,
                                  alon, rlat, rlon, lat, lon, hdg, cog, sog_kn, float(err[k, 0]), float(err[k, 1])))
        # static data every 6 minutes, the first one inside the pre-roll
        t_s = vr.uniform(0.0, min(360.0, opt.log_preroll_s))
        seq = int(vr.integers(0, 10))
        while t_s < t_end:
            seq = (seq + 1) % 10
            if v.ais_class == "A":
                d5 = dict(msg_type=5, mmsi=v.mmsi, ais_version=0, imo=v.imo, callsign=v.callsign,
                          shipname=v.name, ship_type=v.ship_type, to_bow=v.to_bow, to_stern=v.to_stern,
                          to_port=v.to_port, to_starboard=v.to_starboard, epfd=1, month=6, day=3, hour=14,
                          minute=30, draught=v.draught_m, destination="FIHEL", dte=False)
                log.add(t0u + t_s, encode_dict(d5, talker_id="AI", sentence_type="VDM", radio_channel=ch, seq_id=seq))
            else:
                da = dict(msg_type=24, mmsi=v.mmsi, partno=0, shipname=v.name)
                db = dict(msg_type=24, mmsi=v.mmsi, partno=1, ship_type=v.ship_type, vendorid="SEA", model=1,
                          serial=int(vr.integers(1, 1 << 20)), callsign=v.callsign, to_bow=v.to_bow,
                          to_stern=v.to_stern, to_port=v.to_port, to_starboard=v.to_starboard)
                log.add(t0u + t_s, encode_dict(da, talker_id="AI", sentence_type="VDM", radio_channel=ch))
                t_b = t_s + vr.uniform(5.0, 30.0)
                if t_b < t_end:
                    log.add(t0u + t_b, encode_dict(db, talker_id="AI", sentence_type="VDM", radio_channel=chan[ch]))
            ch = chan[ch]
            t_s += 360.0 * (1.0 + vr.uniform(-0.02, 0.02))
    _own_ship(scn, log, rng_for(opt.seed, S_OWN_NAV))
    return log.lines(), truth


def _own_ship(scn: Scenario, log: _Log, rng: np.random.Generator) -> None:
    opt = scn.options
    t0u, t_end = scn.t0_unix, scn.t_end
    secs = np.arange(math.ceil(t0u), math.floor(t0u + t_end) + 1, dtype=float) - t0u
    secs = secs[(secs >= 0.0) & (secs <= t_end - 0.6)]
    err = gauss_markov_2d(rng, secs, opt.own_gps_sigma_m, 120.0)
    alt_err = gauss_markov_2d(rng, secs, 2.0, 300.0)[:, 0]
    for k, t in enumerate(secs):
        lat, lon, hdg, cog, sog = (float(x) for x in scn.own.at(t))
        rlat, rlon = offset_position(lat, lon, err[k, 0], err[k, 1])
        hms, dmy = _hhmmss(t0u + t)
        ll = _latlon_nmea(rlat, rlon)
        sog_kn = max(0.0, sog / KN + rng.normal(0.0, 0.05))
        cog_r = (cog + rng.normal(0.0, 0.2)) % 360.0
        alt = scn.height_m + alt_err[k]
        t_rx = t0u + t + rng.uniform(0.10, 0.15)
        log.add(t_rx, [with_checksum(f"GPGGA,{hms},{ll},2,12,0.8,{alt:.1f},M,18.2,M,3.0,0120")])
        log.add(t_rx + 0.03, [with_checksum(f"GPRMC,{hms},A,{ll},{sog_kn:.1f},{cog_r:.1f},{dmy},,,D")])
        log.add(t_rx + 0.06, [with_checksum(f"GPVTG,{cog_r:.1f},T,,M,{sog_kn:.1f},N,{sog_kn * 1.852:.1f},K,D")])
        t_h = t + 0.5 + rng.uniform(0.0, 0.02)
        if t_h <= t_end:
            h = (float(scn.own.at(t_h)[2]) + rng.normal(0.0, opt.own_heading_sigma_deg)) % 360.0
            log.add(t0u + t_h, [with_checksum(f"HEHDT,{h:.1f},T")])
    if not opt.own_vdo:
        return
    o = scn.own_ship
    sec_set = {float(s): k for k, s in enumerate(secs)}
    t = float(rng.uniform(0.0, 10.0))
    n = 0
    while t < t_end - 2.0:
        t_fix = math.floor(t0u + t) - t0u
        if t_fix in sec_set:
            k = sec_set[t_fix]
            lat, lon, hdg, cog, sog = (float(x) for x in scn.own.at(t_fix))
            rlat, rlon = offset_position(lat, lon, err[k, 0], err[k, 1])
            d = dict(msg_type=1, mmsi=o.mmsi, status=0, turn=0, speed=round(sog / KN, 1), accuracy=True, lon=rlon,
                     lat=rlat, course=round(cog % 360.0, 1) % 360.0, heading=int(round(hdg)) % 360,
                     second=int(round(t0u + t_fix)) % 60, maneuver=0, raim=False, radio=n % (1 << 19))
            log.add(t0u + t_fix + rng.uniform(0.05, 0.2), encode_dict(d, talker_id="AI", sentence_type="VDO",
                                                                    radio_channel="A"))
        if n % 36 == 0:
            d5 = dict(msg_type=5, mmsi=o.mmsi, ais_version=0, imo=9_999_993, callsign=o.callsign, shipname=o.name,
                      ship_type=60, to_bow=o.to_bow, to_stern=o.length_m - o.to_bow, to_port=o.to_port,
                      to_starboard=o.beam_m - o.to_port, epfd=1, month=6, day=3, hour=14, minute=30, draught=6.5,
                      destination="FIHEL", dte=False)
            log.add(t0u + t + 0.5, encode_dict(d5, talker_id="AI", sentence_type="VDO", radio_channel="B",
                                               seq_id=n % 10))
        t += 6.0 if float(scn.own.at(t)[4]) / KN > 14.0 else 10.0
        n += 1
