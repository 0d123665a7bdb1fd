"""Own-ship NMEA 0183 sentences: GGA, RMC, GLL (position), HDT, THS (true heading), VTG (course and
speed over ground), ZDA (date and time).

Each parser takes the data fields of a checked sentence (``framing.Framed.fields``, bytes) and
returns one of the small records below, or an ``Ignored(reason)`` when the sentence is valid but
says "no fix" / "invalid". Malformed or out-of-range fields raise ``SentenceError(kind)`` with a
``linereport`` problem kind.

Times: GGA/GLL give only the UTC time of day (``tod_s``, seconds since midnight); RMC adds the date
(``date_s``, UNIX time of that midnight); ZDA gives both. HDT/THS/VTG carry no time: the reader
stamps them with their receive time. Latitude/longitude fields ``ddmm.mmmm``/``dddmm.mmmm`` become
signed degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from seaeye_calib.nav.timeutil import date_ymd, parse_ddmmyy, parse_hhmmss

NAN = math.nan


class SentenceError(Exception):
    def __init__(self, kind: str, detail: str = ""):
        super().__init__(detail or kind)
        self.kind = kind


@dataclass(slots=True)
class Ignored:
    reason: str


@dataclass(slots=True)
class PositionSentence:
    kind: str
    tod_s: float
    date_s: float     # NaN unless the sentence has a date (RMC)
    lat_deg: float
    lon_deg: float
    hdop: float = NAN
    cog_deg: float = NAN
    sog_kn: float = NAN


@dataclass(slots=True)
class HeadingSentence:
    kind: str
    heading_deg: float


@dataclass(slots=True)
class CourseSentence:
    kind: str
    cog_deg: float
    sog_kn: float


@dataclass(slots=True)
class ClockSentence:
    kind: str
    time_s: float


def _f(fields, i) -> str:
    try:
        return fields[i].decode("ascii")
    except IndexError:
        raise SentenceError("truncated", f"field {i + 1} missing") from None


def _need(fields, n):
    if len(fields) < n:
        raise SentenceError("truncated", f"{len(fields)} fields, expected at least {n}")


def _float(text: str, what: str, lo: float, hi: float) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SentenceError("malformed", f"{what} {text!r} is not a number") from None
    if not (lo <= x <= hi):
        raise SentenceError("bad_value", f"{what} {x} outside [{lo}, {hi}]")
    return x


def _opt_float(text: str, what: str, lo: float, hi: float) -> float:
    return NAN if text == "" else _float(text, what, lo, hi)


def _angle(text: str, hemi: str, deg_digits: int, limit: float, pos: str, neg: str) -> float:
    dot = text.find(".")
    int_len = dot if dot >= 0 else len(text)
    if int_len != deg_digits + 2 or not text[:int_len].isdigit():
        raise SentenceError("malformed", f"coordinate {text!r} is not {'d' * deg_digits}mm.mmm")
    deg = int(text[:deg_digits])
    minutes = _float(text[deg_digits:], "minutes", 0.0, 60.0)
    if minutes >= 60.0:
        raise SentenceError("bad_value", f"minutes {minutes} ≥ 60")
    value = deg + minutes / 60.0
    if value > limit:
        raise SentenceError("bad_value", f"coordinate {value} beyond {limit}")
    if hemi == pos:
        return value
    if hemi == neg:
        return -value
    raise SentenceError("malformed", f"hemisphere {hemi!r}")


def _latlon(fields, i):
    lat_t, ns, lon_t, ew = _f(fields, i), _f(fields, i + 1), _f(fields, i + 2), _f(fields, i + 3)
    if lat_t == "" or lon_t == "":
        return None
    return _angle(lat_t, ns, 2, 90.0, "N", "S"), _angle(lon_t, ew, 3, 180.0, "E", "W")


def _tod(text: str) -> float:
    try:
        return parse_hhmmss(text)
    except ValueError as e:
        raise SentenceError("malformed" if len(text) < 6 or not text[:6].isdigit() else "bad_value",
                            str(e)) from None


def parse_gga(fields):
    _need(fields, 8)
    quality = _f(fields, 5)
    if quality in ("", "0"):
        return Ignored("own ship: no fix (GGA quality 0)")
    if not quality.isdigit():
        raise SentenceError("malformed", f"GGA quality {quality!r}")
    if quality == "6" or quality == "7" or quality == "8":
        return Ignored("own ship: estimated/manual/simulated fix (GGA quality 6-8)")
    tod = _tod(_f(fields, 0))
    ll = _latlon(fields, 1)
    if ll is None:
        return Ignored("own ship: no position")
    hdop = _opt_float(_f(fields, 7), "HDOP", 0.0, 99.99)
    return PositionSentence("GGA", tod, NAN, ll[0], ll[1], hdop=hdop)


def parse_rmc(fields):
    _need(fields, 9)
    status = _f(fields, 1)
    if status != "A":
        if status == "V":
            return Ignored("own ship: no fix (RMC status V)")
        raise SentenceError("malformed", f"RMC status {status!r}")
    if len(fields) >= 12 and fields[11][:1] in (b"N", b"E", b"M", b"S"):
        return Ignored("own ship: RMC mode not autonomous/differential")
    tod = _tod(_f(fields, 0))
    ll = _latlon(fields, 2)
    if ll is None:
        return Ignored("own ship: no position")
    sog = _opt_float(_f(fields, 6), "SOG", 0.0, 200.0)
    cog = _opt_float(_f(fields, 7), "COG", 0.0, 360.0)
    try:
        date = parse_ddmmyy(_f(fields, 8))
    except ValueError as e:
        raise SentenceError("bad_value" if _f(fields, 8).isdigit() else "malformed", str(e)) from None
    return PositionSentence("RMC", tod, date, ll[0], ll[1], cog_deg=cog % 360.0, sog_kn=sog)


def parse_gll(fields):
    _need(fields, 6)
    if _f(fields, 5) != "A":
        return Ignored("own ship: no fix (GLL status V)")
    if len(fields) >= 7 and fields[6][:1] in (b"N", b"E", b"M", b"S"):
        return Ignored("own ship: GLL mode not autonomous/differential")
    ll = _latlon(fields, 0)
    if ll is None:
        return Ignored("own ship: no position")
    return PositionSentence("GLL", _tod(_f(fields, 4)), NAN, ll[0], ll[1])


def parse_hdt(fields):
    _need(fields, 1)
    text = _f(fields, 0)
    if text == "":
        return Ignored("own ship: empty heading")
    return HeadingSentence("HDT", _float(text, "heading", 0.0, 360.0) % 360.0)


def parse_ths(fields):
    _need(fields, 2)
    text, mode = _f(fields, 0), _f(fields, 1)
    if mode not in ("A", "E"):
        if mode in ("M", "S", "V"):
            return Ignored("own ship: THS heading not valid (mode M/S/V)")
        raise SentenceError("malformed", f"THS mode {mode!r}")
    if text == "":
        return Ignored("own ship: empty heading")
    return HeadingSentence("THS", _float(text, "heading", 0.0, 360.0) % 360.0)


def parse_vtg(fields):
    _need(fields, 7)
    if len(fields) >= 9 and fields[8][:1] == b"N":
        return Ignored("own ship: VTG not valid (mode N)")
    cog = _opt_float(_f(fields, 0), "COG", 0.0, 360.0)
    sog = _opt_float(_f(fields, 4), "SOG", 0.0, 200.0)
    if math.isnan(cog) and math.isnan(sog):
        return Ignored("own ship: empty VTG")
    return CourseSentence("VTG", cog % 360.0, sog)


def parse_zda(fields):
    _need(fields, 4)
    tod = _tod(_f(fields, 0))
    try:
        day, month, year = int(_f(fields, 1)), int(_f(fields, 2)), int(_f(fields, 3))
        midnight = date_ymd(year, month, day)
    except ValueError as e:
        raise SentenceError("bad_value", str(e)) from None
    return ClockSentence("ZDA", midnight + tod)


PARSERS = {b"GGA": parse_gga, b"RMC": parse_rmc, b"GLL": parse_gll, b"HDT": parse_hdt,
           b"THS": parse_ths, b"VTG": parse_vtg, b"ZDA": parse_zda}
