"""The simulated NMEA log, read back with independent parsers (pyais, pynmea2, GeographicLib).

Checks what issue 3 asks of it: every line decodes and every checksum is right; AIS reporting
intervals, reception latency and GNSS noise match what was configured; static data match the
vessels; own-ship GGA/RMC at 1 Hz, HDT, the ship's own VDO.
"""

from __future__ import annotations

import csv
import math
import re
from collections import defaultdict

import numpy as np
import pynmea2
import pytest
from geographiclib.geodesic import Geodesic
from pyais import TagBlock, decode

from test_sim_support import main_sd, truth

KN = 1852.0 / 3600.0
_LINE = re.compile(r"^\\(?P<tag>[^*\\]*)\*(?P<tcs>[0-9A-F]{2})\\(?P<sent>[!$](?P<body>[^*]*)\*(?P<cs>[0-9A-F]{2}))$")


def _xor(s: str) -> int:
    c = 0
    for ch in s:
        c ^= ord(ch)
    return c


@pytest.fixture(scope="module")
def ds():
    return main_sd()


@pytest.fixture(scope="module")
def log(ds):
    """[(c_time, tag dict, sentence)] in file order."""
    out = []
    for n, line in enumerate((ds / "nmea.log").read_text().splitlines(), 1):
        m = _LINE.match(line)
        assert m, f"line {n} is not TAG-block NMEA: {line!r}"
        fields = dict(kv.split(":", 1) for kv in m["tag"].split(","))
        out.append((float(fields["c"]), fields, m["sent"], line))
    return out


@pytest.fixture(scope="module")
def ais(log):
    """Decoded AIS messages [(c_time, talker/type 'VDM'|'VDO', message)] with multi-part assembled."""
    msgs, pending = [], {}
    for c, tag, sent, _ in log:
        if not sent.startswith("!"):
            continue
        parts = sent.split(",")
        total, idx = int(parts[1]), int(parts[2])
        if total == 1:
            msgs.append((c, parts[0][3:6], decode(sent)))
            continue
        k, n, gid = tag["g"].split("-")
        assert int(k) == idx and int(n) == total
        pending.setdefault(gid, []).append(sent)
        if idx == total:
            msgs.append((c, parts[0][3:6], decode(*pending.pop(gid))))
    assert not pending, "multi-part messages left incomplete"
    return msgs


def test_every_checksum_is_right(log):
    for c, tag, sent, line in log:
        m = _LINE.match(line)
        assert _xor(m["tag"]) == int(m["tcs"], 16)
        assert _xor(m["body"]) == int(m["cs"], 16)
        tb = TagBlock(m["tag"].encode() + b"*" + m["tcs"].encode())  # pyais's own TAG block check
        tb.init()
        assert tb.is_valid and float(tb.receiver_timestamp) == c
    times = [c for c, *_ in log]
    assert all(b >= a for a, b in zip(times, times[1:])), "lines are in receiving order"


def test_every_ais_line_decodes(ais):
    types = {m.msg_type for _, _, m in ais}
    assert {1, 5, 18, 24} <= types <= {1, 2, 3, 5, 18, 24}
    assert sum(1 for _, _, m in ais if m.msg_type == 5) >= 5  # multi-part messages assembled


def test_every_own_ship_line_parses_with_pynmea2(log, ds):
    kinds = defaultdict(list)
    for c, _, sent, _ in log:
        if sent.startswith("$"):
            msg = pynmea2.parse(sent, check=True)
            kinds[msg.sentence_type].append((c, msg))
    assert set(kinds) == {"GGA", "RMC", "VTG", "HDT"}
    # 1 Hz, on whole seconds of UTC, heard shortly after
    for kind in ("GGA", "RMC"):
        secs = [m.timestamp.hour * 3600 + m.timestamp.minute * 60 + m.timestamp.second for _, m in kinds[kind]]
        assert all(b - a == 1 for a, b in zip(secs, secs[1:]))
        assert all(m.timestamp.microsecond == 0 for _, m in kinds[kind])
        assert all(0.05 < (c % 1.0) < 0.35 for c, _ in kinds[kind])
    assert abs(len(kinds["HDT"]) - len(kinds["GGA"])) <= 1
    t = truth(ds)
    assert int(kinds["GGA"][0][1].timestamp.hour) == int(t["simulation"]["log_start_utc"][11:13])


