"""``seaeye estimate`` as a library call: frames in, detections.jsonl (and friends) out.

Frames are streamed one at a time (vision/horizon_io.py). An unreadable or wrong-sized frame is
reported and skipped; the run goes on. The JSON lines go to a temporary file that replaces the output
only at the end, so a reader never sees half a file; an interrupted run (Ctrl-C) still keeps every
frame finished before the interrupt. ``-`` as output streams the lines to stdout instead (for a live
bridge feed).
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from seaeye_calib.atomic import atomic_open
from seaeye_calib.camera_file import CameraFile
from seaeye_calib.errors import SeaeyeError
from seaeye_calib.estimate.outputs import annotate, jsonl_line
from seaeye_calib.estimate.runner import Runner, RunnerSettings
from seaeye_calib.nav.timeutil import format_iso_utc, parse_iso_utc


@dataclass
class EstimateSummary:
    frames: int
    unreadable: int
    detections: int
    attitude_counts: dict
    per_frame_ms: dict
    seconds: float
    interrupted: bool
    problems: list  # (frame, problem): frames skipped
    notes: list = field(default_factory=list)  # (frame, note): frames whose pictures or TTM failed

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _size(text: str):
    """An ONNX input size: "640" (square) or "640x384" (width × height)."""
    w, sep, h = text.lower().partition("x")
    return int(w) if not sep else (int(w), int(h))


# the OnnxDetector keywords a --detector-option may set (classes has its own --classes)
ONNX_OPTIONS = {"conf_threshold": float, "nms_iou": float, "input_size": _size, "layout": str.lower,
                "max_detections": int}


def make_detector(spec: str, *, classes: tuple[str, ...] | None = ("boat",), options=()):
    """Detector for a ``--detector`` value: ``classical`` or ``onnx:PATH`` (a bad model fails here,
    before any frame is read). ``classes``: class names an ONNX model's detections are kept for.
    ``options``: "NAME=VALUE" strings (``--detector-option``), for classical a ``ClassicalSettings``
    field, for onnx one of ``ONNX_OPTIONS``; an unknown name, a name given twice, a bad value or
    settings the detector refuses are a DetectorSpecError."""
    import dataclasses

    from seaeye_calib.vision.detector_classical import ClassicalDetector, ClassicalSettings
    from seaeye_calib.vision.detector_onnx import DetectorSpecError, parse_detector_spec, split_detector_spec
    spec = spec or "classical"
    kind, _ = split_detector_spec(spec)
    types = ({f.name: int if f.type in (int, "int") else float for f in dataclasses.fields(ClassicalSettings)}
             if kind == "classical" else ONNX_OPTIONS)
    kw = detector_options(options, types, kind)
    try:
        return parse_detector_spec(spec, classes=classes, **kw) or ClassicalDetector(**kw)
    except SeaeyeError:
        raise
    except ValueError as e:  # the settings' own checks (ClassicalSettings, OnnxDetector's keywords)
        raise DetectorSpecError(f"detector options {', '.join(options)}: {e}") from None


def detector_options(pairs, types: dict, kind: str) -> dict:
    """{name: value} from "NAME=VALUE" strings, each value converted by ``types[name]`` (int: a
    whole number, "1e3" too; float: any number but NaN, inf included)."""
    from seaeye_calib.vision.detector_onnx import DetectorSpecError
    out = {}
    for text in pairs or ():
        name, sep, value = str(text).partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise DetectorSpecError(f"detector option {text!r}: expected NAME=VALUE, e.g. fine_strip_m=0")
        if name not in types:
            raise DetectorSpecError(f"detector option {name!r}: the {kind} detector has no such setting; "
                                    f"it has: {', '.join(sorted(types))}")
        if name in out:
            raise DetectorSpecError(f"detector option {name!r} given twice ({out[name]!r} and {value!r})")
        conv = types[name]
        try:
            if conv in (int, float):
                x = float(value)
                if math.isnan(x) or conv is int and not (math.isfinite(x) and x.is_integer()):
                    raise ValueError
                out[name] = conv(x)
            else:
                out[name] = conv(value)
        except ValueError:
            what = {int: "a whole number", float: "a number"}.get(conv, "a valid value (e.g. input_size=640 or 640x384)")
            raise DetectorSpecError(f"detector option {name}={value!r}: not {what}") from None
    return out


def _video_times(refs, start_time: str | None, fps: float | None):
    """Frame time per video frame, index / frame rate: ({id(ref): UNIX s} with --start-time added
    (empty without it), {id(ref): s from the video's start} for the tracks (empty for a video
    whose rate is unknown, without --start-time))."""
    t0 = parse_iso_utc(start_time) if start_time else None
    rates = {}
    out, rel = {}, {}
    for r in refs:
        if r.video is None:
            continue
        if r.video not in rates:
            rate = fps
            if not rate:
                cap = cv2.VideoCapture(str(r.video))
                rate = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
                cap.release()
            if not rate or not math.isfinite(rate) or rate <= 0:
                if t0 is not None:
                    raise SeaeyeError(f"{r.video}: the video has no frame rate; give --fps")
                rate = None
            rates[r.video] = rate
        if rates[r.video] is not None:
            rel[id(r)] = r.index / rates[r.video]
            if t0 is not None:
                out[id(r)] = t0 + rel[id(r)]
    if out:
        # the frame times only grow with the index: checked once here, the last (per video) is the
        # largest (--fps 1e-300 or a start near 9999-12-31 would end the run at that frame)
        last = max(out.values())
        try:
            format_iso_utc(last)
        except (OverflowError, ValueError):
            raise SeaeyeError(f"--start-time + frame index / frame rate reaches {last:.6g} s, past year 9999: "
                              "check --start-time and --fps") from None
    return out, rel


class _TtmNumbers:
    """TTM target numbers (1–99) for tracks: a track keeps its number while the tracker has it; a
    new one takes the lowest free number (none free: it is not sent)."""

    def __init__(self):
        self.of: dict[int, int] = {}

    def numbers(self, live_ids, track_ids) -> dict[int, int]:
        live = set(int(i) for i in live_ids)
        self.of = {k: n for k, n in self.of.items() if k in live}
        used = set(self.of.values())
        for k in track_ids:
            if k not in self.of:
                free = next((n for n in range(1, 100) if n not in used), None)
                if free is None:
                    continue
                self.of[k] = free
                used.add(free)
        return {k: self.of[k] for k in track_ids if k in self.of}


class _NothingDone(Exception):
    """No frame was processed: the output is not written (an earlier file stays as it was)."""


def run_estimate(inputs: list[str], camera_file: CameraFile, *, output: str, detector=None,
                 settings: RunnerSettings | None = None, annotate_dir: str | None = None,
                 nmea_udp: str | None = None, start_time: str | None = None, fps: float | None = None,
                 progress: bool = True, log=None) -> EstimateSummary:
    """Run the detector runner over INPUT frames; write detections.jsonl to ``output``."""
    from tqdm import tqdm

    from seaeye_calib.vision import horizon_io as hio

    if start_time:
        try:
            parse_iso_utc(start_time)
        except ValueError as e:
            raise SeaeyeError(f"--start-time: {e}") from None
    refs = hio.list_frames(inputs)
    vtimes, vrel = _video_times(refs, start_time, fps)
    ttm_numbers = _TtmNumbers()
    runner = Runner(camera_file, detector if detector is not None else make_detector("classical"), settings)
    cam = camera_file.camera
    ann = Path(annotate_dir) if annotate_dir else None
    if ann is not None:
        ann.mkdir(parents=True, exist_ok=True)
    sender = None
    if nmea_udp:
        from seaeye_calib.nav.ttm import TtmSender
        sender = TtmSender(nmea_udp)
    problems, notes, failures, n_det, interrupted = [], [], [], 0, False
    t_start = time.perf_counter()
    to_stdout = output == "-"

    def loop(out):
        nonlocal n_det, interrupted
        bar = tqdm(total=len(refs), unit="frame", file=sys.stderr, disable=(not progress) or None,
                   desc="estimate", leave=False, dynamic_ncols=True)
        last_clip = None
        overlay_names = hio.OverlayNames()
        try:
            for fr in hio.iter_frames(refs):
                bar.update(1)
                name = fr.ref.name
                if fr.image is None:
                    problems.append((name, fr.problem))
                    continue
                h, w = fr.image.shape[:2]
                if (w, h) != tuple(cam.imagersize):
                    problems.append((name, f"frame is {w}×{h}, the camera is for "
                                           f"{cam.imagersize[0]}×{cam.imagersize[1]}"))
                    continue
                # the frame's time, once: UNIX s from frames.csv or --start-time (an unreadable
                # frames.csv time counts as none, the record keeps it as written), else the
                # video's own clock for the tracks
                t_utc, t_unix = fr.ref.time_utc, None
                if t_utc:
                    try:
                        t_unix = parse_iso_utc(t_utc)
                    except ValueError:
                        t_unix = None
                elif id(fr.ref) in vtimes:
                    t_unix = vtimes[id(fr.ref)]
                    t_utc = format_iso_utc(t_unix)
                if fr.ref.clip != last_clip and last_clip is not None:
                    runner.new_sequence()   # another video or folder: nothing carries over
                last_clip = fr.ref.clip
                try:
                    res = runner.process(fr.image, frame=name, time_utc=t_utc,
                                         time_s=t_unix if t_unix is not None else vrel.get(id(fr.ref)))
                except Exception as e:  # noqa: BLE001 — one frame's failure must not stop a day's run
                    # a bug met on one frame's content (the detector, a degenerate box…): that frame
                    # is reported and skipped, the first failure's traceback kept for the report
                    problems.append((name, f"processing failed: {type(e).__name__}: {e}"))
                    if not failures:
                        failures.append(traceback.format_exc())
                    continue
                # one write per frame: an interrupt between two records leaves no half a frame
                out.write("".join(jsonl_line(rec) for rec in res.records))
                if to_stdout:
                    out.flush()
                n_det += len(res.records)
                # the side outputs of one frame failing (a full disk for the pictures, a box the
                # annotation cannot draw) is that frame's note, not the end of the run's records
                try:
                    if sender is not None:
                        _send_ttm(sender, res.records, t_unix, runner.tracker, ttm_numbers)
                    if ann is not None:
                        ok, buf = cv2.imencode(".png", annotate(fr.image, res, frame=name))
                        if ok:
                            with atomic_open(ann / overlay_names(name), "wb") as f:
                                f.write(buf.tobytes())
                except Exception as e:  # noqa: BLE001
                    notes.append((name, f"{'annotation or TTM' if sender is not None else 'annotation'} "
                                        f"failed: {type(e).__name__}: {e}"))
                if bar.n % 10 == 0 and runner.timings.frames:
                    bar.set_postfix(targets=n_det, refresh=False)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()

    try:
        if to_stdout:
            loop(sys.stdout)
        else:
            try:
                with atomic_open(output, "w") as f:
                    loop(f)
                    if runner.timings.frames == 0:
                        raise _NothingDone   # a run that processed no frame leaves an earlier file as it was
            except _NothingDone:
                pass
    finally:
        if sender is not None:
            sender.close()
            if sender.errors:
                notes.append((f"--nmea-udp {nmea_udp}", f"{sender.errors} of {sender.errors + sender.sent} TTM "
                              f"sentences could not be sent ({sender.last_error})"))
    for name, problem in problems:
        print(f"  {name}: skipped: {problem}", file=log or sys.stderr)
    for name, note in notes:
        print(f"  {name}: {note}", file=log or sys.stderr)
    if failures:
        print("seaeye estimate: the first frame that failed, for a bug report (with that frame):\n"
              + failures[0].rstrip(), file=log or sys.stderr)
    tm = runner.timings
    return EstimateSummary(frames=tm.frames, unreadable=len(problems), detections=n_det,
                           attitude_counts=dict(runner.counts), per_frame_ms=tm.per_frame_ms(),
                           seconds=time.perf_counter() - t_start, interrupted=interrupted,
                           problems=problems, notes=notes)


def _send_ttm(sender, records, t_unix: float | None, tracker=None, numbers: _TtmNumbers | None = None):
    """One TTM per ranged record: with ``tracker``, per tracked record — its track's number
    (``numbers``), filtered range and bearing, status Q until ``confirm_updates`` updates, then T —
    and none for a ranged record without a track; without, the frame's own target number and values."""
    from datetime import datetime, timezone

    from seaeye_calib.nav.ttm import ttm_sentence
    when = None if t_unix is None else datetime.fromtimestamp(t_unix, tz=timezone.utc)
    sentences = []
    num = {}
    if tracker is not None:
        num = numbers.numbers(tracker.ids, [rec["track"] for rec in records if rec.get("track") is not None])
    for rec in records:
        if rec.get("range_m") is None:
            continue
        if tracker is not None:
            number = num.get(rec.get("track"))
            if number is not None:
                sentences.append(ttm_sentence(
                    number, rec["track_range_m"], rec["track_rel_bearing_deg"], reference="R", time_utc=when,
                    name=f"CAM{number:02d}",
                    status="T" if rec["track_updates"] >= tracker.settings.confirm_updates else "Q"))
        elif rec["target"] <= 99:
            sentences.append(ttm_sentence(rec["target"], rec["range_m"], rec["rel_bearing_deg"], reference="R",
                                          time_utc=when, name=f"CAM{rec['target']:02d}"))
    if sentences:
        sender.send(sentences)
