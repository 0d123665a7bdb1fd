"""$--TTM sentences against pynmea2 (an independent parser and checksum check) and a UDP loopback."""

from __future__ import annotations

import datetime as dt
import socket
from decimal import Decimal
from functools import reduce

import numpy as np
import pynmea2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seaeye_calib.errors import SeaeyeError
from seaeye_calib.nav.ttm import M_PER_NM, TtmSender, nmea_checksum, parse_udp_target, ttm_sentence, utc_hhmmss


def parse(sentence: str) -> pynmea2.TTM:
    """pynmea2 with check=True raises on a missing or wrong checksum."""
    msg = pynmea2.parse(sentence, check=True)
    assert isinstance(msg, pynmea2.TTM)
    return msg


def independent_checksum(sentence: str) -> str:
    body = sentence[1:sentence.index("*")]
    return "%02X" % reduce(lambda a, b: a ^ b, body.encode("ascii"), 0)


def test_known_sentence_field_by_field():
    s = ttm_sentence(7, 1852.0 * 2.5, -30.0, time_utc=dt.datetime(2020, 6, 1, 10, 0, 0, 40000),
                     name="CAM7", speed_kn=8.25, course_deg=95.04)
    # 2.5 NM; −30° relative = 330.0; speed 8.25 → "8.2" (binary 8.25 is exact, round half even)
    body = "RATTM,07,2.500,330.0,R,8.2,95.0,T,,,N,CAM7,T,,100000.04,A"
    assert s == f"${body}*{independent_checksum('$' + body + '*')}"
    m = parse(s)
    assert (m.target_number, m.distance, m.bearing, m.brg_ref) == (7, Decimal("2.500"), Decimal("330.0"), "R")
    assert (m.dist_unit, m.name, m.status, m.acquisition, m.reference) == ("N", "CAM7", "T", "A", "")
    assert m.timestamp == dt.time(10, 0, 0, 40000, tzinfo=dt.timezone.utc)
    assert m.talker == "RA" and m.sentence_type == "TTM"


def test_all_fields():
    s = ttm_sentence(0, 926.0, 12.0, reference="T", time_utc=0.0, name="X", status="Q", speed_kn=0.0,
                     course_deg=359.99, course_reference="R", cpa_m=1852.0, tcpa_min=-3.25,
                     reference_target=True, acquisition="M", talker="II")
    m = parse(s)
    assert s.startswith("$IITTM,00,0.500,12.0,T,0.0,0.0,R,1.000,-3.2,N,X,Q,R,000000.00,M*")
    assert (m.cog_unit, m.reference, m.acquisition, float(m.time_cpa)) == ("R", "R", "M", -3.2)


@settings(max_examples=300, deadline=None)
@given(number=st.integers(0, 99),
       range_m=st.floats(0.0, 150_000.0),
       bearing_deg=st.floats(-720.0, 720.0),
       reference=st.sampled_from("RT"),
       speed_kn=st.none() | st.floats(0.0, 60.0),
       course_deg=st.none() | st.floats(-360.0, 720.0),
       time_s=st.none() | st.floats(1.5e9, 1.9e9))
def test_round_trip_through_pynmea2(number, range_m, bearing_deg, reference, speed_kn, course_deg, time_s):
    s = ttm_sentence(number, range_m, bearing_deg, reference=reference, speed_kn=speed_kn,
                     course_deg=course_deg, time_utc=time_s, name="CAM")
    assert len(s) + 2 <= 82  # NMEA's limit includes CR LF
    assert s[-2:] == independent_checksum(s)
    m = parse(s)
    assert m.target_number == number and m.brg_ref == reference and m.dist_unit == "N"
    # to the printed precision: half a unit of the last printed digit (+ float slack)
    assert abs(float(m.distance) * M_PER_NM - range_m) <= 0.0005 * M_PER_NM + 1e-9
    b = float(m.bearing)
    assert 0.0 <= b < 360.0
    assert abs((b - bearing_deg + 180.0) % 360.0 - 180.0) <= 0.05 + 1e-9
    if speed_kn is None:
        assert m.speed is None
    else:
        assert abs(float(m.speed) - speed_kn) <= 0.05 + 1e-9
    if course_deg is None:
        assert m.cog is None and m.cog_unit == ""
    else:
        assert 0.0 <= float(m.cog) < 360.0
        assert abs((float(m.cog) - course_deg + 180.0) % 360.0 - 180.0) <= 0.05 + 1e-9
    if time_s is None:
        assert m.timestamp is None
    else:
        t = m.timestamp
        got = t.hour * 3600 + t.minute * 60 + t.second + t.microsecond * 1e-6
        assert abs((got - time_s % 86400 + 43200) % 86400 - 43200) <= 0.005 + 1e-6


