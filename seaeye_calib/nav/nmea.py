"""Read NMEA 0183 logs (AIS and own ship) into a ``records.NavLog``, counting every line.

SYNOPSIS

    log = read_nmea_files(["DATASET/nmea.log"])
    log.positions[0]          # AisPosition(mmsi=…, time_s=1591005599.0, rx_time_s=1591005600.04, …)
    log.reports[0].summary_line()   # 'DATASET/nmea.log: 1500 lines, 1320 used, 178 ignored, 2 dropped; …'

What is read: AIS ``!--VDM`` (targets) and ``!--VDO`` (own vessel) — multi-sentence messages
assembled, decoded with pyais (``ais.py``); own-ship ``$--GGA``, ``$--RMC``, ``$--GLL``, ``$--HDT``,
``$--THS``, ``$--VTG``, ``$--ZDA`` (``ownship_sentences.py``). Line framing (TAG blocks, ISO or UNIX
time prefixes, checksums, USCG trailers) is ``framing.py``. Comments (``#``), blank lines, other
sentence types and unused AIS message types are *ignored*, counted by reason; defective lines are
counted by problem kind with their first line numbers (``linereport.py``). No exception escapes for
any content of the file; a file that cannot be opened raises ``InputFileError``.

Times (all UNIX seconds, UTC):

* A line's **receive time** is its TAG-block ``c:``, its time prefix, or its USCG trailer time.
* A line without one (a plain serial capture such as gpsd's ``ais-nmea.log``) gets it from the
  file's own clock: the times of the nearest earlier and later lines that have a time — a receive
  time, or the UTC time inside an RMC/GGA/GLL/ZDA sentence. The sentence arrived between those two,
  so the later one bounds it from above; their midpoint is the estimate. When the neighbours are
  more than ``max_bracket_s`` apart (a GPS gap), the earlier one is the estimate and the later
  one still the upper bound when they are less than a minute apart (an AIS report's second then
  names one fix time), else the earlier one + 1 s; a neighbour more than ``max_clock_lines``
  lines away does not count (the file is then not a continuous capture).
* An AIS position's **fix time** is ``timeutil.fix_time_from_second(upper bound of the receive
  time, UTC second of the report)`` (DESIGN §6).
* GGA/GLL carry a time of day only; the date comes from the line's receive time, or else from the
  dated lines around it — RMC/ZDA or timed lines of the same file, and the GGA/GLL dated before it
  (a GGA-only stretch keeps its date across a day) —, the one that puts it between its neighbours
  in time (else the nearer in the file). HDT/THS/VTG are stamped with their receive time.

Records whose time cannot be determined at all are kept with ``time_s = NaN`` and counted as the
notice ``no_time`` (the track builder skips them). A line whose time is earlier than an earlier
line's is counted ``out_of_order`` and kept.
"""

from __future__ import annotations

import math
import os
from typing import Iterable

import numpy as np

from seaeye_calib.errors import InputFileError
from seaeye_calib.nav import ais as _ais
from seaeye_calib.nav import ownship_sentences as _own
from seaeye_calib.nav.framing import FramingError, frame_line
from seaeye_calib.nav.linereport import LineReport
from seaeye_calib.nav.records import AisPosition, NavLog, OwnCourse, OwnFix, OwnHeading
from seaeye_calib.nav.timeutil import fix_time_from_second, time_of_day_near

NAN = math.nan
_AIS_TYPES = (b"VDM", b"VDO")
_IGNORED_AIS = {t: f"ais type {t}" for t in range(64)}
_REASONS: dict = {}   # address -> "ignored" reason text


class _Untimed:
    """A record waiting for its receive time: line index, and how to finish it."""

    __slots__ = ("index", "kind", "payload", "lines")

    def __init__(self, index, kind, payload, lines):
        self.index, self.kind, self.payload, self.lines = index, kind, payload, lines


def read_nmea_files(paths: Iterable[str | os.PathLike], **options) -> NavLog:
    """Read several NMEA logs (each timed on its own; their order does not matter)."""
    log = NavLog()
    for p in paths:
        log.extend(read_nmea(p, **options))
    return log


