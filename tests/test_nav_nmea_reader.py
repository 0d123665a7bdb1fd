"""The NMEA reader on hand-made lines: time sources, fix times, multipart assembly, counters."""

from __future__ import annotations

import math
from datetime import datetime, timezone

import pytest
from pyais.encode import encode_dict

from seaeye_calib.nav.framing import FramingError, frame_line, nmea_checksum
from seaeye_calib.nav.nmea import read_nmea, read_nmea_lines
from seaeye_calib.nav.timeutil import fix_time_from_second, format_iso_utc, parse_iso_utc, time_of_day_near

T0 = datetime(2020, 6, 1, 10, 0, 0, tzinfo=timezone.utc).timestamp()  # 1591005600


def tag(body: str) -> str:
    return f"\\{body}*{nmea_checksum(body.encode()):02X}\\"


def nmea(body: str, start: str = "$") -> str:
    return f"{start}{body}*{nmea_checksum(body.encode()):02X}"


def ais(**fields) -> list[str]:
    fields.setdefault("type", 1)
    return encode_dict(fields, talker_id="AI", sentence_type="VDM")


POS = dict(mmsi=244660274, lat=52.85, lon=5.70, speed=12.3, course=45.0, heading=44, accuracy=1)


def read(lines, **kw):
    log = read_nmea_lines([x.encode() if isinstance(x, str) else x for x in lines], **kw)
    assert log.reports[0].balanced, log.reports[0].summary_line()
    return log


# ------------------------------------------------------------------------------------ timeutil

def test_iso_round_trip_and_fix_time_rule():
    assert parse_iso_utc("2020-06-01T10:00:00.040Z") == pytest.approx(T0 + 0.04, abs=1e-9)
    assert parse_iso_utc("2020-06-01 10:00:00.040") == pytest.approx(T0 + 0.04, abs=1e-9)
    assert parse_iso_utc("2020-06-01T12:00:00+02:00") == T0
    assert format_iso_utc(T0 + 0.04) == "2020-06-01T10:00:00.040Z"
    # receive 10:00:00.4; reports of second 0, 59, 30 were fixed at 10:00:00, 09:59:59, 09:59:30
    assert fix_time_from_second(T0 + 0.4, 0) == T0
    assert fix_time_from_second(T0 + 0.4, 59) == T0 - 1
    assert fix_time_from_second(T0 + 0.4, 30) == T0 - 30
    assert fix_time_from_second(T0 + 0.4, 1) == T0 - 59    # never after the receive time
    for s in (60, 61, 62, 63, None):
        assert fix_time_from_second(T0 + 0.4, s) == T0 + 0.4
    # time of day joined to the nearest day, across midnight
    midnight = T0 - 10 * 3600
    assert time_of_day_near(23 * 3600 + 59 * 60 + 59, midnight + 2.0) == midnight - 1.0
    assert time_of_day_near(1.0, midnight - 2.0) == midnight + 1.0


# ------------------------------------------------------------------------------------- framing

def test_framing_time_sources():
    s = ais(second=59, **POS)[0]
    assert frame_line(f"{tag('c:1591005600.040,s:rx1')}{s}".encode()).rx_time_s == pytest.approx(T0 + 0.04)
    assert frame_line(f"{tag('c:1591005600040')}{s}".encode()).rx_time_s == pytest.approx(T0 + 0.04)  # ms
    assert frame_line(f"2020-06-01T10:00:00.040Z {s}".encode()).rx_time_s == pytest.approx(T0 + 0.04)
    assert frame_line(f"1591005600.04 {s}".encode()).rx_time_s == pytest.approx(T0 + 0.04)
    assert frame_line(f"{s},b003669794,1591005600".encode()).rx_time_s == T0
    fr = frame_line(s.encode())
    assert math.isnan(fr.rx_time_s) and not fr.bad_tag_block and fr.address == b"AIVDM"


