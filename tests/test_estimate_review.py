"""`seaeye estimate`, the session-17 review's four defects, each end to end and at its own unit:

1. TTM target numbers: coasting tracks no longer starve the tracks in view, a dropped track's
   number is reused, and with more tracks in view than the 99 numbers the nearest are sent and the
   run says so once;
2. a truncated video's unreadable tail is reported once, with the count, not a line a frame;
3. a second interrupt while the run shuts down keeps the frames written so far (it lost the file),
   and the command ignores it (exit 0 and the summary, as after one);
4. detections without a range are counted by why at the end of the run, with what to do.

and the session-18 review's: every signal after the first is ignored by the command up to its
exit (none was after its run() returned; a third "ended it at once" only outside the commit); a
signal inside the commit, just after its replace, keeps the output (the commit done again, the
replace not twice: it failed with FileNotFoundError); in a crowded frame a TTM number stays
with its track against one hardly nearer (tests/test_ttm.py); without tracking the overflow line
counts the detections.

Frames are copies of one simulated thesis-sd frame (704 × 576, horizon near row 150–185), with a
fixed-box detector where the boxes matter.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import write_mjpg
from seaeye_calib.cli import main


@pytest.fixture(scope="module")
def sd(sd_two_frames):
    return sd_two_frames


def _frames(sd, folder, n):
    """A folder of ``n`` copies of the dataset's first frame (no times: 1 s apart for the tracks)."""
    out, truth = sd
    folder.mkdir()
    for k in range(n):
        shutil.copy(out / truth["frames"][0]["file"], folder / f"{k:03d}.jpg")
    return folder


def _camera(sd):
    from seaeye_calib.camera_file import camera_from_dict
    return camera_from_dict(sd[1]["camera"])


class _Boxes:
    """A detector that returns ``per_call[k]`` (frame-pixel boxes) on its k-th call."""

    name = "boxes"

    def __init__(self, per_call):
        self.per_call, self.calls = per_call, 0

    def detect(self, image, scene):
        from seaeye_calib.vision.detection import Detection
        boxes = self.per_call[min(self.calls, len(self.per_call) - 1)]
        self.calls += 1
        return [Detection(box=tuple(map(float, b)), score=0.9, label="boat") for b in boxes]


def _grid(u0, u1, rows, ncols, w=10.0, h=7.0):
    """Boxes on a grid: ``ncols`` columns between u0 and u1, bottoms on ``rows`` (sea rows)."""
    return [(u - w / 2, v - h, u + w / 2, v) for v in rows for u in np.linspace(u0, u1, ncols)]


# -- 1. TTM target numbers ----------------------------------------------------------------------

def test_target_numbers_coasting_tracks_give_way_and_dropped_ones_are_reused():
    from seaeye_calib.nav.ttm import TargetNumbers
    nums = TargetNumbers()
    first = nums.assign(range(1, 100), {k: 1000.0 + k for k in range(1, 100)})
    assert sorted(first.values()) == list(range(1, 100))
    # tracks 1–5 leave the view (coasting: the tracker still holds them), then 6–99 too, and 5 new
    # tracks come into view: they get numbers — those of the tracks sent longest ago, 1–5
    assert nums.assign(range(1, 100), {k: 1000.0 for k in range(6, 100)}) == {k: first[k] for k in range(6, 100)}
    live = list(range(1, 105))
    got = nums.assign(live, {k: 500.0 for k in range(100, 105)})
    assert sorted(got.values()) == sorted(first[k] for k in range(1, 6)) and nums.renumbered == 5
    # a dropped track's number is free again, and taken before any coasting track's
    dropped = 50
    got = nums.assign([k for k in live if k != dropped] + [200], {200: 700.0})
    assert got == {200: first[dropped]} and nums.renumbered == 5 and nums.overflow_frames == 0
    # more tracks in view than numbers: the nearest 99 get them, the farther give theirs up
    ranges = {k: 10_000.0 - k for k in range(300, 450)}
    got = nums.assign(list(ranges), ranges)
    assert set(got) == set(sorted(ranges, key=ranges.get)[:99]) and len(set(got.values())) == 99
    assert (nums.overflow_frames, nums.overflow_max, nums.unsent) == (1, 150, 51)


