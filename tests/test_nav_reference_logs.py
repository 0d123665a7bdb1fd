"""The NMEA reader on real logs, checked against decodes written by other projects (gpsd, libais)
and against pyais's own decode of each sentence."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

import pytest

from conftest import SHARED_DATA
from seaeye_calib.nav.nmea import read_nmea

DATA = SHARED_DATA
NMEA = DATA / "nmea"
pytestmark = pytest.mark.skipif(not NMEA.is_dir(), reason=f"shared reference data not found: {NMEA}")

ALL_LOGS = ["gpsd/ais-nmea.log", "gpsd/ais-18-27.log", "gpsd/sample.aivdm", "pyais/nmea_data_sample.txt",
            "pyais/sample.ais", "pyais/mixed.txt", "libais/typeexamples.nmea", "libais/tagblock.nmea",
            "libais/test.aivdm"]
POSITION_TYPES = (1, 2, 3, 18, 19)


def _na(x, na):
    return na if math.isnan(x) else x


@pytest.fixture(scope="module")
def logs():
    return {name: read_nmea(NMEA / name) for name in ALL_LOGS}


@pytest.mark.parametrize("name", ALL_LOGS)
def test_every_real_log_reads_and_every_line_is_accounted_for(logs, name):
    log = logs[name]
    (rep,) = log.reports
    with open(NMEA / name, "rb") as f:
        n_lines = sum(1 for _ in f)
    assert rep.lines == n_lines
    assert rep.balanced, rep.summary_line()
    assert rep.used > 0
    assert "decode_error" not in rep.problems, rep.summary_line()  # the catch-all was never needed


def test_expected_problem_counts_on_the_robustness_samples(logs):
    # pyais/sample.ais is written to contain junk: these are the lines a careful reader must reject
    rep = logs["pyais/sample.ais"].reports[0]
    assert rep.first_lines["malformed"] == [10, 17]        # 'IamNotAnAisMessage1111', fragment count 0
    assert rep.first_lines["no_checksum"] == [12]
    assert rep.first_lines["bad_checksum"] == [21]
    assert rep.first_lines["bad_tag_block"] == [15, 16, 17]  # TAG checksums that pyais also rejects
    rep = logs["pyais/nmea_data_sample.txt"].reports[0]
    assert rep.problems["empty_payload"] == 100                # '!AIVDM,1,1,,B,,0*25' lines
    assert rep.problems["incomplete_multipart"] == 20          # first parts whose second never came
    rep = logs["gpsd/ais-nmea.log"].reports[0]
    assert rep.dropped == 0 and rep.n_problems == 0


# ----------------------------------------------------------------------------------- gpsd .chk

def _gpsd_unscaled(chk: Path):
    pos, static = set(), set()
    for line in chk.open():
        if not line.startswith('{"class":"AIS"'):
            continue
        d = json.loads(line)
        if d["type"] in POSITION_TYPES and d["lat"] != 91 * 600000 and d["lon"] != 181 * 600000:
            # a heading of 360–510 is as unavailable as 511 (we store NaN for all of them)
            heading = d["heading"] if d["heading"] < 360 else 511
            pos.add((d["mmsi"], d["type"], d["lat"], d["lon"], d["speed"], d["course"], heading, d["second"]))
        if "to_bow" in d and d["type"] in (5, 19, 24):
            static.add((d["mmsi"], d["to_bow"], d["to_stern"], d["to_port"], d["to_starboard"]))
    return pos, static


def _unscaled(p):
    """Our record in gpsd's unscaled units (1/600000°, 0.1 kn, 0.1°)."""
    return (p.mmsi, p.msg_type, round(p.lat_deg * 600000), round(p.lon_deg * 600000),
            round(_na(p.sog_kn, 102.3) * 10), round(_na(p.cog_deg, 360.0) * 10), int(_na(p.heading_deg, 511)),
            p.second)


@pytest.mark.parametrize("name", ["gpsd/ais-nmea.log", "gpsd/ais-18-27.log"])
def test_positions_and_dimensions_equal_gpsd_decode(logs, name):
    log = logs[name]
    pos, static = _gpsd_unscaled(NMEA / (name + ".chk"))
    assert pos, "no reference positions parsed"
    assert {_unscaled(p) for p in log.positions} == pos
    ours_static = {(s.mmsi, s.to_bow_m, s.to_stern_m, s.to_port_m, s.to_starboard_m) for s in log.statics
                   if s.has_dimensions or s.ship_type}  # type 24 part A carries a name only
    assert ours_static == static