@pytest.mark.parametrize("line, kind", [
    ("!AIVDM,1,1,,A,13aDp<PP000IwSlN?Wm@0?wN2<1T,0*28", "bad_checksum"),
    ("!AIVDM,1,1,,A,13aDp<PP000IwSlN?Wm@0?wN2<1T,0", "no_checksum"),
    ("!AIVDM,1,1,,A,13aDp<PP000IwSlN?Wm@0?wN2<1T,0*2", "malformed"),
    ("!AIVDM,1,1,,B,13aDp<PP000IwSlN?Wm@0?wN2<1T,0*29junk", "malformed"),
    ("IamNotAnAisMessage1111", "malformed"),
    ("yesterday !AIVDM,1,1,,B,13aDp<PP000IwSlN?Wm@0?wN2<1T,0*29", "malformed"),
    ("\\c:1591005600*44!AIVDM,1,1,,B,13aDp<PP000IwSlN?Wm@0?wN2<1T,0*29", "malformed"),
    ("$GP\xe9GA,1*00", "malformed"),
])
def test_framing_rejects(line, kind):
    with pytest.raises(FramingError) as e:
        frame_line(line.encode("latin-1"))
    assert e.value.kind == kind


@pytest.mark.parametrize("tagtext", ["c:1591005600*00", "c:1591005600", "c:12415440354*A", "c:abc*00",
                                     "g:1-x-3,c:1591005600*00"])
def test_bad_tag_block_keeps_the_sentence_without_its_time(tagtext):
    if tagtext.endswith("*00"):
        body = tagtext[:-3]
        good = f"{nmea_checksum(body.encode()):02X}"
        tagtext = body + "*" + ("00" if good != "00" else "01")
    if tagtext == "g:1-x-3,c:1591005600*00":
        tagtext = tag("g:1-x-3,c:1591005600").strip("\\")  # valid checksum, bad group field
    if tagtext == "c:12415440354*A":
        tagtext = tag("c:12415440354").strip("\\")  # valid checksum, year 2363
    fr = frame_line(f"\\{tagtext}\\{ais(second=0, **POS)[0]}".encode())
    assert fr.bad_tag_block and math.isnan(fr.rx_time_s)


# ----------------------------------------------------------------------------------- fix times

def test_fix_time_from_tag_receive_time_and_report_second():
    lines = [tag(f"c:{T0 + 0.8:.3f}") + ais(second=59, **POS)[0],
             tag(f"c:{T0 + 30.2:.3f}") + ais(second=29, **POS)[0],
             tag(f"c:{T0 + 60.3:.3f}") + ais(second=60, **POS)[0]]   # 60 = second not available
    log = read(lines)
    assert [p.time_s for p in log.positions] == [T0 - 1, T0 + 29, T0 + 60.3]
    assert [p.rx_time_s for p in log.positions] == pytest.approx([T0 + 0.8, T0 + 30.2, T0 + 60.3])
    assert log.reports[0].used == 3


def test_out_of_order_lines_are_counted_and_kept():
    lines = [tag(f"c:{T0 + 10:.1f}") + ais(second=9, **POS)[0],
             tag(f"c:{T0 + 5:.1f}") + ais(second=4, **POS)[0],
             tag(f"c:{T0 + 12:.1f}") + ais(second=11, **POS)[0]]
    log = read(lines)
    rep = log.reports[0]
    assert rep.problems["out_of_order"] == 1 and rep.first_lines["out_of_order"] == [2]
    assert len(log.positions) == 3 and rep.used == 3 and rep.dropped == 0


def test_plain_serial_stream_takes_its_clock_from_gps_sentences():
    # like gpsd's ais-nmea.log: no TAG blocks; GGA before the first RMC; AIS between GPS epochs
    gga = lambda hms: nmea(f"GPGGA,{hms},5250.53669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,")
    rmc = lambda hms: nmea(f"GPRMC,{hms},A,5250.53669,N,00542.34920,E,0.02,,010620,,,A")
    lines = [ais(second=59, **POS)[0],             # before any clock: bounded by the next GPS time
             gga("100000.00"), rmc("100000.00"),
             ais(second=0, **POS)[0],              # between 10:00:00 and 10:00:01
             nmea("HEHDT,123.4,T"),
             gga("100001.00"), rmc("100001.00"),
             ais(second=1, **POS)[0]]              # after the last clock: 10:00:01 + at most 1 s
    log = read(lines)
    assert [p.time_s for p in log.positions] == [T0 - 1, T0, T0 + 1]
    assert sorted({f.time_s for f in log.own_fixes}) == [T0, T0 + 1]
    (h,) = log.own_headings
    assert h.time_s == T0 + 0.5 and h.heading_deg == pytest.approx(123.4)
    assert log.reports[0].used == 8