@pytest.mark.parametrize("rel_deg, printed", [
    (-0.01, "0.0"), (-0.04, "0.0"), (-0.06, "359.9"), (-12.34, "347.7"), (-90.0, "270.0"),
    (-179.99, "180.0"), (180.0, "180.0"), (0.0, "0.0"), (-0.0, "0.0"), (359.96, "0.0"), (45.55, "45.5"),
])
def test_negative_relative_bearings(rel_deg, printed):
    m = parse(ttm_sentence(1, 1000.0, rel_deg))
    assert str(m.bearing) == printed and m.brg_ref == "R"


@pytest.mark.parametrize("time_utc, text", [
    (dt.datetime(2020, 6, 1, 23, 59, 59, 996000), "000000.00"),  # carries through the day
    (dt.datetime(2020, 6, 1, 9, 59, 59, 994000), "095959.99"),
    (dt.datetime(2020, 6, 1, 12, 0, 0, tzinfo=dt.timezone(dt.timedelta(hours=2))), "100000.00"),
    ("2020-06-01T10:00:00.040Z", "100000.04"),
    (1591005600.04, "100000.04"),  # 2020-06-01T10:00:00.04Z
    (1591005599.999, "100000.00"),
])
def test_time_field(time_utc, text):
    assert utc_hhmmss(time_utc) == text
    assert ttm_sentence(1, 1.0, 0.0, time_utc=time_utc).split(",")[14] == text


def test_name_is_sanitised_and_fits():
    long_name = "NORDIC, *STAR* $ ~ über a name far too long for one NMEA sentence"
    # every field at its widest: only 8 characters of name fit in 80
    s = ttm_sentence(99, 99_000.0, 359.9, reference="T", speed_kn=35.5, course_deg=359.9, cpa_m=99_000.0,
                     tcpa_min=-99.9, time_utc=0.0, reference_target=True, name=long_name)
    assert len(s) == 80 and parse(s).name == "NORDIC_ "
    # the runner's usual sentence (no speed/course/CPA) keeps much more of it
    s = ttm_sentence(5, 3000.0, -20.0, time_utc=0.0, name=long_name)
    name = parse(s).name
    assert len(s) == 80 and name.startswith("NORDIC_ _STAR_ _ _ _ber a name")
    assert not set(name) & set("$*,!\\^~") and name.isascii()


@pytest.mark.parametrize("kwargs", [
    dict(number=100), dict(number=-1), dict(number=1.5), dict(number=True), dict(range_m=-1.0),
    dict(range_m=float("nan")), dict(range_m=float("inf")), dict(bearing_deg=float("nan")),
    dict(reference="M"), dict(status="X"), dict(acquisition="Z"), dict(talker="R"), dict(talker="ra"),
    dict(speed_kn=-1.0), dict(course_reference="X"), dict(time_utc=float("nan")),
])
def test_bad_values_are_refused(kwargs):
    args = dict(number=1, range_m=1000.0, bearing_deg=10.0) | kwargs
    with pytest.raises(ValueError):
        ttm_sentence(args.pop("number"), args.pop("range_m"), args.pop("bearing_deg"), **args)


def test_checksum_helper():
    assert nmea_checksum("GPGLL,5300.97914,N,00259.98174,E,125926,A") == "%02X" % reduce(
        lambda a, b: a ^ b, b"GPGLL,5300.97914,N,00259.98174,E,125926,A", 0)


@pytest.mark.parametrize("spec, expected", [
    ("127.0.0.1:10110", ("127.0.0.1", 10110)), (" localhost:2000 ", ("localhost", 2000)),
    ("chartplotter.local:65535", ("chartplotter.local", 65535)), ("[::1]:10110", ("::1", 10110)),
])
def test_udp_target_ok(spec, expected):
    assert parse_udp_target(spec) == expected


@pytest.mark.parametrize("spec", ["", "127.0.0.1", ":10110", "127.0.0.1:", "127.0.0.1:0", "127.0.0.1:65536",
                                  "127.0.0.1:port", "host:-1", "::1:10110", "my host:10110", "[]:10110",
                                  "127.0.0.1:²", "127.0.0.1:\u0663"])  # (Unicode digits: int() takes one, not the other)