def test_positions_equal_gpsd_scaled_decode_of_sample_aivdm(logs):
    ref_pos, ref_dims = [], set()
    for line in (NMEA / "gpsd/sample.aivdm.js.chk").open():
        d = json.loads(line)
        if d["type"] in POSITION_TYPES:
            ref_pos.append(d)
        if "to_bow" in d and d["type"] in (5, 19, 24):  # not type 21 (aids to navigation)
            ref_dims.add((d["mmsi"], d["to_bow"], d["to_stern"], d["to_port"], d["to_starboard"]))
    ours = {}
    for p in logs["gpsd/sample.aivdm"].positions:
        ours.setdefault((p.mmsi, p.msg_type, p.second), p)
    assert len(ours) == len({(d["mmsi"], d["type"], d["second"]) for d in ref_pos}) == 9
    for d in ref_pos:
        p = ours[(d["mmsi"], d["type"], d["second"])]
        assert p.lat_deg == pytest.approx(d["lat"], abs=5.1e-8)   # gpsd prints 7 decimals
        assert p.lon_deg == pytest.approx(d["lon"], abs=5.1e-8)
        assert _na(p.sog_kn, 102.3) == pytest.approx(d["speed"], abs=1e-9)
        assert _na(p.cog_deg, 360.0) == pytest.approx(d["course"], abs=1e-9)
        assert _na(p.heading_deg, 511) == d["heading"]
    # gpsd never emits a 24B without a 24A of the same MMSI (the file's comment says so for
    # 271020195); each part is complete on its own, so we keep it
    # (the decoded fields, whatever they mean: A = C = 0 is dimensions without a reference point)
    ours_dims = {(s.mmsi, s.to_bow_m, s.to_stern_m, s.to_port_m, s.to_starboard_m)
                 for s in logs["gpsd/sample.aivdm"].statics
                 if (s.to_bow_m + s.to_stern_m) and (s.to_port_m + s.to_starboard_m) and s.mmsi != 271020195}
    assert ours_dims == {t for t in ref_dims if (t[1] + t[2]) and (t[3] + t[4])}


# -------------------------------------------------------------------------------- libais .json

def test_positions_equal_libais_decode_of_typeexamples(logs):
    lines = (NMEA / "libais/typeexamples.nmea").read_text().splitlines()
    refs = [json.loads(x) for x in (NMEA / "libais/typeexamples.json").read_text().splitlines()]
    assert len(lines) == len(refs)
    by_line = {int(p.source.rsplit(":", 1)[1]): p for p in logs["libais/typeexamples.nmea"].positions}
    checked = 0
    for no, d in enumerate(refs, start=1):
        if d["type"] not in POSITION_TYPES:
            continue
        if not (-90 <= d["lat"] <= 90):
            assert no not in by_line  # libais decodes garbage; we count it bad_value
            continue
        p = by_line[no]
        # libais stores float32: 1e-5° is its resolution at these latitudes
        assert (p.mmsi, p.msg_type, p.second) == (d["mmsi"], d["type"], d["second"])
        assert p.lat_deg == pytest.approx(d["lat"], abs=1e-5)
        assert p.lon_deg == pytest.approx(d["lon"], abs=1e-5)
        assert p.sog_kn == pytest.approx(d["speed"], abs=1e-6)
        assert p.cog_deg == pytest.approx(d["course"], abs=1e-5)
        assert _na(p.heading_deg, 511) == d["heading"]
        # the USCG trailer's receive time (first all-digit field) is the receive time
        trailer_time = next(int(f) for f in lines[no - 1].split("*", 1)[1].split(",")[1:] if f.isdigit())
        assert p.rx_time_s == trailer_time
        checked += 1
    assert checked == 3
    (st5,) = [s for s in logs["libais/typeexamples.nmea"].statics if s.mmsi == 249190000]
    d5 = next(d for d in refs if d["type"] == 5)
    assert (st5.to_bow_m, st5.to_stern_m, st5.to_port_m, st5.to_starboard_m, st5.name) == \
        (d5["to_bow"], d5["to_stern"], d5["to_port"], d5["to_starboard"], d5["shipname"])


def test_tag_block_times_and_fix_times_against_libais(logs):
    refs = [json.loads(x) for x in (NMEA / "libais/tagblock.json").read_text().splitlines()]
    log = logs["libais/tagblock.nmea"]
    for p in log.positions:
        (d,) = [d for d in refs if d["type"] == 1 and d["second"] == p.second]
        rx = datetime.strptime(d["tagblock_timestamp"], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=timezone.utc)
        assert p.rx_time_s == rx.timestamp()
        # the fix second is 0–2 s before the receive time here; DESIGN §6: latest time <= c: with it
        fix = rx.replace(second=d["second"])
        assert p.time_s == fix.timestamp()
        # libais float32: two ulps at 161° are 3e-5°
        assert p.lat_deg == pytest.approx(d["lat"], abs=3e-5) and p.lon_deg == pytest.approx(d["lon"], abs=3e-5)
    # the 2-part type 5 is assembled across an unrelated line by its TAG group
    (st,) = log.statics
    d5 = next(d for d in refs if d["type"] == 5)
    assert (st.mmsi, st.name, st.to_bow_m, st.to_stern_m, st.to_port_m) == \
        (d5["mmsi"], d5["shipname"], d5["to_bow"], d5["to_stern"], d5["to_port"])
    assert st.rx_time_s == 1418169601.0