def test_a_gps_gap_still_bounds_the_fix_time_from_above():
    """A plain serial capture with 7 s between GPS epochs (more than ``max_bracket_s``): an AIS
    report received in the gap, stating second 4 or 6, was made at 10:00:04 / :06 — the later GPS
    line still bounds the receive time from above. (lo + 1 s as the bound put them a minute early,
    found on gpsd's ais-nmea.log with a 7 s dropout cut into it.) With a minute or more between the
    epochs the report's second no longer names one time, and the earlier epoch + 1 s bounds it."""
    rmc = lambda hms: nmea(f"GPRMC,{hms},A,5250.53669,N,00542.34920,E,0.02,,010620,,,A")
    log = read([rmc("100000.00"), ais(second=4, **POS)[0], ais(second=6, **POS)[0], rmc("100007.00")])
    assert [p.time_s for p in log.positions] == [T0 + 4, T0 + 6]
    assert [p.rx_time_s for p in log.positions] == [T0, T0]
    log = read([rmc("100000.00"), ais(second=0, **POS)[0], rmc("100100.00")])
    assert [p.time_s for p in log.positions] == [T0]

def test_gga_alone_gets_its_date_from_the_receive_time_across_midnight():
    midnight = T0 - 10 * 3600
    lines = [f"{format_iso_utc(midnight + 0.2)} " + nmea("GPGGA,235959.80,5250.5,N,00542.3,E,1,09,1.0,1.0,M,45.8,M,,"),
             f"{format_iso_utc(midnight + 0.3)} " + nmea("GPGGA,000000.20,5250.5,N,00542.3,E,1,09,1.0,1.0,M,45.8,M,,")]
    log = read(lines)
    assert [f.time_s for f in log.own_fixes] == pytest.approx([midnight - 0.2, midnight + 0.2])



def test_gga_without_a_receive_time_takes_the_date_that_fits_its_place_in_the_file():
    """GGA has no date. After one dated RMC, a GGA-only stretch of a day keeps that date, each GGA
    taking it from the one before (from the RMC alone, 12:00:11 after 00:00:10 went to the previous
    day); a GGA between two dated lines takes the date that puts it between them in time."""
    rmc = lambda hms: nmea(f"GPRMC,{hms},A,5250.53669,N,00542.34920,E,0.02,,070420,,,A")
    gga = lambda hms: nmea(f"GPGGA,{hms},5250.53669,N,00542.34920,E,1,09,1.03,-6.0,M,45.8,M,,")
    day = datetime(2020, 4, 7, tzinfo=timezone.utc).timestamp()
    log = read([rmc("000010.00")] + [gga(f"{hh}0011.00") for hh in ("06", "11", "12", "18", "23")])
    assert [f.time_s - day for f in log.own_fixes if f.kind == "GGA"] == [h * 3600 + 11 for h in (6, 11, 12, 18, 23)]
    log = read([rmc("000010.00"), gga("123009.00"), rmc("123010.00")])
    (g,) = [f for f in log.own_fixes if f.kind == "GGA"]
    assert g.time_s - day == 12 * 3600 + 30 * 60 + 9 and log.reports[0].n_problems == 0

def test_records_without_any_time_are_kept_and_flagged():
    log = read([ais(second=10, **POS)[0]])
    (p,) = log.positions
    assert math.isnan(p.time_s) and log.reports[0].problems["no_time"] == 1 and log.reports[0].used == 1


def test_vdo_is_own_ship_not_a_target():
    s = encode_dict(dict(type=1, second=0, **POS), talker_id="AI", sentence_type="VDO")[0]
    log = read([tag(f"c:{T0 + 0.5}") + s])
    assert log.positions == [] and len(log.own_fixes) == 1 and log.own_fixes[0].kind == "VDO"
    assert log.own_fixes[0].time_s == T0 and log.own_headings[0].heading_deg == 44


# ------------------------------------------------------------------------------------ multipart

STATIC5 = dict(type=5, mmsi=244660274, shipname="SEA ENTERPRISE", to_bow=13, to_stern=15, to_port=1, to_starboard=6)


def test_multipart_assembled_with_lines_between_and_times_of_first_part():
    p1, p2 = encode_dict(STATIC5, talker_id="AI", sentence_type="VDM", seq_id=3)
    other = ais(second=0, **POS)[0]
    log = read([tag(f"c:{T0}") + p1, tag(f"c:{T0 + 0.1}") + other, p2])
    (st,) = log.statics
    assert (st.to_bow_m, st.to_stern_m, st.to_port_m, st.to_starboard_m, st.name) == (13, 15, 1, 6, "SEA ENTERPRISE")
    assert st.rx_time_s == T0
    assert log.reports[0].used == 3