def test_many_tracks_every_track_in_view_is_sent_or_the_nearest_and_the_run_says_so(sd, tmp_path, monkeypatch):
    """Frame 1: 60 vessels on the left; frame 2: 60 others on the right (frame 1's coast on, live):
    all 60 are sent — the coasting tracks held 60 of the 99 numbers, and 21 of the new tracks got
    none. Frame 3: 120 vessels in view: the 99 nearest are sent, and the run says so once."""
    from seaeye_calib.estimate.job import run_estimate
    from seaeye_calib.nav import ttm

    class Sink:
        """TtmSender's interface; keeps each frame's sentences."""

        def __init__(self, spec):
            self.frames, self.sent, self.errors, self.last_error = [], 0, 0, None
            sinks.append(self)

        def send(self, sentences):
            self.frames.append(list(sentences))
            self.sent += len(self.frames[-1])
            return len(self.frames[-1])

        def close(self):
            pass

    sinks = []
    monkeypatch.setattr(ttm, "TtmSender", Sink)
    rows = np.linspace(270.0, 470.0, 6)
    # (farthest first: the detector's order is not the order of nearness)
    left, right = _grid(20, 330, rows[::-1], 10), _grid(380, 690, rows[::-1], 10)
    crowd = _grid(20, 690, np.linspace(300.0, 560.0, 8)[::-1], 15)
    log = io.StringIO()
    det = tmp_path / "d.jsonl"
    s = run_estimate([str(_frames(sd, tmp_path / "f", 3))], _camera(sd), output=str(det),
                     detector=_Boxes([left, right, crowd]), nmea_udp="127.0.0.1:10110", progress=False, log=log)
    recs = [json.loads(x) for x in det.read_text().splitlines()]
    by_frame = [[r for r in recs if r["frame"] == f"{k:03d}.jpg"] for k in range(3)]
    assert s.frames == 3 and [len(f) for f in by_frame] == [60, 60, 120]
    assert all(r["range_m"] is not None and r["track"] is not None for r in recs)
    # one send a frame, and one at the end of the run: the numbers still shown, lost (status L)
    lost, sent = _split_lost(sinks[0].frames)
    numbers = [[int(x.split(",")[1]) for x in f] for f in sent]
    assert all(len(set(n)) == len(n) and set(n) <= set(range(1, 100)) for n in numbers)
    assert [len(f) for f in sent] == [60, 60, 99, 0]
    # frame 2: the 21 new tracks that took coasting tracks' numbers sent those numbers' L first
    assert len(lost[0]) == 0 and len(lost[1]) == 21
    assert len(lost[3]) == 99
    holders = []   # after each send, the tracks that hold a number
    lost_tracks, shown_tracks = _check_lost_before_reuse(sinks[0].frames, by_frame, holders)
    assert len(lost_tracks) == sum(map(len, lost)) and set(lost_tracks) == shown_tracks
    # frame 3: the 99 nearest tracks, a track that held a number counted 10 % nearer (it keeps its
    # number against one hardly nearer; most of the 120 go on from tracks of frames 1–2 that have one)
    # (TTM ranges: NM, 3 decimals)
    assert sum(r["track"] in holders[1] for r in by_frame[2]) > 80
    sent_nm = sorted(float(x.split(",")[2]) for x in sent[2])
    nearest = sorted(by_frame[2], key=lambda r: r["track_range_m"] * (0.9 if r["track"] in holders[1] else 1.0))
    nearest_nm = sorted(r["track_range_m"] / 1852.0 for r in nearest[:99])
    assert np.allclose(sent_nm, nearest_nm, atol=6e-4)
    assert not np.allclose(sent_nm, sorted(r["track_range_m"] / 1852.0 for r in by_frame[2])[:99], atol=6e-4)
    text = log.getvalue()
    assert [x for x in text.splitlines() if "TTM target numbers" in x] == text.splitlines()[:1], text
    assert ("in 1 frame(s), up to 120 in one: the 99 nearest tracks were sent (a track keeps its number "
            "against one less than 10% nearer), 21 sentence(s) left out") in text
    assert "a coasting track (out of view) gave its number to a new one" in text   # (21 in frame 2 alone)
    assert s.run_notes and s.notes == []


def test_without_tracking_the_overflow_note_counts_the_detections_and_the_ranged_left_out():
    """--no-tracking: 120 detections in a frame, the first 40 without a range: 80 to send, fewer
    than the 99 numbers, yet 21 are not (their per-frame ``target`` is 100–120: the numbers count
    every detection). The note said "more targets in view than the 99 TTM target numbers … up to 80
    in one"; it now names the 120 detections and the 21 ranged targets numbered beyond 99."""
    from seaeye_calib.estimate.job import _send_ttm, _ttm_overflow_note
    from seaeye_calib.nav.ttm import TargetNumbers

    class Sink:
        sent = 0

        def send(self, sentences):
            self.sent += len(sentences)

    recs = [{"target": i + 1, "range_m": None if i < 40 else 1000.0 + i, "rel_bearing_deg": 1.0}
            for i in range(120)]
    nums, sink = TargetNumbers(), Sink()
    _send_ttm(sink, recs, 1591005600.0, None, nums)
    assert sink.sent == 59 and (nums.overflow_frames, nums.overflow_max, nums.unsent) == (1, 120, 21)
    note = _ttm_overflow_note(nums, tracking=False)
    assert note.startswith("more than 99 detections in 1 frame(s), up to 120 in one") and "up to 80" not in note
    assert note.endswith("21 ranged target(s) numbered beyond 99 were not sent"), note
    # a frame of 120 detections whose ranged ones are all numbered 1–99 leaves nothing out
    nums = TargetNumbers()
    _send_ttm(sink, [r | {"range_m": 1000.0 if r["target"] <= 99 else None} for r in recs], None, None, nums)
    assert (nums.overflow_frames, nums.unsent) == (0, 0)


