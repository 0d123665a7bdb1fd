"""AIS sentences (``!--VDM``/``!--VDO``) → decoded messages → records, with pyais doing the bit work.

* ``Assembler`` collects the fragments of multi-sentence messages. Fragments belong together when
  they share the TAG-block group id (``g:part-total-id``), or else the talker, channel and sequential
  message id. A group is incomplete — each of its lines counted ``incomplete_multipart`` — when a
  fragment number repeats before the group is complete, when it is not complete within
  ``max_line_span`` lines, or at the end of the file.
* ``decode`` runs pyais on a (single or assembled) sentence and checks that the payload holds every
  bit of the fields we read (pyais decodes a short payload into garbage or None rather than failing).
* ``position_record`` / ``static_record`` turn pyais messages into ``records.AisPosition`` /
  ``records.AisStatic`` with "not available" values as NaN.

Message types used: 1, 2, 3 (class A position), 18 (class B position), 19 (class B extended:
position and static), 5 (class A static and voyage), 24 (class B static, part A name, part B type
and dimensions). Everything else is decoded by pyais but ignored.
"""

from __future__ import annotations

import math

from pyais.exceptions import (AISBaseException, MissingPayloadException, UnknownMessageException,
                              UnknownPartNoException)
from pyais.messages import AISSentence

from seaeye_calib.nav.records import AisPosition, AisStatic

NAN = math.nan

#: Bits a payload must hold for the fields read from it (end of the last field used).
REQUIRED_BITS = {1: 143, 2: 143, 3: 143, 18: 139, 19: 301, 5: 270}
REQUIRED_BITS_24 = {0: 160, 1: 162}  # part A: name; part B: ship type … to_starboard

POSITION_TYPES = frozenset({1, 2, 3, 18, 19})
STATIC_TYPES = frozenset({5, 19, 24})
USED_TYPES = POSITION_TYPES | STATIC_TYPES

_ARMOR = bytes(range(48, 88)) + bytes(range(96, 120))  # the 64 characters of AIS payload armouring


class AisProblem(Exception):
    def __init__(self, kind: str, detail: str = ""):
        super().__init__(detail or kind)
        self.kind = kind


def sentence_from_framed(sentence: bytes, fields: list) -> AISSentence:
    """pyais ``AISSentence`` of a checked sentence; raises ``AisProblem`` for bad field structure."""
    if len(fields) < 6:
        raise AisProblem("truncated", f"{len(fields)} fields, expected 6")
    payload = fields[4]
    if not payload:
        raise AisProblem("empty_payload")
    if payload.translate(None, _ARMOR):  # anything left is not an armouring character
        raise AisProblem("malformed", "payload character outside the AIS armouring alphabet")
    try:
        return AISSentence(sentence)
    except AISBaseException as e:
        raise AisProblem("malformed", str(e)) from None
    except (ValueError, IndexError) as e:  # pyais on odd field contents
        raise AisProblem("malformed", str(e)) from None


class Assembler:
    """Multi-sentence message assembly. ``add`` returns ``(complete, incomplete)``:

    ``complete`` is None or ``(sentence, items)`` with the assembled pyais sentence and the items
    given for its fragments (in fragment order); ``incomplete`` is a list of items whose groups were
    given up.
    """

    def __init__(self, max_line_span: int = 50):
        self.max_line_span = max_line_span
        self._pending: dict = {}   # key -> {"total": n, "parts": {num: (sentence, item)}, "line": first}

    def add(self, sentence: AISSentence, item, line_no: int, group=None, station=None):
        """``group``: the TAG block's (part, total, id); ``station``: its ``s:`` (a group id is
        the station's own: two stations may use the same one at once)."""
        incomplete = []
        if sentence.frag_cnt == 1 and group is None:
            return (sentence, [item]), incomplete
        incomplete += self._expire(line_no)
        if group is not None:
            key = ("g", group[2], station)
            if key not in self._pending:
                # NMEA 4.0 lets the later parts leave s: out (or only they carry it): the one pending
                # group of that id whose station is unknown on either side
                alike = [k for k in self._pending if k[0] == "g" and k[1] == group[2]
                         and (station is None or k[2] is None)]
                if len(alike) == 1:
                    key = alike[0]
            total, num = group[1], group[0]
            if total != sentence.frag_cnt or num != sentence.frag_num:
                # the TAG group and the sentence disagree: trust the sentence
                key = ("s", sentence.talker_id, sentence.channel, sentence.seq_id, sentence.frag_cnt)
                total, num = sentence.frag_cnt, sentence.frag_num
        else:
            key = ("s", sentence.talker_id, sentence.channel, sentence.seq_id, sentence.frag_cnt)
            total, num = sentence.frag_cnt, sentence.frag_num
        if total == 1:
            return (sentence, [item]), incomplete
        entry = self._pending.get(key)
        if entry is not None and (num in entry["parts"] or entry["total"] != total):
            incomplete += [it for _, it in entry["parts"].values()]
            entry = None
        if entry is None:
            entry = self._pending[key] = {"total": total, "parts": {}, "line": line_no}
        entry["parts"][num] = (sentence, item)
        if len(entry["parts"]) < total:
            return None, incomplete
        del self._pending[key]
        ordered = [entry["parts"][k] for k in sorted(entry["parts"])]
        sentences = [s for s, _ in ordered]
        try:
            assembled = AISSentence.assemble_from_iterable(sentences)
        except (AISBaseException, ValueError, IndexError):
            return None, incomplete + [it for _, it in ordered]
        return (assembled, [it for _, it in ordered]), incomplete

    def _expire(self, line_no: int):
        out = []
        for key in [k for k, e in self._pending.items() if line_no - e["line"] > self.max_line_span]:
            out += [it for _, it in self._pending.pop(key)["parts"].values()]
        return out

    def flush(self):
        """Items of every group still incomplete (call at the end of a file)."""
        out = []
        for entry in self._pending.values():
            out += [it for _, it in entry["parts"].values()]
        self._pending.clear()
        return out