def test_udp_target_bad(spec):
    with pytest.raises(SeaeyeError):
        parse_udp_target(spec)


def test_unresolvable_host():
    with pytest.raises(SeaeyeError, match="cannot resolve"):
        TtmSender("no-such-host.invalid:10110")


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    yield sock
    sock.close()


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_udp_loopback_byte_identical(receiver, host):
    port = receiver.getsockname()[1]
    sentences = [ttm_sentence(i, 500.0 + 37.0 * i, -175.0 + 7.3 * i, time_utc=1591005600.0 + i, name=f"CAM{i}")
                 for i in range(25)]
    with TtmSender(f"{host}:{port}") as tx:
        assert tx.send(sentences) == 25
        assert tx.send(sentences[0] + "\r\n") == 1  # a str is one sentence; CR LF not doubled
        assert (tx.sent, tx.errors) == (26, 0)
    got = [receiver.recv(2048) for _ in range(26)]
    assert got == [(s + "\r\n").encode("ascii") for s in sentences + sentences[:1]]
    for data in got:
        parse(data.decode("ascii"))


class _FailingSocket:
    def __init__(self, exc):
        self.exc = exc

    def sendto(self, data, address):
        raise self.exc

    def send(self, data):   # (a unicast destination's socket is connected: send, not sendto)
        raise self.exc

    def close(self):
        pass


@pytest.mark.parametrize("exc", [BlockingIOError(11, "Resource temporarily unavailable"),
                                 OSError(101, "Network is unreachable")])
def test_send_errors_are_counted_not_raised(exc):
    tx = TtmSender("127.0.0.1:9")
    real, tx._sock = tx._sock, _FailingSocket(exc)
    try:
        assert tx.send([ttm_sentence(1, 100.0, 0.0)] * 3) == 0
        assert (tx.sent, tx.errors, tx.last_error) == (0, 3, exc)
    finally:
        real.close()
        tx.close()
    with pytest.raises(ValueError, match="closed"):
        tx.send("$RATTM")


def test_sender_socket_is_non_blocking():
    with TtmSender("127.0.0.1:9") as tx:
        assert tx._sock.getblocking() is False


def test_tracked_ttm_numbers_and_status():
    """The job's TTM per tracked record: TTM numbers are the lowest free ones (not the track ids),
    kept while the track lives; status Q until ``confirm_updates`` updates, then T."""
    import pynmea2
    from types import SimpleNamespace

    from seaeye_calib.estimate.job import _send_ttm
    from seaeye_calib.estimate.tracking import TrackerSettings
    from seaeye_calib.nav.ttm import TargetNumbers

    class Sink:
        def __init__(self):
            self.sent = []

        def send(self, sentences):
            self.sent += sentences

    # what the job reads of a ``Tracker``: its live tracks' numbers and its settings
    tr = SimpleNamespace(ids=np.array([7, 9, 12]), settings=TrackerSettings())
    rec = lambda track, upd: {"target": 1, "range_m": 1000.0, "track": track, "track_updates": upd,
                              "track_range_m": 926.0, "track_rel_bearing_deg": 10.0}
    sink, nums = Sink(), TargetNumbers()
    _send_ttm(sink, [rec(9, 1), rec(7, 3)], 1591005600.0, tr, nums)
    _send_ttm(sink, [rec(12, 1), rec(7, 4)], 1591005601.0, tr, nums)
    got = [(int(m.data[0]), m.data[11]) for m in (pynmea2.parse(s.strip()) for s in sink.sent)]
    assert got == [(1, "Q"), (2, "T"), (3, "Q"), (2, "T")]
    tr.ids = np.array([7, 12, 13])   # track 9 ended: its number 1 is free again
    _send_ttm(sink, [rec(13, 1)], None, tr, nums)
    assert int(pynmea2.parse(sink.sent[-1].strip()).data[0]) == 1


# -- lost targets: status L once per number given up, before the number is used again -------------

class _Sink:
    """TtmSender's send(): keeps every sentence, and each send (one a frame) apart."""

    def __init__(self):
        self.sent, self.sends = [], []

    def send(self, sentences):
        self.sends.append(list(sentences))
        self.sent += self.sends[-1]
        return len(self.sends[-1])


def _track_rec(track, updates=3):
    """A tracked record whose range names its track (10 m a track: 3-decimal NM tells them apart)."""
    return {"target": 1, "range_m": 1000.0, "track": track, "track_updates": updates,
            "track_range_m": 1000.0 + 10.0 * track, "track_rel_bearing_deg": float(track % 360)}


