"""One line of an NMEA 0183 log → its receive time, TAG-block fields and the checked sentence.

Accepted line shapes (bytes, trailing CR/LF and spaces removed)::

    \\c:1591005600.040,s:rx1*hh\\!AIVDM,1,1,,A,13LBDg?P001isn8RJrJ001H1P000,0*11   NMEA 4 TAG block
    2020-06-01T10:00:00.040Z !AIVDM,…*hh                                          ISO time prefix
    1591005600.040 $GPGGA,…*hh                                                    UNIX time prefix
    !AIVDM,…,0*70,b003669794,1272412827                                          USCG receiver trailer
    $GPRMC,…*hh                                                                   bare sentence

TAG block: comma-separated ``k:value`` fields and a ``*hh`` checksum over the text between the
backslashes. ``c:`` is the receive time in UNIX seconds (13-digit values are read as milliseconds),
``g:part-total-id`` groups the sentences of a multi-sentence message, ``s:`` names the source
station. A TAG block with a wrong checksum, no checksum, or an implausible ``c:`` is a
``bad_tag_block`` problem: the sentence behind it is still returned, without a receive time.

Sentence: ``$`` or ``!``, an address field (talker + type, or ``P…`` proprietary), data fields and a
``*hh`` checksum: the XOR of every byte between the start character and ``*``. A USCG trailer after
the checksum (``,station,unixtime,…``) gives the receive time as the first all-digit field.

``frame_line`` raises ``FramingError(kind)`` with a ``linereport`` problem kind when the line cannot
be used at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce
from operator import xor

from seaeye_calib.nav.timeutil import parse_iso_utc, plausible

_HEX_BYTES = b"0123456789ABCDEFabcdef"
_START = frozenset(b"$!")


class FramingError(Exception):
    """A line that is not a usable NMEA sentence; ``kind`` is a ``linereport.PROBLEM_KINDS`` entry."""

    def __init__(self, kind: str, detail: str = ""):
        super().__init__(detail or kind)
        self.kind = kind


@dataclass(slots=True)
class Framed:
    """A checked sentence and what surrounded it."""

    sentence: bytes            # from the start character through ``*hh``
    address: bytes             # b"AIVDM", b"GPGGA", b"PGHP" …
    fields: list               # data fields (bytes), after the address, before the checksum
    rx_time_s: float           # receive time from TAG c:, prefix or trailer; NaN when none
    bad_tag_block: bool        # a TAG block was present but unusable
    group: tuple | None        # TAG g: (part, total, group id)
    station: bytes | None      # TAG s: or USCG trailer station


def nmea_checksum(body: bytes) -> int:
    """XOR of the bytes of ``body`` (the text between ``$``/``!`` and ``*``)."""
    return reduce(xor, body, 0)


def _tag_time(value: bytes) -> float:
    t = float(value)
    if not math.isfinite(t):
        raise ValueError("not finite")
    if t > 1e11:  # 13-digit receive times are milliseconds
        t /= 1000.0
    if not plausible(t):
        raise ValueError("implausible")
    return t


def _hex_value(chk: bytes) -> int:
    """Value of a 1–2 digit hex checksum, or -1."""
    if not 1 <= len(chk) <= 2 or chk.translate(None, _HEX_BYTES):
        return -1
    return int(chk, 16)


def _parse_tag_block(tag: bytes):
    """(rx_time_s, group, station, ok) of a TAG block's text (without the backslashes)."""
    star = tag.rfind(b"*")
    if star < 0:
        return math.nan, None, None, False
    body = tag[:star]
    if _hex_value(tag[star + 1:]) != reduce(xor, body, 0):
        return math.nan, None, None, False
    if body[:2] == b"c:" and b"," not in body:   # the common case: a receive time alone
        try:
            return _tag_time(body[2:]), None, None, True
        except ValueError:
            return math.nan, None, None, False
    rx, group, station, ok = math.nan, None, None, True
    for item in body.split(b","):
        key, sep, value = item.partition(b":")
        if not sep or len(key) != 1:
            ok = False
            continue
        if key == b"c":
            try:
                rx = _tag_time(value)
            except ValueError:
                ok = False
        elif key == b"g":
            parts = value.split(b"-")
            try:
                part, total, gid = int(parts[0]), int(parts[1]), int(parts[2])
                if len(parts) != 3 or not 1 <= part <= total <= 99:
                    raise ValueError
                group = (part, total, gid)
            except (ValueError, IndexError):
                ok = False
        elif key == b"s":
            station = value
    return rx, group, station, ok