def _split_lost(sends):
    """Each send's sentences apart: ([status-L ones], [the others]), every one parsed by pynmea2 with
    its checksum checked; within a send every L comes before the others."""
    import pynmea2
    lost, other = [], []
    for f in sends:
        status = [pynmea2.parse(x, check=True).status for x in f]
        n_lost = status.count("L")
        assert status[:n_lost] == ["L"] * n_lost, status   # (the L ones first, in datagram order)
        lost.append(f[:n_lost])
        other.append(f[n_lost:])
    return lost, other


def _check_lost_before_reuse(sends, by_frame, holders=None):
    """Replays the sentence stream as a plotter sees it: each Q/T sentence's track found from the
    frame's records (its range and bearing); a number that goes to another track must have had
    one L, with the last range and bearing sent under it, before; an L ends one holding of a number
    (none for a number not held: none twice), and at the end every number is lost. (A track can be
    lost twice, under two numbers: a coasting track whose number went to a new one, seen again.)
    Returns ([lost track, …] in order, {every track sent under a number}); ``holders`` gets, after
    each send, the set of tracks that hold a number."""
    import pynmea2
    held, lost_tracks, shown = {}, [], set()   # held: number → (track, its range, bearing, time fields)
    for k, f in enumerate(sends):
        recs = by_frame[k] if k < len(by_frame) else []
        for x in f:
            m = pynmea2.parse(x, check=True)
            fields = (m.data[1], m.data[2], m.data[13])
            if m.status == "L":
                assert m.target_number in held and held[m.target_number][1:] == fields, x
                lost_tracks.append(held.pop(m.target_number)[0])
                continue
            nm, brg = float(m.distance), float(m.bearing)
            match = [r["track"] for r in recs if abs(r["track_range_m"] / 1852.0 - nm) < 6e-4
                     and abs((r["track_rel_bearing_deg"] - brg + 180.0) % 360.0 - 180.0) < 0.06]
            assert len(set(match)) == 1, (x, match)
            if m.target_number in held:
                assert held[m.target_number][0] == match[0], f"number reused before its L: {x}"
            held[m.target_number] = (match[0], *fields)
            shown.add(match[0])
        if holders is not None:
            holders.append({t for t, *_ in held.values()})
    assert held == {}
    return lost_tracks, shown


def _dataset(sd, folder, times):
    """A DATASET folder: one copy of the simulated frame per time (frames.csv: the UTC times)."""
    out, truth = sd
    (folder / "frames").mkdir(parents=True)
    rows = ["file,time_utc"]
    for k, when in enumerate(times):
        shutil.copy(out / truth["frames"][0]["file"], folder / "frames" / f"{k:03d}.jpg")
        rows.append(f"frames/{k:03d}.jpg,{when}")
    (folder / "frames.csv").write_text("\n".join(rows) + "\n")
    return folder


def _free_udp_port() -> int:
    """A loopback UDP port nobody listens on (bound, to be given one, then closed)."""
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# a vessel at A, then — 20 s later, past the tracker's max_coast_s (10 s) — another at B
_A_THEN_B = ([[(300, 300, 330, 320)], [(520, 330, 550, 350)]],
             ["2020-06-01T10:00:00Z", "2020-06-01T10:00:20Z"])


def test_a_dropped_track_is_reported_lost_before_its_number_goes_to_another_vessel(sd, tmp_path):
    """Over UDP to a listening receiver (every sentence arrives): the second vessel's track takes
    number 01, freed by the dropped first one; the datagram before it is 01 with status L and the
    first vessel's last range, bearing and time (it went without: the plotter saw 01 jump to the
    other vessel). At the end of the run 01 is reported lost too; each once."""
    import socket

    import pynmea2

    from seaeye_calib.estimate.job import run_estimate
    boxes, times = _A_THEN_B
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    try:
        det, log = tmp_path / "d.jsonl", io.StringIO()
        s = run_estimate([str(_dataset(sd, tmp_path / "ds", times))], _camera(sd), output=str(det),
                         detector=_Boxes(boxes), nmea_udp=f"127.0.0.1:{rx.getsockname()[1]}", progress=False,
                         log=log)
        got = []   # (loopback: every datagram is in the receiver's buffer when the run returns)
        rx.settimeout(0.5)
        while True:
            try:
                got.append(rx.recv(2048).decode("ascii"))
            except socket.timeout:
                break
    finally:
        rx.close()
    recs = [json.loads(x) for x in det.read_text().splitlines()]
    assert [r["track"] for r in recs] == [1, 2] and s.run_notes == [] and s.notes == []
    assert all(x.endswith("\r\n") for x in got)
    msgs = [pynmea2.parse(x.strip(), check=True) for x in got]
    assert [(m.target_number, m.status) for m in msgs] == [(1, "Q"), (1, "L"), (1, "Q"), (1, "L")]
    # each L repeats the last distance, bearing, time and name sent for its vessel
    # (data: the 15 fields; 11 is the status)
    for lost, last in ((msgs[1], msgs[0]), (msgs[3], msgs[2])):
        assert lost.data[:11] + lost.data[12:] == last.data[:11] + last.data[12:]
    assert msgs[0].distance != msgs[2].distance and str(msgs[1].timestamp) == "10:00:00+00:00"


