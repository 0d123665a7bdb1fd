"""Times in the navigation layer: UNIX seconds (float, UTC) inside, ISO 8601 at the interfaces.

* ``parse_iso_utc`` reads ``2020-06-01T10:00:00.040Z`` (also ``+00:00`` offsets, a space instead of
  ``T``, and no zone = UTC) into UNIX seconds.
* ``format_iso_utc`` writes UNIX seconds back as ``2020-06-01T10:00:00.040Z`` (millisecond
  resolution, the resolution of frames.csv).
* ``fix_time_from_second`` implements DESIGN §6: an AIS position report carries the UTC second of
  its fix (0–59), so the fix time is the latest time at or before the receive time whose UTC second
  is that value. Seconds 60–63 mean "not available" (60), manual input (61), dead reckoning (62) or
  inoperative (63): the receive time is the best estimate then.
* ``time_of_day_near`` joins an NMEA ``hhmmss.ss`` time of day to the UTC day that puts it nearest
  a reference time (for GGA/GLL, which carry no date).
"""

from __future__ import annotations

import datetime as _dt
import math

#: Times outside this window are treated as corrupt (1990-01-01 … 2100-01-01).
PLAUSIBLE_MIN_S = 631152000.0
PLAUSIBLE_MAX_S = 4102444800.0

_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)


def plausible(t_s: float) -> bool:
    """True when ``t_s`` is a finite UNIX time between 1990 and 2100."""
    return PLAUSIBLE_MIN_S <= t_s < PLAUSIBLE_MAX_S


def parse_iso_utc(text: str) -> float:
    """UNIX seconds of an ISO 8601 date-time; naive times are UTC. Raises ``ValueError``."""
    text = text.strip()
    if not text or not text[0].isdigit() or len(text) < 10 or text[4] != "-":
        raise ValueError(f"not an ISO 8601 date-time: {text!r}")
    d = _dt.datetime.fromisoformat(text)
    if d.tzinfo is None:
        d = d.replace(tzinfo=_dt.timezone.utc)
    return (d - _EPOCH).total_seconds()


def format_iso_utc(t_s: float) -> str:
    """``2020-06-01T10:00:00.040Z`` for UNIX seconds ``t_s`` (rounded to the millisecond)."""
    ms = round(t_s * 1000.0)
    d = _EPOCH + _dt.timedelta(milliseconds=ms)
    return d.strftime("%Y-%m-%dT%H:%M:%S.") + f"{ms % 1000:03d}Z"


def fix_time_from_second(rx_s: float, second: int | None) -> float:
    """Fix time of an AIS report: the latest whole UTC second ≤ ``rx_s`` whose second-of-minute is
    ``second``; ``rx_s`` itself when ``second`` is None or 60–63 (not available).

    UNIX time has no leap seconds, so ``floor(t) mod 60`` is the UTC second of minute.
    """
    if second is None or not 0 <= second <= 59:
        return rx_s
    whole = math.floor(rx_s)
    return float(whole - ((whole - second) % 60))


def time_of_day_near(tod_s: float, ref_s: float) -> float:
    """UNIX time of a UTC time of day ``tod_s`` (seconds since midnight) on the day nearest ``ref_s``."""
    day0 = math.floor(ref_s / 86400.0) * 86400.0
    best = day0 + tod_s
    for cand in (day0 - 86400.0 + tod_s, day0 + 86400.0 + tod_s):
        if abs(cand - ref_s) < abs(best - ref_s):
            best = cand
    return best


def parse_hhmmss(field: str) -> float:
    """Seconds since midnight of an NMEA ``hhmmss[.ss]`` field. Raises ``ValueError``."""
    if len(field) < 6 or not field[:6].isdigit():
        raise ValueError(f"not an hhmmss time: {field!r}")
    hh, mm = int(field[0:2]), int(field[2:4])
    ss = float(field[4:])
    if hh > 23 or mm > 59 or not 0.0 <= ss < 61.0:
        raise ValueError(f"time of day out of range: {field!r}")
    return hh * 3600.0 + mm * 60.0 + ss


def parse_ddmmyy(field: str) -> float:
    """UNIX time of midnight UTC of an NMEA ``ddmmyy`` date (years 80–99 → 19xx). Raises ``ValueError``."""
    if len(field) != 6 or not field.isdigit():
        raise ValueError(f"not a ddmmyy date: {field!r}")
    dd, mo, yy = int(field[0:2]), int(field[2:4]), int(field[4:6])
    year = 1900 + yy if yy >= 80 else 2000 + yy
    d = _dt.datetime(year, mo, dd, tzinfo=_dt.timezone.utc)  # ValueError on 31/02 etc.
    return (d - _EPOCH).total_seconds()


def date_ymd(year: int, month: int, day: int) -> float:
    """UNIX time of midnight UTC of a calendar date. Raises ``ValueError``."""
    return (_dt.datetime(year, month, day, tzinfo=_dt.timezone.utc) - _EPOCH).total_seconds()