def _prefix_time(prefix: bytes) -> float:
    text = prefix.decode("ascii").strip()
    if text.replace(".", "", 1).isdigit():
        t = float(text)
        if t > 1e11:
            t /= 1000.0
    else:
        t = parse_iso_utc(text)
    if not plausible(t):
        raise ValueError("implausible time")
    return t


def frame_line(line: bytes) -> Framed:
    """Split and check one line (see the module docstring). Raises ``FramingError``."""
    line = line.strip()
    if not line.isascii():
        raise FramingError("malformed", "non-ASCII bytes")
    rx, bad_tag, group, station = math.nan, False, None, None

    if line[:1] == b"\\":
        end = line.find(b"\\", 1)
        if end < 0:
            raise FramingError("malformed", "TAG block without closing backslash")
        tag = line[1:end]
        star = tag.rfind(b"*")
        if tag[:2] == b"c:" and star > 2 and b"," not in tag and len(tag) - star == 3 and \
                _hex_value(tag[star + 1:]) == reduce(xor, tag[:star], 0):
            try:   # the common case, a receive time alone
                rx, ok = _tag_time(tag[2:star]), True
            except ValueError:
                ok = False
        else:
            rx, group, station, ok = _parse_tag_block(tag)
        bad_tag = not ok
        if bad_tag:
            rx, group = math.nan, None
        line = line[end + 1:]
    elif line[:1] not in (b"$", b"!"):
        # ISO 8601 or UNIX-seconds prefix, then the sentence (or a TAG block)
        starts = [i for i in (line.find(b"$"), line.find(b"!"), line.find(b"\\")) if i > 0]
        if not starts:
            raise FramingError("malformed", "no NMEA sentence on the line")
        i = min(starts)
        try:
            rx = _prefix_time(line[:i])
        except (ValueError, UnicodeDecodeError, OverflowError):
            raise FramingError("malformed", "text before the sentence is not a time") from None
        line = line[i:]
        if line[:1] == b"\\":
            inner = frame_line(line)
            if math.isnan(inner.rx_time_s):
                inner.rx_time_s = rx
            return inner

    if not line or line[0] not in _START:
        raise FramingError("malformed", "no NMEA sentence after the TAG block")
    star = line.find(b"*")
    if star < 0:
        raise FramingError("no_checksum")
    chk = line[star + 1:star + 3]
    rest = line[star + 3:]
    value = _hex_value(chk) if len(chk) == 2 else -1
    if value < 0:
        raise FramingError("malformed", "checksum is not two hex digits")
    body = line[1:star]
    if value != reduce(xor, body, 0):
        raise FramingError("bad_checksum")
    if rest:
        if rest[:1] != b",":
            raise FramingError("malformed", "text after the checksum")
        # USCG receiver metadata: ,station,unixtime[,…]
        for item in rest[1:].split(b","):
            if item[:1] in (b"b", b"r", b"B", b"R") and station is None:
                station = item
            elif item.isdigit() and math.isnan(rx):
                try:
                    t = float(item)
                    rx = t if plausible(t) else math.nan
                except ValueError:
                    pass
                break
    fields = body.split(b",")
    address = fields[0]
    if not address or not address.isalnum() or (address[:1] != b"P" and len(address) != 5):
        raise FramingError("malformed", "bad address field")
    return Framed(line[:star + 3], address, fields[1:], rx, bad_tag, group, station)
