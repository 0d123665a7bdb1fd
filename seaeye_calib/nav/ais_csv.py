"""AIS CSV exports (one row per position report) → ``records.NavLog``, the layout detected from the
header.

Layouts (columns are found by name, so their order does not matter):

* **DMA** — Danish Maritime Authority ``aisdk-YYYY-MM-DD.csv``; header starts with ``# Timestamp``:
  ``# Timestamp,Type of mobile,MMSI,Latitude,Longitude,Navigational status,ROT,SOG,COG,Heading,
  IMO,Callsign,Name,Ship type,Cargo type,Width,Length,…,A,B,C,D``. Timestamp ``dd/mm/YYYY
  HH:MM:SS`` UTC; navigational status as text; A/B/C/D are the antenna's distances to bow, stern,
  port and starboard (m). Rows whose "Type of mobile" is not ``Class A``/``Class B`` (base
  stations, AtoN, SAR aircraft) are ignored.
* **NOAA** — MarineCadastre ``AIS_YYYY_MM_DD.csv`` (2015–2023): ``MMSI,BaseDateTime,LAT,LON,SOG,
  COG,Heading,VesselName,IMO,CallSign,VesselType,Status,Length,Width,Draft,Cargo,TransceiverClass``;
  BaseDateTime ISO ``2021-06-21T00:00:07`` UTC; Heading 511 = not available; Length/Width in metres
  without antenna offsets. The 2024+ files use snake_case names (``mmsi, base_date_time, longitude,
  latitude, …``), read the same way.

A CSV row has no AIS "UTC second" field: its timestamp is both the receive and the fix time.
"Not available" values (SOG 102.3, COG 360, heading 511, lat 91, lon 181, empty cells) become NaN
or an ignored row. Bad rows are counted per kind like NMEA lines (``linereport``); a file whose
header matches no layout raises ``InputFileError`` naming the layouts expected.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import re
from typing import Iterable

from seaeye_calib.errors import InputFileError
from seaeye_calib.nav.linereport import LineReport
from seaeye_calib.nav.records import AisPosition, AisStatic, NavLog
from seaeye_calib.nav.timeutil import parse_iso_utc, plausible

NAN = math.nan

_DMA_STATUS = {"under way using engine": 0, "at anchor": 1, "not under command": 2,
               "restricted manoeuverability": 3, "restricted maneuverability": 3,
               "constrained by her draught": 4, "moored": 5, "aground": 6, "engaged in fishing": 7,
               "under way sailing": 8}

_COLUMNS = {  # our name -> accepted normalised header names
    "time": ("timestamp", "basedatetime"),
    "mmsi": ("mmsi",),
    "lat": ("latitude", "lat"),
    "lon": ("longitude", "lon"),
    "sog": ("sog",),
    "cog": ("cog",),
    "heading": ("heading",),
    "status": ("navigationalstatus", "status"),
    "mobile": ("typeofmobile",),
    "name": ("name", "vesselname"),
    "length": ("length",),
    "width": ("width",),
    "a": ("a",), "b": ("b",), "c": ("c",), "d": ("d",),
    "transceiver": ("transceiverclass", "transceiver"),
}
_REQUIRED = ("time", "mmsi", "lat", "lon")


class _RowError(Exception):
    def __init__(self, kind: str):
        super().__init__(kind)
        self.kind = kind


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def detect_layout(header: list[str]) -> tuple[str, dict[str, int]]:
    """("DMA" | "NOAA", column index by our name) for a header row; raises ``ValueError``."""
    names = [_norm(h) for h in header]
    index = {}
    for ours, accepted in _COLUMNS.items():
        for i, n in enumerate(names):
            if n in accepted:
                index[ours] = i
                break
    if "typeofmobile" in names and "timestamp" in names:
        layout = "DMA"
    elif "basedatetime" in names:
        layout = "NOAA"
    else:
        raise ValueError("header matches neither the DMA layout ('# Timestamp,Type of mobile,MMSI,Latitude,"
                         "Longitude,…') nor the NOAA layout ('MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,…')")
    missing = [c for c in _REQUIRED if c not in index]
    if missing:
        raise ValueError(f"{layout} header lacks column(s) {', '.join(missing)}")
    return layout, index


def _cell(row, index, key) -> str:
    i = index.get(key)
    if i is None or i >= len(row):
        return ""
    return row[i].strip()


def _num(text: str, lo: float, hi: float, na=None) -> float:
    if text == "":
        return NAN
    try:
        x = float(text)
    except ValueError:
        raise _RowError("malformed") from None
    if not math.isfinite(x):
        raise _RowError("malformed")
    if na is not None and x == na:
        return NAN
    if not lo <= x <= hi:
        return NAN
    return x


def _time(text: str, layout: str) -> float:
    try:
        if layout == "DMA":
            d = _dt.datetime.strptime(text, "%d/%m/%Y %H:%M:%S").replace(tzinfo=_dt.timezone.utc)
            t = d.timestamp()
        else:
            t = parse_iso_utc(text)
    except ValueError:
        raise _RowError("malformed") from None
    if not plausible(t):
        raise _RowError("bad_value")
    return t


def _dim(text: str) -> float:
    try:
        x = float(text) if text else 0.0
    except ValueError:
        return 0.0
    return x if math.isfinite(x) and 0.0 < x < 1000.0 else 0.0


def read_ais_csv(path: str | os.PathLike) -> NavLog:
    """Read one AIS CSV export. Raises ``InputFileError`` when the file cannot be read or its header
    matches no known layout; bad rows are counted, never raised."""
    path = os.fspath(path)
    try:
        with open(path, "r", encoding="utf-8", errors="replace", newline="") as f:
            return read_ais_csv_lines(f, name=path)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None


def read_ais_csv_files(paths: Iterable[str | os.PathLike]) -> NavLog:
    log = NavLog()
    for p in paths:
        log.extend(read_ais_csv(p))
    return log


def read_ais_csv_lines(lines: Iterable[str], name: str = "<input>") -> NavLog:
    """Read CSV text lines (see the module docstring)."""
    report = LineReport(name)
    log = NavLog(reports=[report])
    it = iter(lines)
    header = None
    n = 0
    for raw in it:
        n += 1
        if raw.strip():
            text = raw.lstrip("\ufeff").strip()
            if text.startswith("#"):
                text = text[1:].strip()
            header = next(csv.reader(io.StringIO(text)))
            break
        report.ignore("blank")
    if header is None:
        raise InputFileError(name, "empty file: expected an AIS CSV header")
    try:
        layout, index = detect_layout(header)
    except ValueError as e:
        raise InputFileError(name, str(e), line=n) from None
    report.ignore("header")
    statics: dict[int, AisStatic] = {}
    n_header = n
    reader = csv.reader(it)
    seen = 0  # physical lines after the header given an outcome so far
    while True:
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error:  # NUL bytes, runaway quotes: the physical line is lost
            _continuations(report, reader.line_num - seen - 1)
            seen = reader.line_num
            report.drop("malformed", n_header + reader.line_num)
            continue
        _continuations(report, reader.line_num - seen - 1)  # a quoted cell spanning lines
        seen = reader.line_num
        line_no = n_header + reader.line_num
        if not row or all(not c.strip() for c in row):
            report.ignore("blank")
            continue
        try:
            pos, st = _row(row, index, layout, f"{name}:{line_no}")
        except _RowError as e:
            report.drop(e.kind, line_no)
            continue
        except Exception:  # noqa: BLE001 — a reader never dies on content
            report.drop("malformed", line_no)
            continue
        if pos is None:
            report.ignore(st if isinstance(st, str) else "no position")
            continue
        report.use()
        log.positions.append(pos)
        if isinstance(st, AisStatic):
            statics[st.mmsi] = st
    n = n_header + reader.line_num
    report.lines = n
    log.statics.extend(statics.values())
    return log


def _continuations(report, k):
    if k > 0:
        report.ignore("continuation of a quoted cell", k)


def _row(row, index, layout, source):
    if len(row) < max(index[c] for c in _REQUIRED) + 1:
        raise _RowError("truncated")
    if layout == "DMA":
        mobile = _cell(row, index, "mobile").lower()
        if mobile not in ("class a", "class b"):
            return None, f"not a vessel ({mobile or 'empty'})"
    mmsi_t = _cell(row, index, "mmsi")
    if not mmsi_t.isdigit() or not 0 < int(mmsi_t) < 1_000_000_000:
        raise _RowError("malformed" if not mmsi_t.isdigit() else "bad_value")
    mmsi = int(mmsi_t)
    t = _time(_cell(row, index, "time"), layout)
    lat_t, lon_t = _cell(row, index, "lat"), _cell(row, index, "lon")
    try:
        lat, lon = float(lat_t), float(lon_t)
    except ValueError:
        raise _RowError("malformed") from None
    if lat == 91.0 or lon == 181.0 or (lat == 0.0 and lon == 0.0):
        return None, "no position"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise _RowError("bad_value")
    sog = _num(_cell(row, index, "sog"), 0.0, 102.2, na=102.3)
    cog = _num(_cell(row, index, "cog"), 0.0, 359.99, na=360.0)
    hdg = _num(_cell(row, index, "heading"), 0.0, 359.99, na=511.0)
    status_t = _cell(row, index, "status")
    if layout == "DMA":
        status = _DMA_STATUS.get(status_t.lower(), 15)
    else:
        status = int(status_t) if status_t.isdigit() and int(status_t) <= 15 else 15
    transceiver = _cell(row, index, "transceiver").upper()
    mobile = _cell(row, index, "mobile").lower()
    cls_b = transceiver == "B" or mobile == "class b"
    msg_type = 0
    pos = AisPosition(mmsi, t, t, lat, lon, sog, cog, hdg, msg_type, -1 if cls_b else status,
                      False, -1, source)
    a, b, c, d = (_dim(_cell(row, index, k)) for k in "abcd")
    length, width = _dim(_cell(row, index, "length")), _dim(_cell(row, index, "width"))
    st = None
    if a + b > 0 or length > 0:
        st = AisStatic(mmsi, t, a, b, c, d, 0, _cell(row, index, "name"), source,
                       length if length > 0 else NAN, width if width > 0 else NAN)
    return pos, st