def decode(sentence: AISSentence):
    """pyais message of a complete sentence; raises ``AisProblem`` (truncated, unknown_type, …)."""
    try:
        msg = sentence.decode()
    except MissingPayloadException:
        raise AisProblem("empty_payload") from None
    except (UnknownMessageException, UnknownPartNoException) as e:
        raise AisProblem("unknown_type", str(e)) from None
    except Exception as e:  # noqa: BLE001 — pyais may fail in many ways on corrupted payloads
        raise AisProblem("decode_error", f"{type(e).__name__}: {e}") from None
    n_bits = len(sentence.payload) * 6 - sentence.fill_bits
    t = msg.msg_type
    if t == 24:
        # (a payload too short to hold the part number decodes with partno None: it is truncated,
        # whichever part it was)
        need = REQUIRED_BITS_24.get(msg.partno, max(REQUIRED_BITS_24.values()))
    else:
        need = REQUIRED_BITS.get(t, 0)
    if n_bits < need:
        raise AisProblem("truncated", f"type {t} payload has {n_bits} bits, needs {need}")
    return msg


def _nan_if(x, na) -> float:
    if x is None:
        return NAN
    x = float(x)
    return NAN if x == na else x


def position_record(msg, rx_s: float, fix_s: float, source: str) -> AisPosition | None:
    """``AisPosition`` of a type 1/2/3/18/19 message, or None when it has no position (lat 91,
    lon 181, or 0/0). Raises ``AisProblem("bad_value")`` for a latitude/longitude out of range."""
    lat, lon = msg.lat, msg.lon
    if lat is None or lon is None or lat == 91.0 or lon == 181.0 or (lat == 0.0 and lon == 0.0):
        return None
    # pyais rounds to 1e-6°, finer than the 1/600000° step of the field: rounding back recovers the
    # transmitted integer exactly, and with it the full-precision position (up to 5 cm better)
    lat, lon = round(lat * 600000.0) / 600000.0, round(lon * 600000.0) / 600000.0
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise AisProblem("bad_value", f"position {lat}, {lon}")
    second = msg.second if msg.second is not None else 60
    sog = _nan_if(msg.speed, 102.3)
    cog = _nan_if(msg.course, 360.0)
    if cog > 360.0:
        cog = NAN
    hdg = _nan_if(msg.heading, 511)
    if hdg >= 360.0:
        hdg = NAN
    status = int(msg.status) if msg.msg_type in (1, 2, 3) and msg.status is not None else -1
    return AisPosition(int(msg.mmsi), fix_s, rx_s, float(lat), float(lon), sog, cog, hdg, int(msg.msg_type),
                       status, bool(msg.accuracy), int(second), source)


def static_record(msg, rx_s: float, source: str) -> AisStatic | None:
    """``AisStatic`` of a type 5, 19 or 24 message (None for a 24 part B of an auxiliary craft, which
    gives a mothership MMSI instead of dimensions)."""
    t = msg.msg_type
    name = ""
    dims = (0, 0, 0, 0)
    ship_type = 0
    if t in (5, 19) or (t == 24 and msg.partno == 1):
        if t == 24 and getattr(msg, "mothership_mmsi", None) is not None and \
                getattr(msg, "to_bow", None) is None:
            return None
        dims = (msg.to_bow or 0, msg.to_stern or 0, msg.to_port or 0, msg.to_starboard or 0)
        ship_type = int(msg.ship_type or 0)
    if t in (5, 19) or (t == 24 and msg.partno == 0):
        name = (msg.shipname or "").strip().rstrip("@").strip()
    return AisStatic(int(msg.mmsi), rx_s, float(dims[0]), float(dims[1]), float(dims[2]), float(dims[3]),
                     ship_type, name, source)