def read_nmea(path: str | os.PathLike, **options) -> NavLog:
    """Read one NMEA log file. Raises ``InputFileError`` only if the file cannot be read."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            return read_nmea_lines(f, name=path, **options)
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None


def read_nmea_lines(lines: Iterable[bytes], name: str = "<input>", *, max_bracket_s: float = 5.0,
                    max_clock_lines: int = 200, max_multipart_span: int = 50) -> NavLog:
    """Read NMEA lines (bytes, with or without line ends). See the module docstring."""
    return _FileReader(name, max_bracket_s, max_clock_lines, max_multipart_span).run(lines)


class _FileReader:
    def __init__(self, name, max_bracket_s, max_clock_lines, max_multipart_span):
        self.name = name
        self.max_bracket_s = max_bracket_s
        self.max_clock_lines = max_clock_lines
        self.report = LineReport(name)
        self.log = NavLog(reports=[self.report])
        self.assembler = _ais.Assembler(max_multipart_span)
        self.rx = []          # per line: explicit receive time or NaN
        self.own_clock = {}   # line index -> time stated inside an own-ship sentence (RMC, ZDA)
        self.tod_lines = []   # (index, PositionSentence) of GGA/GLL: need a date
        self.untimed = []     # _Untimed records

    # ------------------------------------------------------------------------------ pass 1: lines
    def run(self, lines):
        for index, raw in enumerate(lines):
            try:
                self._line(index, raw)
            except Exception:  # noqa: BLE001 — last line of defence: a reader never dies on content
                del self.rx[index:]
                self.rx.append(NAN)
                self.report.drop("decode_error", index + 1)
        self.report.lines = len(self.rx)
        for item in self.assembler.flush():
            self.report.drop("incomplete_multipart", item + 1)
        self._resolve_times()
        return self.log

    def _line(self, index, raw):
        if isinstance(raw, str):
            raw = raw.encode("utf-8", "surrogateescape")
        stripped = raw.strip()
        if not stripped or stripped[:1] == b"#":
            self.rx.append(NAN)
            self.report.ignore("blank" if not stripped else "comment")
            return
        try:
            fr = frame_line(stripped)
        except FramingError as e:
            self.rx.append(NAN)
            self.report.drop(e.kind, index + 1)
            return
        self.rx.append(fr.rx_time_s)
        if fr.bad_tag_block:
            self.report.problem("bad_tag_block", index + 1)
        address = fr.address
        kind = address[2:]
        if kind in _AIS_TYPES and address[:1] != b"P":
            self._ais_line(index, fr, kind == b"VDO")
        elif kind in _own.PARSERS and address[:1] != b"P":
            self._own_line(index, fr, kind)
        else:
            reason = _REASONS.get(address)
            if reason is None:
                reason = _REASONS.setdefault(address, f"proprietary {address[:4].decode()}" if address[:1] == b"P"
                                             else f"nmea {kind.decode()}")
            self.report.ignore(reason)

    def _own_line(self, index, fr, kind):
        try:
            rec = _own.PARSERS[kind](fr.fields)
        except _own.SentenceError as e:
            self.report.drop(e.kind, index + 1)
            return
        if isinstance(rec, _own.Ignored):
            self.report.ignore(rec.reason)
            return
        self.report.use()
        src = f"{self.name}:{index + 1}"
        if isinstance(rec, _own.ClockSentence):
            self.own_clock[index] = rec.time_s
        elif isinstance(rec, _own.PositionSentence):
            if not math.isnan(rec.date_s):
                t = rec.date_s + rec.tod_s
                self.own_clock[index] = t
                self._add_fix(rec, t, src)
            else:
                self.tod_lines.append((index, rec, src))
        elif isinstance(rec, _own.HeadingSentence):
            self._timed_or_later(index, "heading", rec, src)
        elif isinstance(rec, _own.CourseSentence):
            self._timed_or_later(index, "course", rec, src)

    def _add_fix(self, rec, t, src):
        self.log.own_fixes.append(OwnFix(t, rec.lat_deg, rec.lon_deg, rec.kind, rec.hdop, src))
        if rec.kind == "RMC" and not (math.isnan(rec.cog_deg) and math.isnan(rec.sog_kn)):
            self.log.own_courses.append(OwnCourse(t, rec.cog_deg, rec.sog_kn, "RMC", src))

    def _timed_or_later(self, index, kind, rec, src):
        rx = self.rx[index]
        if math.isnan(rx):
            self.untimed.append(_Untimed(index, kind, (rec, src), [index]))
        else:
            self._finish(kind, (rec, src), rx, rx, [index])

    def _ais_line(self, index, fr, is_own):
        report = self.report
        try:
            sentence = _ais.sentence_from_framed(fr.sentence, fr.fields)
        except _ais.AisProblem as e:
            report.drop(e.kind, index + 1)
            return
        if sentence.frag_cnt == 1 and fr.group is None:   # the common case: one sentence, one message
            assembled, items = sentence, (index,)
        else:
            done, incomplete = self.assembler.add(sentence, index, index + 1, fr.group, fr.station)
            for item in incomplete:
                report.drop("incomplete_multipart", item + 1)
            if done is None:
                return
            assembled, items = done
        try:
            msg = _ais.decode(assembled)
        except _ais.AisProblem as e:
            for item in items:
                report.drop(e.kind, item + 1)
            return
        t = msg.msg_type
        if t not in _ais.USED_TYPES:
            report.ignore(_IGNORED_AIS.get(t) or f"ais type {t}", len(items))
            return
        rx = NAN
        for i in items:
            if self.rx[i] == self.rx[i]:  # not NaN: the first fragment with a receive time
                rx = self.rx[i]
                break
        if rx == rx:
            self._finish_ais(msg, is_own, rx, rx, items)
        else:
            self.untimed.append(_Untimed(items[-1], "ais", (msg, is_own), items))

    # -------------------------------------------------------------------------- finishing records
    def _finish(self, kind, payload, rx_mid, rx_hi, lines):
        """Turn a record into its final form once its receive time (estimate, upper bound) is known;
        NaN times keep the record with a ``no_time`` notice."""
        if kind == "ais":
            self._finish_ais(payload[0], payload[1], rx_mid, rx_hi, lines)
            return
        if math.isnan(rx_mid):
            for i in lines:
                self.report.problem("no_time", i + 1)
        rec, src = payload
        if kind == "heading":
            self.log.own_headings.append(OwnHeading(rx_mid, rec.heading_deg, rec.kind, src))
        else:
            self.log.own_courses.append(OwnCourse(rx_mid, rec.cog_deg, rec.sog_kn, rec.kind, src))

    def _finish_ais(self, msg, is_own, rx_mid, rx_hi, lines):
        t = msg.msg_type
        n = len(lines)
        src = f"{self.name}:{lines[0] + 1}"
        used = False
        if t in _ais.POSITION_TYPES:
            second = msg.second
            if second is not None and 0 <= second <= 59 and rx_hi == rx_hi:
                fix = fix_time_from_second(rx_hi, second)
            else:
                fix = rx_mid
            try:
                pos = _ais.position_record(msg, rx_mid, fix, src)
            except _ais.AisProblem as e:
                for i in lines:
                    self.report.drop(e.kind, i + 1)
                return
            if pos is not None:
                used = True
                if is_own:
                    self._own_from_vdo(pos)
                else:
                    self.log.positions.append(pos)
                if rx_mid != rx_mid:
                    for i in lines:
                        self.report.problem("no_time", i + 1)
        if t in _ais.STATIC_TYPES and not is_own:
            st = _ais.static_record(msg, rx_mid, src)
            if st is not None:
                used = True
                self.log.statics.append(st)
        if used:
            self.report.used += n
        elif t in _ais.POSITION_TYPES:
            self.report.ignore("ais: no position (lat 91 / lon 181)", n)
        else:
            self.report.ignore(f"ais type {t}: nothing used", n)

    def _own_from_vdo(self, pos: AisPosition):
        self.log.own_fixes.append(OwnFix(pos.time_s, pos.lat_deg, pos.lon_deg, "VDO", NAN, pos.source))
        if not math.isnan(pos.heading_deg):
            self.log.own_headings.append(OwnHeading(pos.time_s, pos.heading_deg, "VDO", pos.source))
        if not (math.isnan(pos.cog_deg) and math.isnan(pos.sog_kn)):
            self.log.own_courses.append(OwnCourse(pos.time_s, pos.cog_deg, pos.sog_kn, "VDO", pos.source))

    # ------------------------------------------------------------------------- pass 2: the clock
    def _resolve_times(self):
        n = len(self.rx)
        rx = np.asarray(self.rx, dtype=float) if n else np.zeros(0)
        # date anchors for GGA/GLL: explicit receive times and own-ship times with a date
        anchor = rx.copy()
        for i, t in self.own_clock.items():
            if math.isnan(anchor[i]):
                anchor[i] = t
        (prev_anchor, prev_ai), (next_anchor, next_ai) = _ffill(anchor, True), _bfill(anchor, True)
        clock = anchor.copy()
        last_t, last_i = NAN, -(1 << 40)   # the latest GGA/GLL dated so far: a date carries on
        for index, rec, src in self.tod_lines:
            t = NAN
            if not math.isnan(rx[index]):
                t = time_of_day_near(rec.tod_s, float(rx[index]))
            else:
                p, pi = float(prev_anchor[index]), int(prev_ai[index])
                if last_i > pi and not math.isnan(last_t):
                    p, pi = last_t, last_i   # (a GGA-only stretch: each takes the date of the one before)
                q, qi = float(next_anchor[index]), int(next_ai[index])
                tp = time_of_day_near(rec.tod_s, p) if not math.isnan(p) else NAN
                tq = time_of_day_near(rec.tod_s, q) if not math.isnan(q) else NAN
                if math.isnan(tq):
                    t = tp
                elif math.isnan(tp):
                    t = tq
                elif p <= tp <= q or not (p <= tq <= q) and index - pi <= qi - index:
                    t = tp   # the line lies between its neighbours in time as in the file
                else:
                    t = tq
            if math.isnan(t):
                self.report.problem("no_time", index + 1)
                self._add_fix(rec, NAN, src)
                continue
            last_t, last_i = t, index
            if math.isnan(clock[index]):
                clock[index] = t
            self._add_fix(rec, t, src)
        self._count_out_of_order(clock)
        (prev_c, prev_i), (next_c, next_i) = _ffill(clock, True), _bfill(clock, True)
        for u in self.untimed:
            try:
                self._resolve_one(u, prev_c, prev_i, next_c, next_i)
            except Exception:  # noqa: BLE001 — as in pass 1: a reader never dies on content
                for i in u.lines:
                    self.report.drop("decode_error", i + 1)

    def _resolve_one(self, u, prev_c, prev_i, next_c, next_i):
        """One untimed record's receive time (estimate, upper bound) from the clock lines around
        it, and its final form."""
        reach = self.max_clock_lines
        lo, hi = float(prev_c[u.index]), float(next_c[u.index])
        if u.index - prev_i[u.index] > reach:
            lo = NAN
        if next_i[u.index] - u.index > reach:
            hi = NAN
        if not math.isnan(lo) and not math.isnan(hi) and hi - lo <= self.max_bracket_s:
            mid, upper = 0.5 * (lo + hi), hi
        elif not math.isnan(lo) and not math.isnan(hi) and hi - lo < 60.0:
            # a wide bracket (a GPS gap) gives no receive time, but still bounds it: within a
            # minute an AIS report's second names one fix time (lo + 1 s put a report received
            # later in the gap a minute early)
            mid, upper = lo, hi
        elif not math.isnan(lo):
            mid, upper = lo, lo + 1.0
        elif not math.isnan(hi):
            mid, upper = hi, hi
        else:
            mid = upper = NAN
        self._finish(u.kind, u.payload, mid, upper, u.lines)

    def _count_out_of_order(self, clock):
        finite = np.flatnonzero(np.isfinite(clock))
        if finite.size < 2:
            return
        values = clock[finite]
        running = np.maximum.accumulate(values)
        late = finite[1:][values[1:] < running[:-1]]
        for i in late:
            self.report.problem("out_of_order", int(i) + 1)


def _ffill(a: np.ndarray, with_index: bool = False):
    """Last finite value at or before each index (NaN before the first), and optionally the index
    it came from (a large negative number where there is none)."""
    n = a.size
    idx = np.where(np.isfinite(a), np.arange(n), -1)
    if n:
        np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, a[np.maximum(idx, 0)] if n else a, np.nan)
    if with_index:
        return out, np.where(idx >= 0, idx, -(1 << 40))
    return out


def _bfill(a: np.ndarray, with_index: bool = False):
    """First finite value at or after each index (NaN after the last), and optionally its index
    (a large number where there is none)."""
    n = a.size
    if with_index:
        out, idx = _ffill(a[::-1], True)
        return out[::-1], np.where(idx[::-1] >= 0, n - 1 - idx[::-1], 1 << 40)
    return _ffill(a[::-1])[::-1]
