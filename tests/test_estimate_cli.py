"""`seaeye estimate` end to end: DATASET and folder inputs, ONNX detector, annotate, TTM over UDP,
corrupt frames, bad arguments.

The ONNX model is a constant graph (tests/test_detector_onnx.py builds it) whose one box encloses a
truth vessel of the simulated frame, so the whole path — decoding, waterline, horizon attitude,
ranging, JSON lines, NMEA — is checked against the simulator's truth range and bearing.
"""

from __future__ import annotations

import json
import shutil
import socket

import numpy as np
import pytest

pytest.importorskip("onnx")
pynmea2 = pytest.importorskip("pynmea2")

from conftest import write_mjpg  # noqa: E402
from seaeye_calib.cli import main  # noqa: E402
from test_detector_onnx import BOAT, make_model, v8_output  # noqa: E402


@pytest.fixture(scope="module")
def sd(sd_two_frames):
    return sd_two_frames


def _target(truth):
    """A well-visible truth vessel of frame 0 (largest box between 300 m and 3 km)."""
    cands = [t for t in truth["frames"][0]["targets"] if t["visible"] and t["box"] and 300 < t["range_m"] < 3000]
    return max(cands, key=lambda t: (t["box"][2] - t["box"][0]) * (t["box"][3] - t["box"][1]))


def _model_for_box(path, box, w, h, size=640):
    """A YOLOv8 ONNX model that outputs ``box`` (frame pixels) as a boat, through the letterbox."""
    s = min(size / w, size / h)
    pad_x, pad_y = (size - w * s) / 2, (size - h * s) / 2
    x0, y0, x1, y1 = box
    # frame pixel edge coordinates (-0.5 … W-0.5) → letterbox input pixel edges
    lx0, lx1 = (x0 + 0.5) * s + pad_x, (x1 + 0.5) * s + pad_x
    ly0, ly1 = (y0 + 0.5) * s + pad_y, (y1 + 0.5) * s + pad_y
    return make_model(path, v8_output([(0.5 * (lx0 + lx1), 0.5 * (ly0 + ly1), lx1 - lx0, ly1 - ly0, BOAT, 0.9)]))


def test_dataset_onnx_ttm_annotate(sd, tmp_path):
    out, truth = sd
    t = _target(truth)
    x0, y0, x1, y1 = t["box"]
    model = _model_for_box(tmp_path / "m.onnx", (x0 - 1, y0 - 1, x1 + 1, y1 + 1), 704, 576)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    port = rx.getsockname()[1]
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    det = tmp_path / "d.jsonl"
    rc = main(["estimate", "--camera", str(cam), str(out), "-o", str(det), "--detector", f"onnx:{model}",
               "--annotate", str(tmp_path / "ann"), "--nmea-udp", f"127.0.0.1:{port}", "--no-progress"])
    assert rc == 0
    recs = [json.loads(line) for line in det.read_text().splitlines()]
    assert len(recs) == 2  # the constant model finds the same box in both frames
    r = recs[0]
    for key in ("frame", "time_utc", "box", "score", "class", "u", "v", "range_m", "range_near_m", "range_far_m",
                "range_sigma_m", "rel_bearing_deg", "bearing_sigma_deg", "pitch_deg", "roll_deg"):
        assert key in r, key
    assert r["frame"] == truth["frames"][0]["file"] and r["time_utc"] == truth["frames"][0]["time_utc"]
    assert r["class"] == "boat" and r["attitude"] == "horizon"
    # the waterline found in the real frame to within a pixel of the truth (docs/detector.md gives
    # its statistics); the range is the camera's at that pixel and this frame's attitude, and near truth
    assert r["waterline"] == "edge" and abs(r["v"] - t["v"]) < 1.0, (r["v"], t["v"])
    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.geometry import camera as camgeom
    s, _ = camgeom.uv_to_range_bearing(camera_from_dict(truth["camera"]).camera, r["u"], r["v"],
                                       np.radians(r["pitch_deg"]), np.radians(r["roll_deg"]))
    assert r["range_m"] == pytest.approx(float(s), rel=2e-4)  # u, v and attitude are rounded in the file
    assert abs(r["range_m"] / t["range_m"] - 1) < 0.12, (r["range_m"], t["range_m"])
    assert abs(r["rel_bearing_deg"] - t["rel_bearing_deg"]) < 0.3
    assert abs(r["pitch_deg"] - truth["frames"][0]["pitch_deg"]) < 0.1
    assert abs(r["roll_deg"] - truth["frames"][0]["roll_deg"]) < 0.1
    assert r["range_near_m"] < r["range_m"] < r["range_far_m"]
    # one TTM per target per frame, parsed by pynmea2, range in NM, relative bearing in [0, 360)
    got = [rx.recv(4096).decode("ascii") for _ in range(2)]
    rx.close()
    # with tracking each sentence carries the record's track: its number, filtered range and
    # bearing, and "Q" (being acquired) in its first frames (the constant box lands on two different
    # edges in the two frames, 1.9 km and 0.9 km: two tracks)
    assert [int(pynmea2.parse(line.strip()).data[0]) for line in got] == [1, 2]   # the lowest free TTM numbers
    for line, rec in zip(got, recs):
        msg = pynmea2.parse(line.strip())
        assert msg.sentence_type == "TTM"
        fields = msg.data
        assert float(fields[1]) == pytest.approx(rec["track_range_m"] / 1852.0, abs=6e-4)
        assert float(fields[2]) == pytest.approx(rec["track_rel_bearing_deg"] % 360.0, abs=0.06)
        assert fields[3] == "R" and fields[11] == "Q"
    assert len(list((tmp_path / "ann").glob("*.png"))) == 2