def _fix_time(c: float, second: int) -> float:
    """The latest time at or before ``c`` whose UTC second is ``second`` (DESIGN §6)."""
    t = math.floor(c)
    while int(t) % 60 != second:
        t -= 1
    return float(t)


def test_fix_seconds_and_reception_latency(ais, ds):
    rows = list(csv.DictReader(open(ds / "truth_ais.csv")))
    by_rx = {(int(r["mmsi"]), float(r["t_rx_unix"])): r for r in rows}
    lat = []
    for c, kind, m in ais:
        if kind != "VDM" or m.msg_type not in (1, 2, 3, 18):
            continue
        t_fix = _fix_time(c, m.second)
        lat.append(c - t_fix)
        r = by_rx[(m.mmsi, c)]
        assert float(r["t_fix_unix"]) == t_fix
    lat = np.array(lat)
    assert len(lat) == len(rows) > 100
    assert lat.min() >= 0.2 - 1e-3 and lat.max() <= 1.5 + 1e-3
    assert 0.7 < lat.mean() < 1.0  # uniform on [0.2, 1.5]


def _positions(ais):
    out = defaultdict(list)
    for c, kind, m in ais:
        if kind == "VDM" and m.msg_type in (1, 2, 3, 18):
            out[m.mmsi].append((_fix_time(c, m.second), m))
    return out


def test_reporting_intervals(ais, ds):
    """Class A: 10 s below 14 kn, 6 s at 14–23 kn, 2 s above, 3 min at anchor; class B: 30 s."""
    t = truth(ds)
    pos = _positions(ais)
    checked = 0
    for v in t["vessels"]:
        if not v["has_ais"] or v["turn_deg"] != 0.0:
            continue
        fixes = np.array(sorted(f for f, _ in pos[v["mmsi"]]))
        if v["anchored"]:
            want = 180.0
        elif v["ais_class"] == "B":
            want = 30.0 if v["sog_kn"] > 2 else 180.0
        else:
            want = 10.0 if v["sog_kn"] <= 14 else (6.0 if v["sog_kn"] <= 23 else 2.0)
        d = np.diff(fixes)
        assert len(d) >= 1
        assert np.median(d) == pytest.approx(want, rel=0.12, abs=1.0), v
        assert np.all(np.abs(d - want) <= 0.1 * want + 1.0 + 1e-9), v  # ±10 % jitter, whole-second fixes
        if len(d) > 5:
            assert np.std(d) > 0.0  # not a clock: real reports jitter
        checked += 1
    assert checked >= 6
    anchored = [v for v in t["vessels"] if v["anchored"] and v["has_ais"]]
    for v in anchored:
        assert {m.status for _, m in pos[v["mmsi"]]} == {1}  # at anchor


def test_position_noise_statistics(ais, ds):
    """Sent positions − true antenna positions: RMS as configured (5–10 m per vessel), unbiased."""
    t = truth(ds)
    rms_cfg = {v["mmsi"]: v["gps_rms_m"] for v in t["vessels"] if v["has_ais"]}
    truth_rows = {(int(r["mmsi"]), float(r["t_fix_unix"])): r for r in csv.DictReader(open(ds / "truth_ais.csv"))}
    g = Geodesic.WGS84
    err2, want2, e_all = [], [], []
    for mmsi, reps in _positions(ais).items():
        for t_fix, m in reps:
            r = truth_rows[(mmsi, t_fix)]
            inv = g.Inverse(float(r["antenna_lat"]), float(r["antenna_lon"]), m.lat, m.lon)
            e, n = inv["s12"] * math.sin(math.radians(inv["azi1"])), inv["s12"] * math.cos(math.radians(inv["azi1"]))
            # the sent error is the configured one, to the 1/10000′ resolution of AIS (≤ 0.2 m)
            assert math.hypot(e - float(r["error_east_m"]), n - float(r["error_north_m"])) < 0.25
            err2.append(e * e + n * n)
            want2.append(rms_cfg[mmsi] ** 2)
            e_all.append((e, n))
    rms, want = math.sqrt(np.mean(err2)), math.sqrt(np.mean(want2))
    assert 0.75 * want < rms < 1.25 * want
    assert 5.0 <= min(rms_cfg.values()) and max(rms_cfg.values()) <= 10.0
    assert np.all(np.abs(np.mean(e_all, axis=0)) < 0.4 * want)