def _track_of(m) -> int:
    return round((float(m.distance) * M_PER_NM - 1000.0) / 10.0)


def _check_stream(sentences):
    """Replays the sentences as a plotter sees them, number by number: an L names the track that
    held the number (its last range, bearing and time) and ends it; a Q/T sentence of another track
    under a number that is still held fails. Returns ([lost track, …] in order, {number: track held})."""
    held, last, lost = {}, {}, []
    for s in sentences:
        m = parse(s)
        n, track = m.target_number, _track_of(m)
        if m.status == "L":
            assert held.get(n) == track, f"L for {n} does not name its holder {held.get(n)}: {s}"
            assert (m.bearing, m.timestamp, m.name) == last[n], s   # the last values sent under n
            del held[n]
            lost.append(track)
        else:
            assert held.get(n, track) == track, f"number {n} reused by track {track} before its L: {s}"
            held[n] = track
            last[n] = (m.bearing, m.timestamp, m.name)
    return lost, held


def test_lost_tracks_are_reported_once_before_their_number_is_reused():
    """Dropped by the tracker, renumbered (every number held, a new track takes the stalest
    coasting one's), left out of a crowded frame: one L each, in the frame's send, before the
    sentence that reuses the number; none for a coasting track that keeps its number, none twice."""
    from types import SimpleNamespace

    from seaeye_calib.estimate.job import _send_ttm
    from seaeye_calib.estimate.tracking import TrackerSettings
    from seaeye_calib.nav.ttm import TargetNumbers

    sink, nums = _Sink(), TargetNumbers()
    tr = SimpleNamespace(ids=np.array([1, 2, 3]), settings=TrackerSettings())
    t0 = 1591005600.0
    _send_ttm(sink, [_track_rec(1), _track_rec(2), _track_rec(3)], t0, tr, nums)        # numbers 1, 2, 3
    _send_ttm(sink, [_track_rec(1), _track_rec(3)], t0 + 1, tr, nums)                   # 2 coasts: no L
    assert not any(parse(s).status == "L" for s in sink.sent)
    # track 2 dropped (max_coast_s) and new track 4 in view: it takes the free number 2
    tr.ids = np.array([1, 3, 4])
    _send_ttm(sink, [_track_rec(4, 1), _track_rec(1)], t0 + 2, tr, nums)
    frame = [parse(s) for s in sink.sends[-1]]
    assert [(m.target_number, m.status, _track_of(m)) for m in frame] == [(2, "L", 2), (2, "Q", 4), (1, "T", 1)]
    assert frame[0].timestamp == dt.time(10, 0, 0, tzinfo=dt.timezone.utc)   # the time of its last data (t0)
    assert frame[0].distance == Decimal(f"{1020.0 / M_PER_NM:.3f}")          # and its last range
    _send_ttm(sink, [_track_rec(4, 2)], t0 + 3, tr, nums)                      # reported once only
    assert [parse(s).status for s in sink.sends[-1]] == ["Q"]
    # every number held (3 live + 96 new coasting ones), then 2 new tracks: they take the numbers of
    # the tracks sent longest ago (3, then 1), each L in the same send, first
    tr.ids = np.array([1, 3, 4] + list(range(100, 196)))
    _send_ttm(sink, [_track_rec(k) for k in range(100, 196)], t0 + 4, tr, nums)
    tr.ids = np.array(list(tr.ids) + [300, 301])
    _send_ttm(sink, [_track_rec(300, 1), _track_rec(301, 1)], t0 + 5, tr, nums)
    frame = [(m.target_number, m.status, _track_of(m)) for m in map(parse, sink.sends[-1])]
    assert frame == [(3, "L", 3), (1, "L", 1), (3, "Q", 300), (1, "Q", 301)] and nums.renumbered == 2
    # a crowded frame: 95 new nearer tracks (5–99) and the 96 coasting ones (100–195) in view: the
    # nearest 99 are sent — the 96, which hold numbers, counted 10 % nearer (TargetNumbers'
    # hysteresis) —, the farther of them give their numbers up; 4, 300, 301 dropped
    tr.ids = np.array(list(range(5, 100)) + list(range(100, 196)))
    _send_ttm(sink, [_track_rec(k) for k in range(100, 196)] + [_track_rec(k, 1) for k in range(5, 100)],
              t0 + 6, tr, nums)
    key = {k: (1000.0 + 10.0 * k) * (0.9 if k >= 100 else 1.0) for k in range(5, 196)}
    chosen = set(sorted(key, key=lambda k: (key[k], k < 100, k))[:99])
    kept, new = sorted(k for k in chosen if k >= 100), sorted(k for k in chosen if k < 100)
    assert (len(kept), len(new)) == (13, 86)   # (the 9 farthest new ones, 91–99, lose to holders 100–112)
    out = sorted(set(range(100, 196)) - chosen)
    frame = [parse(s) for s in sink.sends[-1]]
    assert [m.status for m in frame] == ["L"] * (len(out) + 3) + ["T"] * len(kept) + ["Q"] * len(new)
    assert sorted(_track_of(m) for m in frame[:len(out) + 3]) == [4] + out + [300, 301]
    assert [_track_of(m) for m in frame[len(out) + 3:]] == kept + new
    # the run's end: every number still shown, once
    from seaeye_calib.estimate.job import _lost_sentences
    nums.release_all()
    sink.send(_lost_sentences(nums))
    assert [parse(s).status for s in sink.sends[-1]] == ["L"] * 99 and _lost_sentences(nums) == []
    lost, held = _check_stream(sink.sent)
    # every track that had a number is reported lost exactly once (1 + 2 on the way, those of the
    # crowded frame, 99 at the end)
    assert held == {} and len(lost) == len(set(lost)) == 1 + 2 + len(out) + 3 + 99
    assert set(lost) == {1, 2, 3, 4, 300, 301} | set(range(100, 196)) | set(new)