def test_a_receiver_that_is_not_listening_is_reported_once_at_the_end(sd, tmp_path):
    """--nmea-udp to a loopback port nobody listens on: the refusals (ICMP port unreachable, on
    the connected socket) are counted and the run says so once, naming the address (it said
    nothing: the unconnected socket never heard of them)."""
    from seaeye_calib.estimate.job import run_estimate
    boxes, times = _A_THEN_B
    port = _free_udp_port()
    log = io.StringIO()
    s = run_estimate([str(_dataset(sd, tmp_path / "ds", times))], _camera(sd), output=str(tmp_path / "d.jsonl"),
                     detector=_Boxes(boxes), nmea_udp=f"127.0.0.1:{port}", progress=False, log=log)
    lines = [x for x in log.getvalue().splitlines() if "TTM sentences could not be sent" in x]
    assert len(lines) == 1 and s.run_notes and s.frames == 2, log.getvalue()
    assert lines[0].startswith(f"  --nmea-udp 127.0.0.1:{port}: ")
    # (sends [Q], [L, Q], [L]: each refusal fails the send after the datagram refused)
    assert " of 4 TTM sentences could not be sent: " in lines[0] and " refused by the receiver " in lines[0]
    assert f"nothing is listening at 127.0.0.1:{port}" in lines[0] and "other error" not in lines[0]
    # … and said as soon as it shows (the send after the first refused datagram: frame 2), not only
    # at the end of a run that may last days
    first = [x for x in log.getvalue().splitlines() if "TTM sentences are failing" in x]
    assert len(first) == 1 and " refused by the receiver " in first[0], log.getvalue()
    assert log.getvalue().index(first[0]) < log.getvalue().index(lines[0])


# -- 2. a truncated video -------------------------------------------------------------------------

def test_skipped_lines_a_run_once_a_single_frame_alone():
    from seaeye_calib.estimate.report import Skip, skipped_lines

    def skip(i, problem="cannot decode this video frame", unreadable=True, clip="0:v.avi"):
        return Skip(f"v.avi#{i}", problem, video="v.avi", index=i, clip=clip, unreadable=unreadable)

    skips = ([skip(3)] + [skip(i) for i in range(10, 14)] + [skip(20, "frame is 640×480, …", False),
                                                           skip(21, "frame is 640×480, …", False)]
             + [skip(i) for i in range(50, 300)] + [Skip("a.jpg", "empty file"), Skip("b.jpg", "empty file")])
    lines = skipped_lines(skips, {"0:v.avi": 300})
    assert lines == [
        "  v.avi#3: skipped: cannot decode this video frame",
        "  v.avi#10: skipped: cannot decode this video frame",
        "  v.avi: frames 10–13 (4 of its 300) could not be read: skipped",
        "  v.avi#20: skipped: frame is 640×480, …",
        "  v.avi: frames 20–21 (2 of its 300) skipped: frame is 640×480, …",
        "  v.avi#50: skipped: cannot decode this video frame",
        "  v.avi: frames 50–299 (250 of its 300) could not be read: skipped (video truncated?)",
        "  a.jpg: skipped: empty file",   # (image files: each its own line, each is another file)
        "  b.jpg: skipped: empty file",
    ]
    # the same video given twice is two sequences: its two runs stay apart
    two = [skip(298), skip(299), skip(0, clip="1:v.avi"), skip(1, clip="1:v.avi")]
    assert len(skipped_lines(two, {"0:v.avi": 300, "1:v.avi": 300})) == 4


