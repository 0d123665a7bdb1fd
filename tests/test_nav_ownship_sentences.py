"""Own-ship sentences (GGA, RMC, GLL, VTG, HDT, THS, ZDA) against pynmea2's parse of the same lines."""

from __future__ import annotations

import math

import pynmea2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA
from seaeye_calib.nav.framing import frame_line, nmea_checksum
from seaeye_calib.nav.nmea import read_nmea_lines
from seaeye_calib.nav import ownship_sentences as own

DATA = SHARED_DATA


def nmea(body: str) -> str:
    return f"${body}*{nmea_checksum(body.encode()):02X}"


def parse(line: str):
    fr = frame_line(line.encode())
    return own.PARSERS[fr.address[2:]](fr.fields)


def _real_own_lines():
    lines = []
    for name in ("nmea/gpsd/ais-nmea.log", "nmea/pyais/mixed.txt"):
        p = DATA / name
        if p.exists():
            lines += [x for x in p.read_text().splitlines() if x[3:6] in ("GGA", "RMC", "GLL", "VTG")]
    return lines


REAL = _real_own_lines()


@pytest.mark.skipif(not REAL, reason="shared reference data not found")
def test_real_gps_sentences_equal_pynmea2():
    n = 0
    for line in REAL:
        ref = pynmea2.parse(line)
        ours = parse(line)
        kind = line[3:6]
        if kind in ("GGA", "RMC", "GLL"):
            assert isinstance(ours, own.PositionSentence)
            assert ours.lat_deg == pytest.approx(ref.latitude, abs=1e-12)
            assert ours.lon_deg == pytest.approx(ref.longitude, abs=1e-12)
            ts = ref.timestamp
            assert ours.tod_s == pytest.approx(ts.hour * 3600 + ts.minute * 60 + ts.second + ts.microsecond * 1e-6)
            if kind == "RMC":
                assert ours.date_s + ours.tod_s == pytest.approx(ref.datetime.timestamp())
                assert ours.sog_kn == pytest.approx(ref.spd_over_grnd)
            if kind == "GGA":
                assert ours.hdop == pytest.approx(float(ref.horizontal_dil))
        else:
            assert ours.sog_kn == pytest.approx(float(ref.spd_over_grnd_kts))
            assert math.isnan(ours.cog_deg) == (ref.true_track is None)
        n += 1
    assert n > 600


@settings(max_examples=200, deadline=None)
@given(st.floats(-89.999, 89.999), st.floats(-179.999, 179.999), st.integers(0, 86399),
       st.floats(0, 359.9), st.floats(0, 40))
def test_synthetic_sentences_equal_pynmea2(lat, lon, tod, cog, sog):
    from seaeye_calib.nav.synth import own_ship_sentences
    t = 1591000000 - (1591000000 % 86400) + tod
    for line in own_ship_sentences(lat, lon, cog, sog, cog, t):
        ref = pynmea2.parse(line)
        ours = parse(line)
        if isinstance(ours, own.PositionSentence):
            assert ours.lat_deg == pytest.approx(ref.latitude, abs=1e-12)
            assert ours.lon_deg == pytest.approx(ref.longitude, abs=1e-12)
            assert abs(ours.lat_deg - lat) < 1e-6 and abs(ours.lon_deg - lon) < 1e-6
            if ours.kind == "RMC":
                assert ours.date_s + ours.tod_s == ref.datetime.timestamp() == t
        elif isinstance(ours, own.HeadingSentence):
            assert ours.heading_deg == pytest.approx(float(ref.heading) % 360.0)
        else:
            assert ours.cog_deg == pytest.approx(float(ref.true_track) % 360.0)


def test_heading_zda_and_ths_against_pynmea2():
    for body in ("HEHDT,359.9,T", "HEHDT,0.0,T", "INHDT,180.25,T"):
        assert parse(nmea(body)).heading_deg == pytest.approx(float(pynmea2.parse(nmea(body)).heading))
    assert parse(nmea("INTHS,77.52,A")).heading_deg == 77.52   # pynmea2 has no THS
    assert isinstance(parse(nmea("INTHS,77.52,V")), own.Ignored)
    line = nmea("GPZDA,201530.00,04,07,2002,00,00")
    assert parse(line).time_s == pynmea2.parse(line).datetime.timestamp()


@pytest.mark.parametrize("body, expect", [
    ("GPGGA,213950.00,5250.53669,N,00542.34920,E,0,09,1.03,-6.0,M,45.8,M,,", own.Ignored),   # no fix
    ("GPRMC,213950.00,V,5250.53669,N,00542.34920,E,0.020,,070420,,,N", own.Ignored),       # void
    ("GPGLL,5250.53669,N,00542.34920,E,213950.00,V,N", own.Ignored),
    ("GPGGA,213950.00,,,,,1,09,1.03,-6.0,M,45.8,M,,", own.Ignored),                        # no position
    ("GPGGA,213950.00,5250.53669,N", "truncated"),
    ("GPGGA,213950.00,9250.53669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,", "bad_value"),
    ("GPGGA,213950.00,5260.53669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,", "bad_value"),
    ("GPGGA,213950.00,525.053669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,", "malformed"),
    ("GPGGA,213950.00,5250.53669,Q,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,", "malformed"),
    ("GPGGA,253950.00,5250.53669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,", "bad_value"),
    ("GPRMC,213950.00,A,5250.53669,N,00542.34920,E,0.020,,320420,,,A", "bad_value"),
    ("HEHDT,abc,T", "malformed"),
    ("HEHDT,400,T", "bad_value"),
])
def test_edge_cases(body, expect):
    if isinstance(expect, str):
        with pytest.raises(own.SentenceError) as e:
            parse(nmea(body))
        assert e.value.kind == expect
    else:
        assert isinstance(parse(nmea(body)), expect)


def test_south_west_and_reader_counts():
    lines = [nmea("GPRMC,120000.00,A,3355.12000,S,01825.50000,W,5.0,270.0,010620,,,A"),
             nmea("GPGGA,213950.00,5250.53669,N,00542.34920,E,0,09,1.03,-6.0,M,45.8,M,,"),
             nmea("GPGSV,3,1,10,03,39,230,23,08,31,170,31,10,08,058,31,11,65,149,31")]
    log = read_nmea_lines([x.encode() for x in lines])
    (f,) = log.own_fixes
    assert f.lat_deg == pytest.approx(-(33 + 55.12 / 60)) and f.lon_deg == pytest.approx(-(18 + 25.5 / 60))
    rep = log.reports[0]
    assert rep.used == 1 and sum(rep.ignored.values()) == 2 and rep.balanced