def test_frame_numbers_left_over_are_reported_lost():
    """Without tracking the numbers are each frame's own target numbers: a frame with fewer targets
    than the last reports the numbers left over lost, once; a number in use again is not."""
    from seaeye_calib.estimate.job import _send_ttm
    from seaeye_calib.nav.ttm import TargetNumbers

    def rec(target, range_m):
        return {"target": target, "range_m": range_m, "rel_bearing_deg": -10.0 * target}

    sink, nums = _Sink(), TargetNumbers()
    _send_ttm(sink, [rec(1, 1000.0), rec(2, 2000.0), rec(3, 3000.0)], 0.0, None, nums)
    _send_ttm(sink, [rec(1, 1100.0)], 1.0, None, nums)
    got = [(m.target_number, m.status, float(m.distance) * M_PER_NM) for m in map(parse, sink.sends[-1])]
    assert [g[:2] for g in got] == [(2, "L"), (3, "L"), (1, "T")]
    assert np.allclose([g[2] for g in got], [2000.0, 3000.0, 1100.0], atol=1.0)
    assert parse(sink.sends[-1][0]).timestamp == dt.time(0, 0, 0, tzinfo=dt.timezone.utc)
    _send_ttm(sink, [rec(1, 1200.0), rec(2, 900.0)], 2.0, None, nums)   # 2 in use again: no L
    _send_ttm(sink, [], 3.0, None, nums)                               # none in view: both lost
    assert [(parse(s).target_number, parse(s).status) for s in sink.sends[-2:][0]] == [(1, "T"), (2, "T")]
    assert [(parse(s).target_number, parse(s).status) for s in sink.sends[-1]] == [(1, "L"), (2, "L")]
    from seaeye_calib.estimate.job import _lost_sentences
    nums.release_all()
    assert _lost_sentences(nums) == []   # nothing shown is left


# -- a receiver that is not listening --------------------------------------------------------------

def test_crowded_frames_a_number_stays_with_its_track_against_one_hardly_nearer():
    """100 tracks in view, one more than the numbers: the two farthest at about one range, their
    order swapped by the noise every frame. The number stays with the track that has it (it went
    to the other one every frame: each time an L and the plotter's target jumping between two
    vessels); a newcomer more than 10 % nearer than the farthest holder takes its number."""
    from seaeye_calib.nav.ttm import TargetNumbers
    nums = TargetNumbers()
    live = list(range(1, 102))
    holder = []
    for f in range(6):
        r = {k: 1000.0 + k for k in range(1, 99)}
        r[99], r[100] = (5000.0, 5000.1) if f % 2 == 0 else (5000.1, 5000.0)
        got = nums.assign(live, r)
        assert len(got) == 99 and len(set(got.values())) == 99
        holder.append((99 in got, 100 in got))
        nums.shown(got.get(99, got.get(100)), {"range_m": 5000.0, "bearing_deg": 0.0})
    assert holder == [(True, False)] * 6 and nums.take_lost() == [] and nums.unsent == 6
    # within the margin the holder keeps it; beyond, the nearer newcomer takes it (and the L goes first)
    number = got[99]
    r[99], r[100] = 5000.0, 4600.0
    assert 99 in nums.assign(live, r)
    r[100] = 4400.0
    got = nums.assign(live, r)
    assert 99 not in got and got[100] == number and [n for n, _ in nums.take_lost()] == [number]
    # a track without a finite range never keeps a number against one with a range
    r[100] = float("nan")
    got = nums.assign(live, r)
    assert 100 not in got and got[99] == number
    with pytest.raises(ValueError, match="keep_margin"):
        TargetNumbers(keep_margin=1.0)