def test_a_truncated_video_is_reported_once_with_the_count(sd, tmp_path, capsys):
    """An AVI cut in half (its header still counts every frame): the frames past the cut are
    skipped and counted, in two lines rather than one each; the run's exit status stays 0."""
    import cv2
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    vid = write_mjpg(tmp_path / "v.avi", cv2.imread(str(out / truth["frames"][0]["file"])), 12)
    cut = tmp_path / "cut.avi"
    data = vid.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    cap = cv2.VideoCapture(str(cut))
    n_header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    n_read = 0
    while cap.read()[0]:
        n_read += 1
    cap.release()
    if not 0 < n_read < n_header:
        pytest.skip(f"this OpenCV build reads the cut AVI as {n_read} of {n_header} frames")
    det = tmp_path / "d.jsonl"
    rc = main(["estimate", "--camera", str(cam), str(cut), "-o", str(det), "--no-progress"])
    err = capsys.readouterr().err
    missing = n_header - n_read
    assert rc == 0 and f"{n_read} frames" in err and f"; {missing} frames skipped" in err
    assert err.count("skipped: cannot decode this video frame") == 1, err
    assert (f"{cut}: frames {n_read}–{n_header - 1} ({missing} of its {n_header}) could not be read: "
            "skipped (video truncated?)") in err


# -- 3. an interrupt while the run shuts down ----------------------------------------------------

def _interrupt_at_frame(monkeypatch, k):
    """Runner.process raises KeyboardInterrupt (a first Ctrl-C) on its k-th call."""
    from seaeye_calib.estimate.runner import Runner
    real, calls = Runner.process, []

    def process(self, image, **kw):
        calls.append(kw.get("frame"))
        if len(calls) == k:
            raise KeyboardInterrupt
        return real(self, image, **kw)

    monkeypatch.setattr(Runner, "process", process)


@pytest.fixture()
def default_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt), as the command runs with; SIGINT's and
    SIGTERM's handlers put back afterwards (the command leaves them ignored once interrupted)."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    for s, h in old.items():
        signal.signal(s, h)


def _checkpoints():
    """Python runs signal handlers between bytecodes: give it some (a sleep, which a signal cuts
    short, and a loop)."""
    time.sleep(0.02)
    for _ in range(1000):
        pass


def _signal_after_the_replace(monkeypatch, det, *sigs):
    """os.replace of ``det``, then — once, while the output's commit is still under way — each
    signal of ``sigs`` sent to this process. Returns ``fired`` (non-empty once sent)."""
    real, fired = os.replace, []

    def replace(src, dst, **kw):
        done = real(src, dst, **kw)
        if os.fspath(dst) == str(det) and not fired:
            fired.append(1)
            for sig in sigs:
                os.kill(os.getpid(), sig)
            _checkpoints()
        return done

    monkeypatch.setattr(os, "replace", replace)
    return fired


def test_a_second_interrupt_during_the_shutdown_keeps_the_frames_written(sd, tmp_path, monkeypatch,
                                                                         default_sigint):
    """The first Ctrl-C stops the run at frame 3; a second comes while it shuts down — in the
    progress bar's close, before the output's commit — and a third, a real SIGINT, just after the
    output was moved into place, inside the commit. The two frames written are in OUTPUT (the
    temporary file was removed: every record lost), and no temporary is left."""
    import tqdm

    _interrupt_at_frame(monkeypatch, 3)
    real_close = tqdm.tqdm.close
    fired = []

    def close(self):
        real_close(self)
        if not fired:
            fired.append(1)
            raise KeyboardInterrupt

    monkeypatch.setattr(tqdm.tqdm, "close", close)
    det = tmp_path / "d.jsonl"
    replaced = _signal_after_the_replace(monkeypatch, det, signal.SIGINT)
    _assert_two_frames_kept(_run_interrupted(sd, tmp_path, det), det, fired)
    assert replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.jsonl", "f"]   # no temporary left


def _run_interrupted(sd, tmp_path, det):
    """run_estimate over 4 frames with one box each (interrupted by the test's patches): its
    summary, or None when a KeyboardInterrupt ended it."""
    from seaeye_calib.estimate.job import run_estimate
    try:
        return run_estimate([str(_frames(sd, tmp_path / "f", 4))], _camera(sd), output=str(det),
                            detector=_Boxes([[(300, 300, 330, 320)]]), progress=False, log=io.StringIO())
    except KeyboardInterrupt:
        return None


def _assert_two_frames_kept(s, det, fired):
    assert fired and det.exists(), "the output was lost"
    assert [json.loads(x)["frame"] for x in det.read_text().splitlines()] == ["000.jpg", "001.jpg"]
    assert s is not None and s.interrupted and s.frames == 2


def test_ctrl_c_during_the_final_replace_keeps_the_output(sd, tmp_path, monkeypatch, default_sigint):
    """A real SIGINT arriving while the output is moved into place (after a first Ctrl-C: here just
    after the replace, inside the commit): the commit is finished and the run ends interrupted,
    with its frames. (Its KeyboardInterrupt cut the commit short after the replace, and doing the
    commit again failed on the temporary file, gone: FileNotFoundError.)"""
    _interrupt_at_frame(monkeypatch, 3)
    det = tmp_path / "d.jsonl"
    fired = _signal_after_the_replace(monkeypatch, det, signal.SIGINT)
    _assert_two_frames_kept(_run_interrupted(sd, tmp_path, det), det, fired)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.jsonl", "f"]