def test_folder_with_corrupt_frame_goes_on(sd, tmp_path, capsys):
    out, truth = sd
    folder = tmp_path / "imgs"
    folder.mkdir()
    shutil.copy(out / truth["frames"][0]["file"], folder / "a.jpg")
    (folder / "b.jpg").write_bytes(b"not a jpeg")
    shutil.copy(out / truth["frames"][1]["file"], folder / "c.jpg")
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    t = _target(truth)
    model = _model_for_box(tmp_path / "m.onnx", t["box"], 704, 576)
    det = tmp_path / "d.jsonl"
    rc = main(["estimate", "--camera", str(cam), str(folder), "-o", str(det), "--detector", f"onnx:{model}",
               "--no-progress", "--no-horizon-correction"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "b.jpg: skipped:" in err and "2 frames" in err
    recs = [json.loads(line) for line in det.read_text().splitlines()]
    assert [r["frame"] for r in recs] == ["a.jpg", "c.jpg"]
    assert all(r["attitude"] == "nominal" and "time_utc" not in r for r in recs)


def test_a_frame_the_detector_fails_on_is_reported_and_the_run_goes_on(sd, tmp_path):
    """A detector that raises on one frame's content (a bug): that frame is reported with the error
    and the first failure's traceback, the frames before and after it keep their records."""
    import io

    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.estimate.job import make_detector, run_estimate

    out, truth = sd
    folder = tmp_path / "imgs"
    folder.mkdir()
    for name, k in (("a.jpg", 0), ("b.jpg", 1), ("c.jpg", 0)):
        shutil.copy(out / truth["frames"][k]["file"], folder / name)
    inner = make_detector("classical")

    class Flaky:
        name = "flaky"

        def __init__(self):
            self.calls = 0

        def detect(self, image, scene):
            self.calls += 1
            if self.calls == 2:
                raise IndexError("index 7 is out of bounds for axis 0 with size 7")
            return inner.detect(image, scene)

    log = io.StringIO()
    det = tmp_path / "d.jsonl"
    s = run_estimate([str(folder)], camera_from_dict(truth["camera"]), output=str(det), detector=Flaky(),
                     progress=False, log=log)
    text = log.getvalue()
    assert "b.jpg: skipped: processing failed: IndexError: index 7" in text
    assert "Traceback" in text and "in detect" in text
    assert s.frames == 2 and s.unreadable == 1
    assert sum(s.attitude_counts.values()) == 2   # (the failed frame is not counted)
    frames = {json.loads(line)["frame"] for line in det.read_text().splitlines()}
    assert frames == {"a.jpg", "c.jpg"}


def _corner_box_detector(boxes):
    """A detector that returns the same boxes (frame pixels) on every frame."""
    from seaeye_calib.vision.detection import Detection

    class Fixed:
        name = "fixed"

        def detect(self, image, scene):
            return [Detection(box=tuple(map(float, b)), score=0.9, label="boat") for b in boxes]

    return Fixed()


def test_a_run_that_processes_no_frame_leaves_an_earlier_output_as_it_was(sd, tmp_path, capsys):
    """Pointed at a folder of unreadable frames, `seaeye estimate` exits 1 and the previous run's
    detections.jsonl at OUTPUT is still there, unchanged (it was replaced by an empty file)."""
    out, truth = sd
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "x.jpg").write_bytes(b"not a jpeg")
    (folder / "y.png").write_bytes(b"")
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    det = tmp_path / "d.jsonl"
    det.write_text('{"frame": "earlier"}\n')
    assert main(["estimate", "--camera", str(cam), str(folder), "-o", str(det), "--no-progress"]) == 1
    assert det.read_text() == '{"frame": "earlier"}\n'
    err = capsys.readouterr().err
    assert "no frame could be processed" in err
    # the summary does not claim a write ("0 frames, 0 targets → d.jsonl")
    summary = [x for x in err.splitlines() if x.startswith("seaeye estimate: 0 frames")]
    assert len(summary) == 1 and "→" not in summary[0], err
    assert f"nothing written ({det} left as it was)" in summary[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "cam.json", "d.jsonl"]   # no temporary left
    # frames of another size, no earlier OUTPUT: no zero timings, no "left as it was" for a file
    # that never was, and the error says what to give
    import cv2
    small = tmp_path / "small"
    small.mkdir()
    cv2.imwrite(str(small / "f.png"), np.zeros((288, 384, 3), np.uint8))
    new = tmp_path / "new.jsonl"
    assert main(["estimate", "--camera", str(cam), str(small), "-o", str(new), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "seaeye estimate: 0 frames processed; nothing written; 1 frames skipped" in err, err
    assert "left as it was" not in err and "detector 0.0 ms" not in err and not new.exists()
    assert "the camera is for 704×576); give the camera file of the camera these frames come from" in err, err


def test_two_folders_are_two_sequences_with_frame_names_of_their_own(sd, tmp_path):
    """Two folder INPUTs with the same file names: each frame is named by its folder too (else
    records and annotated pictures of both collide), and the second folder starts afresh — its
    first frame's vessels start new tracks (tracks, attitude and horizon prior carried over before)."""
    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.estimate.job import run_estimate

    out, truth = sd
    for d in ("A", "B"):   # (frame 0 twice: a still scene, which the fixed box keeps one track)
        (tmp_path / d).mkdir()
        for k in (0, 1):
            shutil.copy(out / truth["frames"][0]["file"], tmp_path / d / f"{k}.jpg")
    t = _target(truth)
    det = tmp_path / "d.jsonl"
    s = run_estimate([str(tmp_path / "A"), str(tmp_path / "B")], camera_from_dict(truth["camera"]),
                     output=str(det), detector=_corner_box_detector([t["box"]]), progress=False,
                     annotate_dir=str(tmp_path / "ann"))
    recs = [json.loads(line) for line in det.read_text().splitlines()]
    names = [r["frame"] for r in recs]
    assert s.frames == 4 and names == [str(tmp_path / d / f"{k}.jpg") for d in "AB" for k in (0, 1)]
    assert [r["track_updates"] for r in recs] == [1, 2, 1, 2]
    assert len(list((tmp_path / "ann").glob("*.png"))) == 4


def test_a_frame_whose_picture_fails_keeps_its_records_and_the_run_goes_on(sd, tmp_path, monkeypatch):
    """The side outputs of a frame failing — a box the annotation cannot draw (a NaN box from a
    detector: the Detector protocol is public), or the picture's writing itself — cost that frame's
    picture at most, never the run's records (the whole output was lost)."""
    import io

    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.estimate import job
    from seaeye_calib.estimate.job import run_estimate

    out, truth = sd
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in (0, 1):
        shutil.copy(out / truth["frames"][k]["file"], folder / f"{k}.jpg")
    t = _target(truth)
    cam = camera_from_dict(truth["camera"])
    nan_box = _corner_box_detector([t["box"], (float("nan"), 10.0, 20.0, 30.0)])
    det = tmp_path / "d.jsonl"
    s = run_estimate([str(folder)], cam, output=str(det), detector=nan_box, progress=False,
                     annotate_dir=str(tmp_path / "ann"))
    # the NaN box is no detection (dropped by the runner): one record a frame, the pictures drawn
    assert s.frames == 2 and s.notes == [] and len(det.read_text().splitlines()) == 2
    assert len(list((tmp_path / "ann").glob("*.png"))) == 2

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(job, "annotate", broken)
    log = io.StringIO()
    s = run_estimate([str(folder)], cam, output=str(det), detector=nan_box, progress=False,
                     annotate_dir=str(tmp_path / "ann2"), log=log)
    assert s.frames == 2 and len(det.read_text().splitlines()) == 2
    assert [n for n, _ in s.notes] == ["0.jpg", "1.jpg"] and "No space left on device" in log.getvalue()


@pytest.fixture()
def signal_handlers():
    """SIGINT's and SIGTERM's handlers put back after the test (the command leaves them ignored
    once a signal ended its run: it is about to exit)."""
    import signal
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in old.items():
        signal.signal(s, h)


def test_sigterm_ends_the_run_with_the_frames_so_far_written(sd, tmp_path, monkeypatch, capsys, signal_handlers):
    """SIGTERM — how a service manager stops a day's run — ends it as Ctrl-C does: the frames
    processed so far are in OUTPUT (before, the temporary file was left and OUTPUT never made)."""
    import os
    import signal

    from seaeye_calib.estimate.runner import Runner

    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    real = Runner.process
    calls = []

    def process(self, image, **kw):
        calls.append(kw.get("frame"))
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self, image, **kw)

    monkeypatch.setattr(Runner, "process", process)
    det = tmp_path / "d.jsonl"
    rc = main(["estimate", "--camera", str(cam), str(out), str(out), "-o", str(det), "--no-progress"])
    assert rc == 0 and "INTERRUPTED" in capsys.readouterr().err
    frames = {json.loads(line)["frame"] for line in det.read_text().splitlines()}
    assert frames == {truth["frames"][0]["file"]} and len(calls) == 2
    # (the command exits: from the first signal on, the next ones are ignored, up to its very end)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


def test_a_reader_that_closes_stdout_ends_the_run_cleanly(sd, tmp_path):
    """`seaeye estimate … -o - | head -1`: once the reader has gone the run stops as at an
    interrupt — exit 0, the summary saying so, no traceback (it was a BrokenPipeError traceback,
    exit 1, and another at the interpreter's exit)."""
    import os
    import subprocess
    import sys
    out, truth = sd
    folder = tmp_path / "f"
    folder.mkdir()
    for k in range(6):   # (copies of a frame with several detections: every frame writes lines)
        shutil.copy(out / truth["frames"][0]["file"], folder / f"{k}.jpg")
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    p = subprocess.Popen([sys.executable, "-m", "seaeye_calib", "estimate", "--camera", str(cam), str(folder),
                          "-o", "-", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=os.environ | {"PYTHONDONTWRITEBYTECODE": "1"})
    first = p.stdout.readline()
    p.stdout.close()   # (head -1 exits)
    err = p.stderr.read().decode()
    rc = p.wait(timeout=300)
    assert json.loads(first)["frame"] == "0.jpg"
    assert rc == 0 and "Traceback" not in err and "Exception ignored" not in err, err
    assert "stdout closed by its reader: the run stopped there" in err and "frames, " in err, err


def test_an_output_that_is_a_folder_is_refused_before_the_run(sd, tmp_path, capsys, monkeypatch):
    """-o DIR (an existing folder): refused at once, exit 2 (a bad argument), with the path — the
    whole run went by before an IsADirectoryError traceback, its records lost. run_estimate refuses
    it too (SeaeyeError), before any frame."""
    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.errors import SeaeyeError
    from seaeye_calib.estimate.job import run_estimate
    from seaeye_calib.estimate.runner import Runner

    def no_frame(*a, **k):
        raise AssertionError("a frame was processed")

    monkeypatch.setattr(Runner, "process", no_frame)
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    folder = tmp_path / "adir"
    folder.mkdir()
    with pytest.raises(SystemExit) as exit_:
        main(["estimate", "--camera", str(cam), str(out), "-o", str(folder), "--no-progress"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"-o/--output: {folder}: is a folder" in err and "Traceback" not in err, err
    assert list(folder.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["adir", "cam.json"]
    with pytest.raises(SeaeyeError, match="is a folder"):
        run_estimate([str(out)], camera_from_dict(truth["camera"]), output=str(folder), progress=False)


def test_ttm_sentences_that_cannot_be_sent_are_reported_once(sd, tmp_path, capsys, monkeypatch):
    """A network that is down (every datagram refused, ENETUNREACH) does not stop the run, and the
    run says so once, with the count (it was silent: the sender counted the errors, nobody read them),
    and once as soon as it happens, with the frame (a bridge run may end days later)."""
    import errno
    from seaeye_calib.nav import ttm

    class Unreachable(socket.socket):
        def sendto(self, *a):
            raise OSError(errno.ENETUNREACH, "Network is unreachable")
    monkeypatch.setattr(ttm.socket, "socket", Unreachable)
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    det = tmp_path / "d.jsonl"
    assert main(["estimate", "--camera", str(cam), str(out), "-o", str(det), "--nmea-udp", "127.0.0.1:10110",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert err.count("TTM sentences could not be sent") == 1 and "unreachable" in err
    first = [x for x in err.splitlines() if "TTM sentences are failing" in x]
    assert len(first) == 1 and "from frame frames/frame_0000" in first[0] and "unreachable" in first[0], err
    assert err.index(first[0]) < err.index("seaeye estimate: 2 frames")
    assert det.read_text().strip()


def test_video_frame_times_past_year_9999_are_refused_before_any_frame(sd, tmp_path, capsys):
    """--start-time + index / --fps beyond what a UTC date can hold is refused up front (exit 1,
    nothing written); it ended the run with a traceback at that frame, losing the frames before."""
    import cv2
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    vid = write_mjpg(tmp_path / "v.avi", cv2.imread(str(out / truth["frames"][0]["file"])), 3)
    det = tmp_path / "d.jsonl"
    for extra in (["--start-time", "9999-12-31T23:59:59Z", "--fps", "0.5"], ["--start-time", "2020-06-01T10:00:00Z",
                                                                             "--fps", "1e-300"]):
        assert main(["estimate", "--camera", str(cam), str(vid), "-o", str(det), "--no-progress", *extra]) == 1
        assert "past year 9999" in capsys.readouterr().err and not det.exists()
    assert main(["estimate", "--camera", str(cam), str(vid), "-o", str(det), "--no-progress",
                 "--start-time", "9999-12-31T23:59:50Z", "--fps", "0.5"]) == 0   # the last frame at …:59:54
    assert [json.loads(x)["time_utc"] for x in det.read_text().splitlines()][-1].startswith("9999-12-31T23:59:54")


def test_bad_arguments(sd, tmp_path, capsys):
    """Bad arguments exit 2 (INTERFACES.md), before anything is read or written; a model that
    cannot be read is a failed job (1)."""
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    base = ["estimate", "--camera", str(cam), str(out), "-o", str(tmp_path / "d.jsonl")]
    for extra, message in ((["--detector", "yolo"], "unknown detector"),
                           (["--detector", "onnx:"], "needs a model file"),
                           (["--nmea-udp", "nohost"], "expected HOST:PORT"),
                           (["--nmea-udp", "127.0.0.1:70000"], "port must be an integer"),
                           (["--start-time", "yesterday"], "--start-time"),
                           (["--fps", "0"], "--fps"),
                           (["--fps", "nan"], "--fps")):
        with pytest.raises(SystemExit) as e:
            main(base + extra)
        assert e.value.code == 2, extra
        assert message in capsys.readouterr().err, extra
    assert main(base + ["--detector", f"onnx:{tmp_path / 'missing.onnx'}"]) == 1
    assert "missing.onnx" in capsys.readouterr().err
    assert not (tmp_path / "d.jsonl").exists()
    with pytest.raises(SystemExit) as e:
        main(["estimate", str(out), "-o", "x.jsonl"])  # --camera missing
    assert e.value.code == 2


def test_detector_options_reach_the_detector(sd, tmp_path):
    """--detector-option sets a detector's settings: max_detections=1 leaves one box per frame
    where the default finds several; ONNX keywords reach the OnnxDetector."""
    from seaeye_calib.estimate.job import make_detector
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    per_frame = {}
    for name, extra in (("default", []), ("one", ["--detector-option", "max_detections=1"])):
        det = tmp_path / f"{name}.jsonl"
        assert main(["estimate", "--camera", str(cam), str(out), "-o", str(det), "--no-progress", *extra]) == 0
        rows = [json.loads(line) for line in det.read_text().splitlines()]
        per_frame[name] = [sum(r["frame"] == f["file"] for r in rows) for f in truth["frames"]]
    assert max(per_frame["default"]) > 1
    assert per_frame["one"] == [min(n, 1) for n in per_frame["default"]]
    d = make_detector("classical", options=["fine_strip_m=0", "max_work_width=5e2", "k_high=6.5", "max_length_m=inf"])
    assert (d.settings.fine_strip_m, d.settings.max_work_width, d.settings.k_high) == (0.0, 500, 6.5)
    assert type(d.settings.max_work_width) is int and d.settings.max_length_m == float("inf")
    w, h = truth["camera"]["imagersize"]
    model = tmp_path / "m.onnx"
    _model_for_box(model, _target(truth)["box"], w, h)
    o = make_detector(f"onnx:{model}", options=["conf_threshold=0.6", "nms_iou=0.3", "layout=YOLOv8",
                                                "max_detections=7"])
    assert (o.conf_threshold, o.nms_iou, o.layout, o.max_detections) == (0.6, 0.3, "yolov8", 7)
    from seaeye_calib.estimate.job import ONNX_OPTIONS
    assert ONNX_OPTIONS["input_size"]("640x384") == (640, 384) and ONNX_OPTIONS["input_size"]("320") == 320


@pytest.mark.parametrize("spec,option,message", [
    ("classical", "fine_strip", "expected NAME=VALUE"),
    ("classical", "strip_m=0", "no such setting; it has: above_frac"),
    ("classical", "max_work_width=1.5", "max_work_width='1.5': not a whole number"),
    ("classical", "max_work_width=inf", "not a whole number"),
    ("classical", "k_high=high", "k_high='high': not a number"),
    ("classical", "k_high=nan", "not a number"),
    ("classical", "max_work_width=0", "max_work_width must be a whole number ≥ 1"),
    ("classical", "bg_blocks=30", "bg_blocks must be odd"),
    ("classical", "fine_above_frac=-1", "fine_above_frac must be a number ≥ 0"),
    ("classical", ["k_high=6", "k_high=7"], "'k_high' given twice"),
    ("onnx", "input_size=big", "input_size='big': not a valid value"),
    ("onnx", "conf_threshold=2", "conf_threshold must be in [0, 1)"),
    ("onnx", "fine_strip_m=0", "no such setting; it has: conf_threshold"),
])
def test_bad_detector_options_are_refused_before_any_frame(sd, tmp_path, capsys, spec, option, message):
    out, truth = sd
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    if spec == "onnx":
        w, h = truth["camera"]["imagersize"]
        _model_for_box(tmp_path / "m.onnx", _target(truth)["box"], w, h)
        spec = f"onnx:{tmp_path / 'm.onnx'}"
    det = tmp_path / "d.jsonl"
    opts = [x for o in ([option] if isinstance(option, str) else option) for x in ("--detector-option", o)]
    assert main(["estimate", "--camera", str(cam), str(out), "-o", str(det), "--detector", spec, *opts,
                 "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not det.exists()


def test_a_frames_csv_time_that_is_not_one_is_said(sd, tmp_path, capsys):
    """A frames.csv time that does not parse: the run goes on, its record keeps the text, and one
    line says so with the count and the first (it was silent; match flags the same line)."""
    import shutil
    out, truth = sd
    ds = tmp_path / "ds"
    shutil.copytree(out, ds)
    lines = (ds / "frames.csv").read_text().splitlines()
    name = lines[1].split(",")[0]
    lines[1] = f"{name},not-a-time"
    (ds / "frames.csv").write_text("\n".join(lines) + "\n")
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(truth["camera"]))
    det = tmp_path / "d.jsonl"
    assert main(["estimate", "--camera", str(cam), str(ds), "-o", str(det), "--no-progress"]) == 0
    err = capsys.readouterr().err
    note = [x for x in err.splitlines() if "not an ISO 8601 UTC time" in x]
    assert len(note) == 1 and "1 frame(s)" in note[0] and f"first: {name}, 'not-a-time'" in note[0], err
    recs = [json.loads(x) for x in det.read_text().splitlines()]
    assert {r["time_utc"] for r in recs if r["frame"] == name} == {"not-a-time"}   # (the frame has records)