def test_multipart_by_tag_group_even_with_different_sequence_ids():
    p1, p2 = encode_dict(STATIC5, talker_id="AI", sentence_type="VDM", seq_id=3)
    p2 = p2.replace(",2,2,3,", ",2,2,4,")
    p2 = p2[:p2.rindex("*") + 1] + f"{nmea_checksum(p2[1:p2.rindex('*')].encode()):02X}"
    log = read([tag(f"g:1-2-77,c:{T0}") + p1, tag("g:2-2-77") + p2])
    assert len(log.statics) == 1



def test_a_tag_group_id_is_its_station_s_own():
    """Two stations send a 2-part type 5 each under the same TAG group id, interleaved: each part
    goes to its station's group (part 1 of one station was joined to part 2 of the other, and a
    message lost); a later part without s: (NMEA 4.0 allows it) still joins the one pending group."""
    a1, a2 = encode_dict(STATIC5, talker_id="AI", sentence_type="VDM", seq_id=3)
    b1, b2 = encode_dict({**STATIC5, "mmsi": 219005012, "shipname": "ROSINANTE", "to_bow": 9}, talker_id="AI",
                         sentence_type="VDM", seq_id=5)
    log = read([tag(f"g:1-2-7,s:rA,c:{T0}") + a1, tag(f"g:1-2-7,s:rB,c:{T0}") + b1,
                tag(f"g:2-2-7,s:rA,c:{T0}") + a2, tag(f"g:2-2-7,s:rB,c:{T0}") + b2])
    assert sorted((st.mmsi, st.name, st.to_bow_m) for st in log.statics) == [
        (219005012, "ROSINANTE", 9), (244660274, "SEA ENTERPRISE", 13)]
    assert log.reports[0].used == 4
    log = read([tag(f"g:1-2-8,s:rA,c:{T0}") + a1, tag("g:2-2-8") + a2])
    assert [st.name for st in log.statics] == ["SEA ENTERPRISE"]

def test_incomplete_multipart_counts_every_fragment_line():
    p1, p2 = encode_dict(STATIC5, talker_id="AI", sentence_type="VDM", seq_id=3)
    log = read([p1, p1, p2, p2])   # second p1 restarts the group: first p1 incomplete; last p2 orphaned
    rep = log.reports[0]
    assert rep.problems["incomplete_multipart"] == 2 and rep.first_lines["incomplete_multipart"] == [1, 4]
    assert len(log.statics) == 1 and rep.used == 2


def test_truncated_payload_is_counted_not_decoded_as_garbage():
    full = ais(second=0, **POS)[0]
    payload = full.split(",")[5]
    short = f"AIVDM,1,1,,A,{payload[:20]},0"
    log = read([nmea(short, "!")])
    assert log.positions == [] and log.reports[0].problems["truncated"] == 1
    log = read([nmea("AIVDM,1,1,,A,,0", "!")])
    assert log.reports[0].problems["empty_payload"] == 1



@pytest.mark.parametrize("payload", ["H", "H3", "H3KLe"])
@pytest.mark.parametrize("timed", [True, False])
def test_a_type_24_too_short_for_its_part_number_is_truncated(payload, timed):
    """A type 24 payload that ends before its part number (pyais gives partno None, and for "H"
    no MMSI) is dropped as truncated — not read as a static of a made-up MMSI, and not a crash
    of the second pass, which finishes the records of a serial capture's untimed lines."""
    line = nmea(f"AIVDM,1,1,,A,{payload},0", "!")
    rmc = lambda hms: nmea(f"GPRMC,{hms},A,5250.53669,N,00542.34920,E,0.02,,010620,,,A")
    lines = [tag(f"c:{T0}") + line] if timed else [rmc("100000.00"), line, rmc("100001.00")]
    log = read(lines)
    assert log.statics == [] and log.reports[0].problems["truncated"] == 1

def test_position_not_available_is_ignored_not_bad():
    log = read([tag(f"c:{T0}") + ais(second=0, **{**POS, "lat": 91.0, "lon": 181.0})[0]])
    assert log.positions == [] and log.reports[0].n_problems == 0 and sum(log.reports[0].ignored.values()) == 1


def test_unreadable_file_is_an_input_file_error(tmp_path):
    from seaeye_calib.errors import InputFileError
    with pytest.raises(InputFileError, match="cannot read"):
        read_nmea(tmp_path / "missing.log")