def _command(sd, tmp_path, det):
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    return main(["estimate", "--camera", str(cam), str(out), str(out), "-o", str(det), "--no-progress"])


def _signal_at_frame(monkeypatch, k, sig=signal.SIGINT):
    """Runner.process sends ``sig`` to this process on its k-th call (a first Ctrl-C, or SIGTERM)."""
    from seaeye_calib.estimate.runner import Runner
    real, calls = Runner.process, []

    def process(self, image, **kw):
        calls.append(1)
        if len(calls) == k:
            os.kill(os.getpid(), sig)
        return real(self, image, **kw)

    monkeypatch.setattr(Runner, "process", process)


def test_the_command_ignores_every_signal_after_the_first(sd, tmp_path, monkeypatch, capsys, default_sigint):
    """`seaeye estimate`: a real SIGINT at frame 2, then SIGINT, SIGTERM and SIGINT again while the
    output is moved into place, and SIGTERM and SIGINT once the command's run is over (the process
    still exits: JAX's clean-up at exit takes tens of ms): the run ends as after one Ctrl-C — exit
    0, the summary, frame 1 in OUTPUT — and SIGINT and SIGTERM are left ignored. (They were put
    back once the run was over: the last SIGINT gave exit 1, "interrupted", a SIGTERM the process's
    death by it; the docs' third signal that "ends it at once" did not, during the commit.)"""
    from seaeye_calib.commands import estimate as command
    got = []
    signal.signal(signal.SIGTERM, lambda s, f: got.append(s))   # (the process's own, before the run)
    _signal_at_frame(monkeypatch, 2)
    det = tmp_path / "d.jsonl"
    fired = _signal_after_the_replace(monkeypatch, det, signal.SIGINT, signal.SIGTERM, signal.SIGINT)
    real_run = command.run

    def run(args):
        try:
            return real_run(args)
        finally:
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)
            _checkpoints()

    monkeypatch.setattr(command, "run", run)
    rc = _command(sd, tmp_path, det)
    _checkpoints()
    err = capsys.readouterr().err
    assert fired and rc == 0 and "INTERRUPTED (frames so far kept)" in err and "interrupted" not in err, err
    assert {json.loads(x)["frame"] for x in det.read_text().splitlines()} == {sd[1]["frames"][0]["file"]}
    assert got == [], "SIGTERM reached the handler before the run"
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_a_second_signal_after_the_commands_run_is_ignored(sd, tmp_path, monkeypatch, capsys, default_sigint, sig):
    """The second signal lands after the command's run() has returned (its handlers were put back
    there): exit 0 and the summary, as the docs say (it was exit 1 "interrupted" with a traceback
    from JAX's atexit clean-up for SIGINT, and death by SIGTERM, exit 143)."""
    from seaeye_calib.commands import estimate as command
    got = []
    signal.signal(signal.SIGTERM, lambda s, f: got.append(s))   # (the process's own: SIG_DFL would end pytest)
    _signal_at_frame(monkeypatch, 2, sig)
    real_run = command.run

    def run(args):
        try:
            return real_run(args)
        finally:
            os.kill(os.getpid(), sig)   # the second, just after run()
            _checkpoints()

    monkeypatch.setattr(command, "run", run)
    det = tmp_path / "d.jsonl"
    rc = _command(sd, tmp_path, det)
    _checkpoints()
    err = capsys.readouterr().err
    assert rc == 0 and "INTERRUPTED (frames so far kept)" in err and "interrupted" not in err, err
    assert got == [] and signal.getsignal(sig) is signal.SIG_IGN
    assert det.exists()