def test_static_data_match_the_vessels(ais, ds):
    t = truth(ds)
    first_frame = t["frames"][0]["time_unix"]
    static = defaultdict(dict)
    for c, kind, m in ais:
        if kind != "VDM":
            continue
        if m.msg_type == 5:
            static[m.mmsi].setdefault("5", (c, m))
        elif m.msg_type == 24:
            static[m.mmsi].setdefault(f"24{m.partno}", (c, m))
    heard = {m.mmsi for _, kind, m in ais if kind == "VDM"}
    for v in t["vessels"]:
        if not v["has_ais"]:
            assert v["mmsi"] is None
            continue
        assert v["mmsi"] in heard
        parts = ("5",) if v["ais_class"] == "A" else ("240", "241")
        for p in parts:
            c, m = static[v["mmsi"]][p]
            assert c < first_frame, "static data are in the log before the first frame"
            if p in ("5", "241"):
                assert (m.to_bow, m.to_stern, m.to_port, m.to_starboard) == (
                    v["to_bow"], v["to_stern"], v["to_port"], v["to_starboard"])
                assert m.to_bow + m.to_stern == v["length_m"] and m.to_port + m.to_starboard == v["beam_m"]
            if p in ("5", "240"):
                assert m.shipname == v["name"]
    assert sum(not v["has_ais"] for v in t["vessels"]) >= 1


def test_own_ship_gnss_and_heading_against_truth(log, ds):
    t = truth(ds)
    gga, hdt = [], []
    for c, _, sent, _ in log:
        if sent.startswith("$GPGGA"):
            m = pynmea2.parse(sent)
            gga.append((math.floor(c), m.latitude, m.longitude))
        elif sent.startswith("$HEHDT"):
            hdt.append((c, float(pynmea2.parse(sent).heading)))
    gga, hdt = np.array(gga), np.array(hdt)
    g = Geodesic.WGS84
    for fr in t["frames"]:
        k = int(np.searchsorted(gga[:, 0], fr["time_unix"])) - 1
        f = fr["time_unix"] - gga[k, 0]
        lat = gga[k, 1] + f * (gga[k + 1, 1] - gga[k, 1])
        lon = gga[k, 2] + f * (gga[k + 1, 2] - gga[k, 2])
        assert g.Inverse(lat, lon, fr["lat"], fr["lon"])["s12"] < 4 * 1.5 * math.sqrt(2) + 0.5
        h = np.interp(fr["time_unix"], hdt[:, 0], np.unwrap(hdt[:, 1], period=360.0)) % 360.0
        assert abs((h - fr["heading_deg"] + 180) % 360 - 180) < 0.3


def test_own_vdo_and_frames_not_aligned(ais, ds):
    t = truth(ds)
    vdo = [m for _, kind, m in ais if kind == "VDO"]
    assert {m.msg_type for m in vdo} == {1, 5} and {m.mmsi for m in vdo} == {t["own_ship"]["mmsi"]}
    c_times = np.array([c for c, *_ in ais])
    for fr in t["frames"]:
        assert np.min(np.abs(c_times - fr["time_unix"])) > 1e-3 or fr["time_unix"] % 1.0 != 0.0
    assert len({round(fr["time_unix"] % 1.0, 3) for fr in t["frames"]}) > 1 or len(t["frames"]) == 1
