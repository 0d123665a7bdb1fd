"""AIS CSV exports: the DMA and NOAA layouts as documented, layout detection, bad rows counted."""

from __future__ import annotations

import csv
import io
import math
from datetime import datetime, timezone

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from seaeye_calib.errors import InputFileError
from seaeye_calib.nav.ais_csv import read_ais_csv, read_ais_csv_lines

DMA_HEADER = ("# Timestamp,Type of mobile,MMSI,Latitude,Longitude,Navigational status,ROT,SOG,COG,Heading,IMO,"
              "Callsign,Name,Ship type,Cargo type,Width,Length,Type of position fixing device,Draught,Destination,"
              "ETA,Data source type,A,B,C,D")
NOAA_HEADER = ("MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,VesselName,IMO,CallSign,VesselType,Status,Length,Width,"
               "Draft,Cargo,TransceiverClass")
NOAA24_HEADER = ("mmsi,base_date_time,longitude,latitude,sog,cog,heading,vessel_name,imo,call_sign,vessel_type,"
                 "status,length,width,draft,cargo,transceiver")

DMA_ROWS = [
    "01/06/2020 10:00:07,Class A,219000001,55.676100,12.568300,Under way using engine,0.0,12.3,45.1,44,"
    "IMO9000001,OXAB2,\"NORDIC, STAR\",Cargo,,20,120,GPS,7.5,COPENHAGEN,02/06/2020 08:00:00,AIS,90,30,8,12",
    "01/06/2020 10:03:00,Class A,219000002,55.600000,12.500000,At anchor,,0.0,,511,Unknown,,,Tanker,,,,GPS,,,,AIS,,,,",
    "01/06/2020 10:00:10,Base Station,2190047,55.700000,12.600000,Unknown value,,,,,,,,,,,,Surveyed,,,,AIS,,,,",
    "01/06/2020 10:00:11,Class B,219000003,91.000000,181.000000,Unknown value,,,,,,,,,,,,GPS,,,,AIS,,,,",
    "01/06/2020 10:00:12,Class B,219000004,55.5,12.4,Unknown value,,102.3,360.0,511,,,,,,,,GPS,,,,AIS,,,,",
    "31/02/2020 10:00:13,Class A,219000005,55.5,12.4,Moored,,0.0,,,,,,,,,,GPS,,,,AIS,,,,",          # no such date
    "01/06/2020 10:00:14,Class A,notanmmsi,55.5,12.4,Moored,,0.0,,,,,,,,,,GPS,,,,AIS,,,,",
    "01/06/2020 10:00:15,Class A,219000006,95.5,12.4,Moored,,0.0,,,,,,,,,,GPS,,,,AIS,,,,",
    "01/06/2020 10:00:16,Class A",
]


def t_utc(*args):
    return datetime(*args, tzinfo=timezone.utc).timestamp()


def test_dma_layout_rows_statics_and_counts():
    log = read_ais_csv_lines(io.StringIO("\n".join([DMA_HEADER] + DMA_ROWS) + "\n"))
    rep = log.reports[0]
    assert rep.balanced and rep.lines == 1 + len(DMA_ROWS)
    assert rep.used == 3
    assert rep.problems == {"malformed": 2, "bad_value": 1, "truncated": 1}
    assert rep.first_lines["malformed"] == [7, 8] and rep.first_lines["truncated"] == [10]
    p1, p2, p4 = log.positions
    assert (p1.mmsi, p1.time_s, p1.lat_deg, p1.lon_deg, p1.sog_kn, p1.cog_deg, p1.heading_deg, p1.nav_status) == \
        (219000001, t_utc(2020, 6, 1, 10, 0, 7), 55.6761, 12.5683, 12.3, 45.1, 44.0, 0)
    assert p2.nav_status == 1 and p2.stationary and math.isnan(p2.cog_deg) and math.isnan(p2.heading_deg)
    assert math.isnan(p4.sog_kn) and math.isnan(p4.cog_deg) and p4.nav_status == -1   # class B
    (st1,) = [s for s in log.statics if s.mmsi == 219000001]
    assert (st1.to_bow_m, st1.to_stern_m, st1.to_port_m, st1.to_starboard_m) == (90, 30, 8, 12)
    assert st1.name == "NORDIC, STAR" and st1.has_dimensions


@pytest.mark.parametrize("header, row", [
    (NOAA_HEADER, "367000001,2021-06-21T00:00:07,40.684540,-74.072132,5.1,34.9,511,MISS LIBERTY,IMO1,WDA,60,0,"
                  "40,9,2.1,0,A"),
    (NOAA24_HEADER, "367000001,2021-06-21 00:00:07,-74.072132,40.684540,5.1,34.9,511,MISS LIBERTY,IMO1,WDA,60,0,"
                    "40,9,2.1,0,A"),
])
def test_noaa_layouts(header, row):
    log = read_ais_csv_lines(io.StringIO(header + "\n" + row + "\n"))
    (p,) = log.positions
    assert (p.mmsi, p.time_s, p.lat_deg, p.lon_deg, p.sog_kn, p.cog_deg) == \
        (367000001, t_utc(2021, 6, 21, 0, 0, 7), 40.68454, -74.072132, 5.1, 34.9)
    assert math.isnan(p.heading_deg) and p.nav_status == 0
    (s,) = log.statics
    assert not s.has_dimensions and s.length_m == 40 and s.beam_m == 9


def test_unknown_header_is_an_input_file_error(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("time,id,y,x\n1,2,3,4\n")
    with pytest.raises(InputFileError, match="neither the DMA layout"):
        read_ais_csv(f)


def test_quoted_cell_spanning_lines_keeps_the_accounting(tmp_path):
    row = DMA_ROWS[0].replace('"NORDIC, STAR"', '"NORDIC\nSTAR"')
    log = read_ais_csv_lines(io.StringIO(DMA_HEADER + "\n" + row + "\n"))
    assert log.reports[0].balanced and log.reports[0].lines == 3 and len(log.positions) == 1


_cells = st.one_of(st.text(max_size=12), st.floats(allow_nan=True).map(str), st.integers().map(str),
                   st.sampled_from(["91", "181", "511", "102.3", "360", "", "Class A", "Class B", "At anchor",
                                    "01/06/2020 10:00:07", "2021-06-21T00:00:07", '"', "\x00"]))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([DMA_HEADER, NOAA_HEADER, NOAA24_HEADER]),
       st.lists(st.lists(_cells, max_size=28), max_size=15))
def test_random_rows_never_raise_and_every_row_is_accounted(header, rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow(r)
    text = header + "\n" + buf.getvalue()
    log = read_ais_csv_lines(io.StringIO(text, newline=""))
    rep = log.reports[0]
    assert rep.balanced, rep.summary_line()
    assert rep.lines == len(io.StringIO(text, newline="").readlines())  # \r, \n and \r\n end lines
    for p in log.positions:
        assert -90 <= p.lat_deg <= 90 and -180 <= p.lon_deg <= 180 and math.isfinite(p.time_s)