def _free_udp_port() -> int:
    """A loopback UDP port nobody listens on (bound, to be given one, then closed)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_receiver_that_is_not_listening_is_counted_as_refused():
    """Unicast: the socket is connected, so the ICMP "port unreachable" of one datagram fails the
    next send (ConnectionRefusedError), counted in errors and refused; nothing raises (an
    unconnected socket never heard of it: errors 0)."""
    port = _free_udp_port()
    with TtmSender(f"127.0.0.1:{port}") as tx:
        got = [tx.send(ttm_sentence(i, 100.0 * i, 0.0)) for i in range(1, 7)]
        assert tx.errors >= 1 and isinstance(tx.last_error, ConnectionRefusedError)
        assert tx.refused == tx.errors and tx.sent + tx.errors == 6 and sum(got) == tx.sent
        assert tx.connected and "refused=" in repr(tx)


def test_a_listening_receiver_still_gets_every_sentence_one_by_one(receiver):
    port = receiver.getsockname()[1]
    sentences = [ttm_sentence(i, 300.0 * i, 5.0 * i) for i in range(1, 11)]
    with TtmSender(f"127.0.0.1:{port}") as tx:
        assert [tx.send(s) for s in sentences] == [1] * 10 and tx.errors == 0
        assert tx.connected and tx.refused == 0
    assert [receiver.recv(2048) for _ in sentences] == [(s + "\r\n").encode("ascii") for s in sentences]


@pytest.mark.parametrize("host", ["255.255.255.255", "239.255.10.110", "[ff02::1]"])
def test_broadcast_and_multicast_senders_are_not_connected(host):
    try:
        tx = TtmSender(f"{host}:10110")
    except SeaeyeError:
        pytest.skip(f"{host} does not resolve here (no IPv6?)")
    with tx:
        assert not tx.connected
        if tx._sock.family == socket.AF_INET:
            assert tx._sock.getsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST) == 1


def _subnet_broadcast() -> str | None:
    """The broadcast address of a non-loopback IPv4 interface (Linux SIOCGIFBRDADDR), or None."""
    try:
        import fcntl
        import struct
    except ImportError:
        return None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _, name in socket.if_nameindex():
            if name == "lo":
                continue
            try:
                res = fcntl.ioctl(s.fileno(), 0x8919, struct.pack("256s", name.encode()[:15]))
            except OSError:
                continue
            addr = socket.inet_ntoa(res[20:24])
            if addr not in ("0.0.0.0", "255.255.255.255"):
                return addr
    return None


@pytest.mark.parametrize("kind", ["subnet", "limited"])
def test_broadcast_still_reaches_a_listener(kind):
    """A subnet broadcast address is connected (it cannot be told from unicast), with SO_BROADCAST:
    the datagrams still go out and a local listener on the wildcard address gets them (the system
    loops broadcasts back); 255.255.255.255 stays unconnected and works as before."""
    host = _subnet_broadcast() if kind == "subnet" else "255.255.255.255"
    if host is None:
        pytest.skip("no IPv4 interface with a broadcast address")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("", 0))
        rx.settimeout(3.0)
        sentences = [ttm_sentence(i, 1000.0, 10.0 * i) for i in range(1, 4)]
        with TtmSender(f"{host}:{rx.getsockname()[1]}") as tx:
            assert tx.connected == (kind == "subnet")
            n = tx.send(sentences)
            if n == 0 and isinstance(tx.last_error, OSError) and kind == "limited":
                pytest.skip(f"no route for the limited broadcast here ({tx.last_error})")
            assert n == 3 and tx.errors == 0
        assert [rx.recv(2048) for _ in sentences] == [(s + "\r\n").encode("ascii") for s in sentences]