# ---------------------------------------------------------------------------- pyais's own decode

def test_positions_equal_pyais_decode_line_by_line():
    from pyais import decode as pyais_decode
    path = NMEA / "pyais/nmea_data_sample.txt"
    log = read_nmea(path)
    lines = path.read_bytes().splitlines()
    n = 0
    for p in log.positions:
        no = int(p.source.rsplit(":", 1)[1])
        raw = lines[no - 1]
        if not raw.startswith(b"!AIVDM,1,1"):
            continue
        m = pyais_decode(raw)
        assert (p.mmsi, p.msg_type) == (m.mmsi, m.msg_type)
        # pyais rounds to 1e-6°; we keep the transmitted 1/600000° value (same integer, ≤ 5e-7° apart)
        assert round(p.lat_deg * 600000) == round(m.lat * 600000) and abs(p.lat_deg - m.lat) <= 5e-7
        assert round(p.lon_deg * 600000) == round(m.lon * 600000) and abs(p.lon_deg - m.lon) <= 5e-7
        assert p.lat_deg * 600000 == pytest.approx(round(p.lat_deg * 600000), abs=1e-6)
        assert _na(p.sog_kn, 102.3) == m.speed and _na(p.cog_deg, 360.0) == m.course
        assert _na(p.heading_deg, 511) == m.heading and p.second == m.second
        assert p.accuracy == bool(m.accuracy)
        n += 1
    assert n > 700


def test_gpsd_stream_gets_clock_from_its_own_gps_sentences(logs):
    log = logs["gpsd/ais-nmea.log"]
    t0 = datetime(2020, 4, 7, 21, 39, 50, tzinfo=timezone.utc).timestamp()
    t1 = datetime(2020, 4, 7, 21, 42, 33, tzinfo=timezone.utc).timestamp()
    times = sorted(f.time_s for f in log.own_fixes)
    assert times[0] == t0 and times[-1] == t1
    for p in log.positions:
        assert t0 - 60 < p.time_s <= p.rx_time_s + 1.0
        assert p.time_s % 60 == p.second
        assert p.rx_time_s - p.time_s < 60


def test_gpsd_stream_range_and_bearing_equal_geographiclib():
    """Own ship + AIS in one real stream: our range/azimuth per report equal GeographicLib's on
    independently decoded inputs (gpsd's decode of the AIS, pynmea2's of the RMC at the fix second)."""
    import pynmea2
    from geographiclib.geodesic import Geodesic

    from seaeye_calib.nav.geodesy import wrap180
    from seaeye_calib.nav.ownship import OwnShipOptions, OwnShipTrack
    from seaeye_calib.nav.targets import geolocate_reports

    path = NMEA / "gpsd/ais-nmea.log"
    log = read_nmea(path)
    # the log has no HDT: a fixed heading stands in (the moored ship's bow direction is unknown)
    own = OwnShipTrack.from_log(log, OwnShipOptions(fixed_heading_deg=123.0))
    rmc = {}
    for line in path.read_text().splitlines():
        if line.startswith("$GPRMC"):
            m = pynmea2.parse(line)
            rmc[m.datetime.timestamp()] = (m.latitude, m.longitude)
    gpsd = {}
    for line in (NMEA / "gpsd/ais-nmea.log.chk").open():
        if line.startswith('{"class":"AIS"'):
            d = json.loads(line)
            if d["type"] in POSITION_TYPES:
                gpsd[(d["mmsi"], d["type"], d["lat"], d["lon"], d["second"])] = (d["lat"] / 600000, d["lon"] / 600000)
    n = 0
    for p, g in zip(log.positions, geolocate_reports(log.positions, own)):
        assert (g.mmsi, g.time_s) == (p.mmsi, p.time_s)
        if p.time_s not in rmc:
            continue
        own_ll = rmc[p.time_s]
        tgt_ll = gpsd[(p.mmsi, p.msg_type, round(p.lat_deg * 600000), round(p.lon_deg * 600000), p.second)]
        ref = Geodesic.WGS84.Inverse(*own_ll, *tgt_ll)
        assert g.range_m == pytest.approx(ref["s12"], abs=1e-6)
        assert abs(wrap180(g.azimuth_deg - ref["azi1"])) < 1e-9
        assert abs(wrap180(g.rel_bearing_deg - (ref["azi1"] - 123.0))) < 1e-9
        assert 10.0 < g.range_m < 50000.0   # (LIBERTAS lies 32 m away, moored alongside)
        n += 1
    assert n > 100
