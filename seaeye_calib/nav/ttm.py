"""NMEA 0183 ``$--TTM`` (tracked target message) sentences, a UDP sender for them, and the
target numbers a run gives its tracks.

SYNOPSIS
    from seaeye_calib.nav.ttm import ttm_sentence, TtmSender

    s = ttm_sentence(3, 2500.0, -12.34, time_utc="2020-06-01T10:00:00.04Z", name="CAM3")
    # '$RATTM,03,1.350,347.7,R,,,,,,N,CAM3,T,,100000.04,A*2F'   (no line ending: see below)
    with TtmSender("192.168.1.255:10110") as tx:       # IPv4, hostname, or [IPv6]
        tx.send([s])                                    # one UDP datagram per sentence
        tx.sent, tx.errors, tx.refused, tx.last_error   # counts; sending never raises
    nums = TargetNumbers()                              # track → TTM number, frame by frame
    nums.assign(live_track_ids, {track: range_m})       # {track: number}; see the class
    nums.take_lost()                                    # [(number, last fields)]: send status L first

Fields (NMEA 0183 v4, TTM)::

    $--TTM,nn,d.ddd,b.b,R,s.s,c.c,T,p.ppp,t.t,N,name,T,R,hhmmss.ss,A*hh
            1   2    3  4  5   6  7   8    9 10  11 12 13    14    15

1 target number 00–99; 2 target distance (NM); 3 bearing from own ship (degrees, [0, 360));
4 bearing reference T (true) / R (relative: clockwise from the bow, docs/conventions.md);
5 target speed (knots); 6 target course (degrees); 7 course reference T / R; 8 distance of CPA (NM);
9 time to CPA (minutes, negative once past); 10 speed/distance units, always N (knots, nautical
miles: metres are converted at 1852 m/NM); 11 target name; 12 status L (lost) / Q (query, being
acquired) / T (tracking); 13 reference target R, else empty; 14 UTC time of the data; 15 acquisition
A (automatic) / M (manual) / R (reported). Unknown optional values are empty fields.

Printed precision: distances 3 decimals of NM (1.85 m), bearing and course 1 decimal (0.1°, what
radar ARPA prints; finer than the camera's bearing σ is not needed by chart plotters), speed and
TCPA 1 decimal, time 0.01 s. Bearings are normalised to [0, 360) *after* rounding, so −0.01° is
"0.0", never "360.0".

Line endings: ``ttm_sentence`` returns the sentence without CR LF (for logs, printing and parsers);
``TtmSender`` sends each sentence as one datagram ending in exactly one CR LF (adding it unless the
string already ends with it), as NMEA 0183 frames every sentence and UDP listeners such as OpenCPN
expect. No IEC 61162-450 "UdPbC" header is added.
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import math
import socket
from typing import Iterable

from seaeye_calib.errors import SeaeyeError

M_PER_NM = 1852.0
MAX_SENTENCE_CHARS = 80  # NMEA 0183: at most 82 characters including "$" and CR LF
_RESERVED = set("$*,!\\^~\r\n")


def nmea_checksum(body: str) -> str:
    """Two upper-case hex digits: XOR of the characters between "$" and "*" (``body`` excludes both)."""
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"{x:02X}"


def _number(value: float | None, decimals: int, what: str, *, nonneg: bool = True) -> str:
    if value is None:
        return ""
    v = float(value)
    if not math.isfinite(v) or (nonneg and v < 0):
        raise ValueError(f"{what} must be a finite{' non-negative' if nonneg else ''} number, got {value!r}")
    text = f"{v:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text  # never "-0.0"


def _angle(value_deg: float | None, what: str) -> str:
    """Degrees → "ddd.d" in [0, 360)."""
    if value_deg is None:
        return ""
    v = float(value_deg)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {value_deg!r}")
    text = f"{v % 360.0:.1f}"
    return "0.0" if text == "360.0" else text  # 359.96 rounds up to a full turn


def utc_hhmmss(time_utc) -> str:
    """UTC time of day "hhmmss.ss" of a datetime (naive = UTC), UNIX seconds, or ISO 8601 string."""
    if isinstance(time_utc, str):
        time_utc = _dt.datetime.fromisoformat(time_utc.strip())
    if isinstance(time_utc, _dt.datetime):
        if time_utc.tzinfo is not None:
            time_utc = time_utc.astimezone(_dt.timezone.utc).replace(tzinfo=None)
        seconds = (time_utc - time_utc.replace(hour=0, minute=0, second=0, microsecond=0)).total_seconds()
    else:
        t = float(time_utc)
        if not math.isfinite(t):
            raise ValueError(f"time_utc must be finite, got {time_utc!r}")
        seconds = t % 86400.0
    # Round once, in whole centiseconds, so 59.996 s carries into the minute instead of printing 60.00.
    cs = int(round(seconds * 100.0)) % 8_640_000
    h, rem = divmod(cs, 360_000)
    m, rem = divmod(rem, 6_000)
    return f"{h:02d}{m:02d}{rem // 100:02d}.{rem % 100:02d}"


def _name_field(name: str) -> str:
    # NMEA reserves these characters and allows printable ASCII only; a name is free text, so
    # anything else becomes "_" rather than breaking the sentence.
    return "".join(ch if " " <= ch <= "~" and ch not in _RESERVED else "_" for ch in str(name))


def ttm_sentence(number: int, range_m: float, bearing_deg: float, *, reference: str = "R",
                 time_utc=None, name: str = "", status: str = "T", speed_kn: float | None = None,
                 course_deg: float | None = None, course_reference: str = "T",
                 cpa_m: float | None = None, tcpa_min: float | None = None,
                 reference_target: bool = False, acquisition: str = "A", talker: str = "RA") -> str:
    """One ``$--TTM`` sentence, checksummed, without CR LF.

    ARGUMENTS
        number: target number 0–99 (printed "00"–"99").
        range_m: distance from own ship, metres ≥ 0 (printed in NM).
        bearing_deg: bearing from own ship, degrees, any value (normalised to [0, 360)). With
            ``reference="R"`` a relative bearing (clockwise from the bow: the runner's (−180, 180]
            values are fine as they are); with "T" a true bearing (heading + relative).
        time_utc: datetime (naive means UTC), UNIX seconds, ISO 8601 string, or None (empty field).
        name: target name; characters NMEA reserves or that are not printable ASCII become "_",
            and it is shortened so that the sentence fits NMEA's 82 characters.
        status: "L" lost, "Q" query (being acquired), "T" tracking.
        speed_kn, course_deg, course_reference: target speed (knots) and course (degrees, "T" true
            or "R" relative), None for unknown.
        cpa_m, tcpa_min: distance (metres, printed in NM) and time (minutes) of closest approach.
        reference_target: True marks it the reference target ("R" in field 13).
        acquisition: "A" automatic, "M" manual, "R" reported.
        talker: two-character talker id ("RA" radar, what plotters accept ARPA targets from).
    RAISES ValueError for values out of range or not finite.
    """
    if isinstance(number, bool) or int(number) != number or not 0 <= int(number) <= 99:
        raise ValueError(f"target number must be an integer 0–99, got {number!r}")
    for what, value, allowed in (("reference", reference, "TR"), ("course_reference", course_reference, "TR"),
                                 ("status", status, "LQT"), ("acquisition", acquisition, "AMR")):
        if len(value) != 1 or value not in allowed:
            raise ValueError(f"{what} must be one of {', '.join(allowed)}, got {value!r}")
    if len(talker) != 2 or not all("A" <= ch <= "Z" or "0" <= ch <= "9" for ch in talker):
        raise ValueError(f"talker must be two upper-case letters or digits, got {talker!r}")
    if range_m is None:
        raise ValueError("range_m is required")
    course = _angle(course_deg, "course_deg")
    head = [f"{talker}TTM", f"{int(number):02d}", _number(float(range_m) / M_PER_NM, 3, "range_m"),
            _angle(bearing_deg, "bearing_deg"), reference,
            _number(speed_kn, 1, "speed_kn"), course, course_reference if course else "",
            _number(None if cpa_m is None else cpa_m / M_PER_NM, 3, "cpa_m"),
            _number(tcpa_min, 1, "tcpa_min", nonneg=False), "N"]
    tail = [status, "R" if reference_target else "", "" if time_utc is None else utc_hhmmss(time_utc),
            acquisition]
    name_text = _name_field(name)
    fixed = len(",".join(head + [""] + tail)) + 4  # "$" + "*hh"
    if fixed > MAX_SENTENCE_CHARS:
        raise ValueError(f"TTM sentence would be {fixed} characters, more than NMEA's {MAX_SENTENCE_CHARS}")
    body = ",".join(head + [name_text[:MAX_SENTENCE_CHARS - fixed]] + tail)
    return f"${body}*{nmea_checksum(body)}"


# the numbers the runner gives its tracks: 1–99. (00 is a valid TTM number, but without tracking
# the runner's per-frame ``target`` numbers, which are then the TTM numbers, start at 1: one range
# for both modes.)
TRACK_NUMBERS = range(1, 100)


def _nearness(range_m: float, track_id: int, holds: bool = False, margin: float = 0.0) -> tuple:
    """Sort key, nearest first: a range that is not a finite number last, ties by track id (one
    order from run to run). A track that ``holds`` a number counts as nearer by ``margin`` (a
    fraction of its range), and wins a tie."""
    r = float(range_m)
    if not math.isfinite(r):
        return (1, 0.0, not holds, track_id)
    return (0, r * (1.0 - margin) if holds else r, not holds, track_id)


class TargetNumbers:
    """TTM target numbers for tracks, frame by frame (the sentence has two digits: 100 at most).

    ``assign(live_ids, ranges_m)`` once per frame. ``live_ids``: every track the tracker still
    holds, coasting ones included; a track not among them has been dropped and its number is free
    again. ``ranges_m``: {track id: range (m)} of the tracks to be sent this frame. Returns
    {track id: number} for those of them that get a number, in the order of ``ranges_m``.

    * A track keeps its number while the tracker holds it. A new track takes the lowest free
      number.
    * A coasting track keeps its number while some are free. A new track that finds none free takes
      the number of the coasting track sent longest ago (counted in ``renumbered``). A vessel in
      view never goes without a number because of tracks that are out of view (they lose theirs when
      a track in view needs it, not when they stop being seen).
    * When one frame has more tracks than there are numbers, the nearest get them (a farther track
      gives its number up), with hysteresis: a track that holds a number keeps it unless a track
      without one is nearer by more than ``keep_margin`` (10 %) of the holder's range. Two vessels
      at about the same range whose order the measurement noise swaps from frame to frame so do not
      pass one number back and forth every frame (each pass an L and a jump on the plotter). Each
      such frame is counted in ``overflow_frames``, its track count in ``overflow_max`` (the most)
      and the tracks left without a number in ``unsent``, so that the run can say so once.

    Lost targets: a receiver keeps showing a number's last target until it is told otherwise, so
    each number that stops being used must be reported once with status L (lost) *before* any
    sentence reuses it. The caller notes what it sent under a number with ``shown(number,
    fields)``; when the number's track loses it (dropped by the tracker, its number taken for a new
    track, a far track in a crowded frame), the number and those last fields move to the lost
    list, which ``take_lost()`` empties: send its L sentences first in the frame's datagrams.
    Without tracks (the frame's own target numbers) ``release_unsent(numbers)`` gives up the shown
    numbers a frame does not send; at the end of a run ``release_all()`` gives up every number.
    Only numbers that were shown are reported, each once.
    """

    def __init__(self, numbers=TRACK_NUMBERS, keep_margin: float = 0.1):
        self.pool = tuple(numbers)
        self.keep_margin = float(keep_margin)
        if not 0.0 <= self.keep_margin < 1.0:
            raise ValueError(f"keep_margin must be in [0, 1), got {keep_margin!r}")
        self._of: dict[int, int] = {}        # track id → its number
        self._sent_at: dict[int, int] = {}   # track id → the last frame (count) it had its number in
        self._shown: dict[int, dict] = {}    # number → the ttm_sentence fields last sent under it
        self._lost: dict[int, dict] = {}     # number given up, not yet reported lost → its last fields
        self._frame = 0
        self.overflow_frames = 0
        self.overflow_max = 0
        self.unsent = 0
        self.renumbered = 0

    def count_overflow(self, wanted: int, numbered: int, in_view: int | None = None) -> int:
        """Count a frame in which ``wanted`` targets were to be sent and ``numbered`` of them had a
        number (also for numbers given elsewhere: the per-frame targets without tracking); returns
        how many went without one. ``in_view``: what the frame's numbering counted, when that is
        not ``wanted`` (without tracking every detection, ranged or not), for ``overflow_max``."""
        left = max(wanted - numbered, 0)
        if left:
            self.overflow_frames += 1
            self.overflow_max = max(self.overflow_max, wanted if in_view is None else in_view)
            self.unsent += left
        return left

    def assign(self, live_ids, ranges_m: dict[int, float]) -> dict[int, int]:
        self._frame += 1
        live = {int(i) for i in live_ids}
        for k in [k for k in self._of if k not in live]:
            self._release(k)
        want = list(ranges_m)
        if self.count_overflow(len(want), min(len(want), len(self.pool))):
            want.sort(key=lambda k: _nearness(ranges_m[k], k, k in self._of, self.keep_margin))
            for k in want[len(self.pool):]:
                if k in self._of:
                    self._release(k)
            want = want[:len(self.pool)]
        wanted = set(want)
        # (both in reverse, so that .pop() takes the lowest free number and the stalest coasting track)
        free = sorted(set(self.pool) - set(self._of.values()), reverse=True)
        coasting = sorted((k for k in self._of if k not in wanted), key=self._sent_at.get, reverse=True)
        for k in want:
            if k in self._of:
                continue
            if free:
                self._of[k] = free.pop()
            else:   # (every number is held and fewer than all by this frame's tracks: one is coasting)
                self._of[k] = self._release(coasting.pop())
                self.renumbered += 1
        for k in want:
            self._sent_at[k] = self._frame
        return {k: self._of[k] for k in ranges_m if k in wanted}

    def _release(self, track: int) -> int:
        """Take ``track``'s number from it; a number that was shown goes to the lost list."""
        number = self._of.pop(track)
        self._sent_at.pop(track, None)
        self._give_up(number)
        return number

    def _give_up(self, number: int) -> None:
        fields = self._shown.pop(number, None)
        if fields is not None:
            self._lost[number] = fields

    def shown(self, number: int, fields: dict) -> None:
        """Note the ``ttm_sentence`` keyword arguments (range_m, bearing_deg, reference, time_utc,
        name, …) just sent under ``number``: its L sentence, when the number is given up, repeats
        them (the target's last known range, bearing and time)."""
        self._shown[int(number)] = dict(fields)

    def release_unsent(self, numbers) -> None:
        """Without tracks: the frame sends ``numbers``; the shown numbers not among them are given up
        (the frame has fewer targets than an earlier one)."""
        keep = {int(n) for n in numbers}
        for n in sorted(set(self._shown) - keep):
            self._give_up(n)

    def release_all(self) -> None:
        """The end of the run: every number is given up (tracks and shown numbers alike)."""
        for k in list(self._of):
            self._release(k)
        for n in sorted(self._shown):
            self._give_up(n)

    def take_lost(self) -> list[tuple[int, dict]]:
        """[(number, the fields last shown under it)] for each number given up since the last call,
        in the order they were given up; each is reported once (the list is emptied)."""
        out = list(self._lost.items())
        self._lost.clear()
        return out


def parse_udp_target(spec: str) -> tuple[str, int]:
    """ "HOST:PORT" → (host, port). HOST: IPv4 address, hostname, or [IPv6]; PORT 1–65535.

    Raises SeaeyeError with what was expected and what was given.
    """
    text = str(spec).strip()
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise SeaeyeError(f"UDP target {spec!r}: expected HOST:PORT, e.g. 127.0.0.1:10110")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    elif ":" in host:
        raise SeaeyeError(f"UDP target {spec!r}: write an IPv6 address in brackets, e.g. [::1]:10110")
    if not host or any(ch.isspace() for ch in host):
        raise SeaeyeError(f"UDP target {spec!r}: bad host {host!r}")
    if not (port_text.isascii() and port_text.isdigit()) or not 1 <= int(port_text) <= 65535:
        raise SeaeyeError(f"UDP target {spec!r}: port must be an integer 1–65535, got {port_text!r}")
    return host, int(port_text)


def _may_connect(host: str) -> bool:
    """False for an address that a connected UDP socket should not be tied to: multicast, and
    the limited broadcast 255.255.255.255 (see TtmSender); True for the rest (unicast, and subnet
    broadcasts, which cannot be told apart without the netmask)."""
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:   # (not expected from getaddrinfo; connecting is what it would do anyway)
        return True
    return not (ip.is_multicast or ip == ipaddress.IPv4Address("255.255.255.255"))


class TtmSender:
    """Sends NMEA sentences to one UDP destination, one datagram per sentence.

    ``TtmSender("HOST:PORT")`` resolves HOST once, here (SeaeyeError when the spec is bad or the
    host cannot be resolved), so that sending does no name look-up. The socket is non-blocking
    and broadcast-enabled (NMEA over UDP is often sent to a subnet's broadcast address). ``send``
    never blocks and never raises for network trouble: a datagram that cannot be sent (buffer full,
    network unreachable, …) is counted in ``errors`` and the exception kept in ``last_error``.
    Use as a context manager, or call ``close()``.

    A unicast destination is ``connect``-ed (``connected``): only then does the system hand a
    datagram's ICMP "port unreachable" (nothing listens there) back to the socket, as
    ConnectionRefusedError on the next send — that send's datagram is not sent and is counted in
    ``errors`` and in ``refused``. (An unconnected socket drops the ICMP: a receiver that is not
    running went unnoticed.) Multicast and the limited broadcast 255.255.255.255 stay unconnected
    (no ICMP comes back from them, and a connected socket gains nothing); a subnet broadcast
    address cannot be told from a unicast one without the netmask, so it is connected too, which
    works with SO_BROADCAST set (hosts send no ICMP errors for broadcasts, RFC 1122). Should
    connect() itself fail (no route yet, a system that refuses it), the socket stays unconnected
    and sends as before.
    """

    def __init__(self, spec: str):
        self.spec = str(spec)
        host, port = parse_udp_target(spec)
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM, proto=socket.IPPROTO_UDP)
        except (socket.gaierror, UnicodeError) as e:
            raise SeaeyeError(f"UDP target {spec!r}: cannot resolve host {host!r} ({e})") from None
        # Prefer IPv4 when a name resolves to both (most chart plotters listen on IPv4).
        family, _, _, _, address = sorted(infos, key=lambda i: i[0] != socket.AF_INET)[0]
        self.address = address
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        if family == socket.AF_INET:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.connected = False
        if _may_connect(address[0]):
            try:
                self._sock.connect(address)   # (UDP: no packet goes out, it only fixes the peer)
            except OSError:
                pass
            else:
                self.connected = True
        self.sent = 0
        self.errors = 0
        self.refused = 0
        self.last_error: OSError | None = None
        self._closed = False

    def send(self, sentences: str | Iterable[str]) -> int:
        """Send each sentence (a str is one sentence) as one datagram; returns how many went out.

        Each datagram is the sentence's ASCII bytes ending in one CR LF. Raises ValueError only for
        misuse: a closed sender, or a sentence that is not ASCII. "Went out" means the system took
        the datagram, not that anyone received it: a refusal (``refused``) shows on the send after.
        """
        if self._closed:
            raise ValueError("TtmSender is closed")
        if isinstance(sentences, str):
            sentences = [sentences]
        n = 0
        for s in sentences:
            data = (s if s.endswith("\r\n") else s.rstrip("\r\n") + "\r\n").encode("ascii")
            try:
                if self.connected:
                    self._sock.send(data)
                else:
                    self._sock.sendto(data, self.address)
            except OSError as e:  # BlockingIOError (buffer full), unreachable, refused, …
                self.errors += 1
                if isinstance(e, ConnectionRefusedError):
                    self.refused += 1
                self.last_error = e
            else:
                n += 1
        self.sent += n
        return n

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()

    def __enter__(self) -> TtmSender:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"TtmSender({self.spec!r}, sent={self.sent}, errors={self.errors}, refused={self.refused})"
