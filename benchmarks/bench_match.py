"""match: decode + interpolate + geolocate throughput on a 20-minute, 50-vessel log (issue 6:
"sentences per second for decode + interpolate + geolocate … goal ≥ 20 000/s").

The log is generated (``seaeye_calib.nav.synth``): 50 vessels (10 at anchor, 10 class B, 30 class A
at 4–26 kn) within 15 km of an own ship at 12 kn; AIS at the ITU rates, static data every 6
minutes; own ship each second GGA/RMC/VTG/HDT plus GLL, GSA and 3 GSV — the sentence set of the
real receiver stream gpsd's ais-nmea.log (the second row: without those five, a stricter mix);
every line with a TAG-block receive time lagging the fix by 0.2–1.5 s. "Ours" is the production path: ``read_nmea_lines`` (framing, checksums, TAG blocks,
multipart assembly, pyais decode, fix times) → own-ship track → per-MMSI tracks → every position
report geolocated at its fix time (own ship interpolated along the geodesic, GeographicLib inverse,
relative bearing). The peer is the thesis's way, measured in the same run on the same lines:
``pyais.decode`` per AIS line, pynmea2 per RMC, nearest own-ship fix by receive time, geopy's
geodesic distance and a great-circle bearing per row. Best of three runs each, interleaved.

A second pair of rows compares accuracy against the scene's truth at each report's true fix time.
"""

from __future__ import annotations

import bisect
import math
import statistics
import time

GOAL_PER_S = 20000.0


def _log(gps_extra: bool = True):
    from seaeye_calib.nav.synth import make_scene, synth_nmea_lines
    scene = make_scene(50, seed=7)
    lines = synth_nmea_lines(scene, scene.own.t0, 1200.0, seed=8, gps_extra=gps_extra)
    return scene, [s.encode() for s in lines]


def _ours(lines):
    from seaeye_calib.nav.nmea import read_nmea_lines
    from seaeye_calib.nav.ownship import OwnShipTrack
    from seaeye_calib.nav.targets import geolocate_reports
    from seaeye_calib.nav.tracks import build_tracks
    log = read_nmea_lines(lines)
    own = OwnShipTrack.from_log(log)
    tracks, _ = build_tracks(log.positions)
    reports = [r for tr in tracks.values() for r in tr.reports]
    return geolocate_reports(reports, own)


def _thesis(lines):
    import geopy.distance
    import pynmea2
    from pyais import decode
    own_t, own_ll, rows = [], [], []
    for raw in lines:
        text = raw.decode()
        _, tagtext, sentence = text.split("\\", 2)
        rx = float(tagtext.split("*")[0][2:])
        if sentence.startswith("$GPRMC"):
            m = pynmea2.parse(sentence)
            own_t.append(rx)
            own_ll.append((m.latitude, m.longitude))
        elif sentence.startswith("!AIVDM,1,1"):
            try:
                msg = decode(sentence)
            except Exception:  # noqa: BLE001
                continue
            if msg.msg_type in (1, 2, 3, 18, 19):
                rows.append((rx, msg.mmsi, msg.lat, msg.lon))
    out = []
    for rx, mmsi, lat, lon in rows:
        i = bisect.bisect_left(own_t, rx)
        j = min((k for k in (i - 1, i) if 0 <= k < len(own_t)), key=lambda k: abs(own_t[k] - rx))
        la0, lo0 = own_ll[j]
        d = geopy.distance.geodesic((la0, lo0), (lat, lon)).m
        p1, p2, dl = math.radians(la0), math.radians(lat), math.radians(lon - lo0)
        brg = math.degrees(math.atan2(math.sin(dl) * math.cos(p2),
                                      math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)))
        out.append((mmsi, rx, d, brg % 360.0))
    return out


def _best_interleaved(fns, lines, n=3):
    """Best time of ``n`` runs of each function, the runs interleaved so that a machine shared with
    others slows both sides alike."""
    best = [math.inf] * len(fns)
    results = [None] * len(fns)
    for _ in range(n):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            results[k] = fn(lines)
            best[k] = min(best[k], time.perf_counter() - t0)
    return best, results


def run() -> list[dict]:
    from seaeye_calib.nav import geodesy
    scene, lines = _log(gps_extra=True)
    n = len(lines)
    (t_ours, t_thesis), (ours, thesis) = _best_interleaved([_ours, _thesis], lines)
    rate, peer_rate = n / t_ours, n / t_thesis
    _, lines_min = _log(gps_extra=False)
    (t_min, t_min_thesis), _ = _best_interleaved([_ours, _thesis], lines_min)

    # accuracy against the truth at each report's true fix time (the encoded second, as sent)
    def truth_range(mmsi, t):
        la, lo, _ = scene.vessel_at(mmsi, t)
        ola, olo, _ = scene.own_at(t)
        return geodesy.inverse(ola, olo, la, lo)[0]

    fix_times = {}
    err_ours = [abs(g.range_m - truth_range(g.mmsi, g.time_s)) for g in ours]
    for g in ours:
        fix_times.setdefault(g.mmsi, []).append(g.time_s)
    err_thesis = []
    for mmsi, rx, d, _ in thesis:
        ts = fix_times.get(mmsi)
        if not ts:
            continue
        k = bisect.bisect_right(ts, rx) - 1   # the report this row is: latest fix at or before rx
        if k >= 0 and rx - ts[k] < 2.0:
            err_thesis.append(abs(d - truth_range(mmsi, ts[k])))
    med_ours, med_thesis = statistics.median(err_ours), statistics.median(err_thesis)
    p95 = lambda e: sorted(e)[int(0.95 * (len(e) - 1))]
    n_min = len(lines_min)
    return [
        {"figure": f"decode+interpolate+geolocate, {n} sentences (20 min, 50 vessels, GPS set of a real log)",
         "value": rate, "unit": "sentences/s", "goal": f">= {GOAL_PER_S:.0f}/s", "ok": rate >= GOAL_PER_S,
         "peer": "thesis style: pyais.decode + nearest fix + geopy per row", "peer_value": peer_rate,
         "ratio": rate / peer_rate},
        {"figure": f"same, own ship GGA/RMC/VTG/HDT only ({n_min} sentences)", "value": n_min / t_min,
         "unit": "sentences/s", "goal": None, "ok": None, "peer": "thesis style", "peer_value": n_min / t_min_thesis,
         "ratio": t_min_thesis / t_min},
        {"figure": f"AIS reports geolocated ({len(ours)} reports)", "value": len(ours) / t_ours, "unit": "reports/s",
         "goal": None, "ok": None, "peer": "thesis style", "peer_value": len(thesis) / t_thesis,
         "ratio": (len(ours) / t_ours) / (len(thesis) / t_thesis)},
        {"figure": "range error vs truth at the fix time, median", "value": med_ours, "unit": "m", "goal": None,
         "ok": None, "peer": "thesis style (receive time, nearest fix)", "peer_value": med_thesis,
         "ratio": med_thesis / med_ours if med_ours > 0 else None},
        {"figure": "range error vs truth at the fix time, p95", "value": p95(err_ours), "unit": "m", "goal": None,
         "ok": None, "peer": "thesis style (receive time, nearest fix)", "peer_value": p95(err_thesis),
         "ratio": p95(err_thesis) / p95(err_ours) if p95(err_ours) > 0 else None},
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