def test_a_first_signal_during_the_commit_keeps_every_frame(sd, tmp_path, monkeypatch, capsys, default_sigint):
    """`seaeye estimate` whose run is over and whose output is being moved into place when SIGTERM
    comes (a service manager's stop): the commit is finished, and the signal ends the command as
    an interrupt — exit 0, the summary — with every frame in OUTPUT."""
    got = []
    signal.signal(signal.SIGTERM, lambda s, f: got.append(s))
    det = tmp_path / "d.jsonl"
    fired = _signal_after_the_replace(monkeypatch, det, signal.SIGTERM)
    rc = _command(sd, tmp_path, det)
    err = capsys.readouterr().err
    assert fired
    assert rc == 0 and "INTERRUPTED (frames so far kept)" in err and got == [], err
    assert {json.loads(x)["frame"] for x in det.read_text().splitlines()} == {f["file"] for f in sd[1]["frames"]}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_first_signal_while_the_summary_is_printed_changes_nothing(sd, tmp_path, monkeypatch, capsys,
                                                                    default_sigint):
    """SIGINT after the run has returned, its output committed, while the summary is printed: the
    command still ends as the complete run it was — exit 0, every frame, no "interrupted" (it gave
    exit 1 after a summary that said the run was whole) — and, no signal having ended the run,
    Python's handler is back afterwards."""
    from seaeye_calib.commands import estimate as command
    real = command._print_summary

    def summary(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        _checkpoints()
        return real(*a, **kw)

    monkeypatch.setattr(command, "_print_summary", summary)
    det = tmp_path / "d.jsonl"
    rc = _command(sd, tmp_path, det)
    err = capsys.readouterr().err
    assert rc == 0 and "interrupted" not in err.lower(), err
    assert len({json.loads(x)["frame"] for x in det.read_text().splitlines()}) == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_program_ignores_signals_once_its_command_has_returned(tmp_path, monkeypatch, capsys, default_sigint):
    """`seaeye …` as a program (main() on sys.argv): once the command has returned, its outcome
    printed, SIGINT and SIGTERM are ignored to the exit (one in JAX's atexit clean-up gave a
    traceback and exit 1 for a command that had succeeded). Called with a list, from Python,
    the handlers are left as they were."""
    args = ["estimate", "--camera", str(tmp_path / "none.json"), str(tmp_path), "-o", str(tmp_path / "d.jsonl")]
    assert main(args) == 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    monkeypatch.setattr(sys, "argv", ["seaeye", *args])
    assert main() == 1
    assert "none.json" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


def test_the_commands_interrupt_handler_first_ends_then_all_are_ignored(default_sigint):
    """_Interrupts: the first signal raises KeyboardInterrupt and leaves SIGINT and SIGTERM ignored
    (SIG_IGN) from then on; put back only when no signal came. (A third signal was said to end the
    command at once: it did not, during the commit; now none does.)"""
    from seaeye_calib.commands.estimate import _Interrupts
    h = _Interrupts()
    with pytest.raises(KeyboardInterrupt):
        h(signal.SIGINT, None)
    for k in range(3):   # (the third raised: "a third ends it at once")
        try:
            h(signal.SIGINT, None)
        except KeyboardInterrupt:
            pytest.fail(f"signal {k + 2} raised KeyboardInterrupt")
    h = _Interrupts()
    h.install()
    assert signal.getsignal(signal.SIGINT) is h and signal.getsignal(signal.SIGTERM) is h
    with pytest.raises(KeyboardInterrupt):
        h(signal.SIGTERM, None)
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    try:
        h(signal.SIGINT, None)   # (were one already on its way)
        h(signal.SIGINT, None)
    except KeyboardInterrupt:
        pytest.fail("a signal after the first raised KeyboardInterrupt")
    h.uninstall()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    term = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    h = _Interrupts()
    h.install()
    h.uninstall()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler and signal.getsignal(signal.SIGTERM) is term


def test_jsonl_output_a_commit_interrupted_after_the_replace_is_not_done_twice(tmp_path, monkeypatch):
    """A KeyboardInterrupt that gets into the commit just after the replace has the commit done
    again from there: the file is in place, no FileNotFoundError (the replace was done again, from
    a temporary file no longer there)."""
    from seaeye_calib.estimate import outputs
    out = tmp_path / "d.jsonl"
    real, calls = os.replace, []

    def replace(src, dst, **kw):
        calls.append(1)
        real(src, dst, **kw)
        if len(calls) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        with outputs.JsonlOutput(out) as o:
            o.write_frame('{"a":1}\n')
    assert out.read_text() == '{"a":1}\n' and os.listdir(tmp_path) == ["d.jsonl"] and o.committed


def test_jsonl_output_commits_on_interrupt_only(tmp_path, default_sigint):
    """JsonlOutput keeps the frames on KeyboardInterrupt, cut back to whole frames; any other error,
    or no frame, leaves an earlier file as it was and no temporary. atomic_open is unchanged: an
    interrupted job leaves nothing."""
    from seaeye_calib.atomic import atomic_open
    from seaeye_calib.estimate.outputs import JsonlOutput
    out = tmp_path / "d.jsonl"
    out.write_text("earlier\n")
    with pytest.raises(OSError):
        with JsonlOutput(out) as o:
            o.write_frame('{"a":1}\n')
            raise OSError(28, "No space left on device")
    with JsonlOutput(out):
        pass
    assert out.read_text() == "earlier\n" and os.listdir(tmp_path) == ["d.jsonl"]
    with pytest.raises(KeyboardInterrupt):
        with JsonlOutput(out) as o:
            o.write_frame('{"a":1}\n{"a":2}\n')
            o._f.write(b'{"a":3}\n{"a"')   # a frame's write cut short, never counted
            raise KeyboardInterrupt
    assert out.read_text() == '{"a":1}\n{"a":2}\n' and os.listdir(tmp_path) == ["d.jsonl"]
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(tmp_path / "job.csv") as f:
            f.write("a,b\n")
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == ["d.jsonl"]


# -- 4. detections without a range ---------------------------------------------------------------

def test_no_range_reasons():
    from seaeye_calib.estimate.report import NO_RANGE, no_range_line, no_range_reason

    def why(rec, reason="", found=False, rejected=False, correction=True):
        rec = {"range_m": None, "rel_bearing_deg": 3.0, "attitude": "nominal", **rec}
        return no_range_reason(rec, SimpleNamespace(reason=reason), image_horizon=found or rejected,
                               horizon_rejected=rejected, horizon_correction=correction)

    assert why({"range_m": 1200.0}) is None
    assert why({"rel_bearing_deg": None}) == "lens"
    assert why({"attitude": "horizon"}, reason="hull-down", found=True) == "hull-down"
    assert why({}, reason="hull-down", rejected=True) == "hull-down"
    # a box ending above the camera's horizon (no image horizon): the camera's attitude says why
    assert why({}, reason="hull-down", correction=False) == "above-nominal"
    assert why({"attitude": "last-horizon"}, reason="hull-down") == "above-last"
    assert why({"attitude": "horizon"}) == "above-fitted"
    assert why({"attitude": "last-horizon"}) == "above-last"
    assert why({}, rejected=True) == "above-unfitted"
    assert why({}) == "above-no-horizon"
    assert why({}, correction=False) == "above-nominal"
    assert set(NO_RANGE) == {"lens", "hull-down", "above-fitted", "above-last", "above-unfitted",
                             "above-no-horizon", "above-nominal"}
    assert no_range_line({}, 10) is None
    line = no_range_line({"hull-down": 1, "above-nominal": 4}, 10)
    assert line.startswith("seaeye estimate: 5 of 10 detections got no range (range_m null): 4 waterline above")
    assert "; 1 hull-down" in line and line.endswith("horizon, or calibrate the camera")


# the detections.jsonl keys (INTERFACES.md, docs/estimate.md's "Output"): the summary adds none
RECORD_KEYS = {"frame", "time_utc", "box", "score", "class", "u", "v", "range_m", "range_near_m", "range_far_m",
               "range_sigma_m", "rel_bearing_deg", "bearing_sigma_deg", "pitch_deg", "roll_deg", "target",
               "waterline", "waterline_sigma_px", "attitude", "pitch_sigma_deg", "roll_sigma_deg", "track",
               "track_updates", "track_range_m", "track_range_sigma_m", "track_range_rate_mps",
               "track_rel_bearing_deg", "track_bearing_sigma_deg"}


def test_a_datasheet_init_camera_says_why_detections_have_no_range(sd, tmp_path, capsys):
    """With the simulated dataset's INIT camera (a datasheet FOV and mounting guess), whose horizon
    does not fit the frames', most detections get no range: the run says how many and why, once,
    with what to do (it said nothing)."""
    out, _ = sd
    det = tmp_path / "d.jsonl"
    assert main(["estimate", "--camera", str(out / "camera_init.json"), str(out), "-o", str(det),
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    recs = [json.loads(x) for x in det.read_text().splitlines()]
    n = sum(r["range_m"] is None for r in recs)
    assert n and all(set(r) <= RECORD_KEYS for r in recs)
    lines = [x for x in err.splitlines() if "got no range" in x]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"seaeye estimate: {n} of {len(recs)} detections got no range (range_m null): ")
    assert "horizons do not fit the camera" in lines[0] and "calibrate the camera (seaeye calibrate)" in lines[0]


def test_no_horizon_correction_is_named_when_it_leaves_waterlines_above_the_horizon(sd, tmp_path):
    """A box above the horizon (in the sky): with --no-horizon-correction, measured against the
    camera's horizon at the nominal mount, the reason names the option; with horizon correction,
    against the image's horizon, the box is hull-down (no waterline in view)."""
    from seaeye_calib.estimate.job import run_estimate
    from seaeye_calib.estimate.report import no_range_line
    from seaeye_calib.estimate.runner import RunnerSettings
    boxes = [[(300, 300, 330, 320), (340, 110, 360, 120)]]
    folder = _frames(sd, tmp_path / "f", 1)
    for correction, key in ((False, "above-nominal"), (True, "hull-down")):
        s = run_estimate([str(folder)], _camera(sd), output=str(tmp_path / "d.jsonl"), detector=_Boxes(boxes),
                         settings=RunnerSettings(horizon_correction=correction), progress=False, log=io.StringIO())
        assert s.no_range == {key: 1}, (correction, s.no_range)
    assert "--no-horizon-correction" in no_range_line({"above-nominal": 1}, 2)
