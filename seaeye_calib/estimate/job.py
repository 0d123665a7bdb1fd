"""``seaeye estimate`` as a library call: frames in, detections.jsonl (and friends) out.

Frames are streamed one at a time (vision/horizon_io.py). An unreadable or wrong-sized frame is
reported and skipped; the run goes on. The JSON lines go to a temporary file that replaces the output
only at the end, so a reader never sees half a file; an interrupted run (Ctrl-C, SIGTERM) still keeps
every frame finished before the interrupt, also when a second interrupt comes while it shuts down
(outputs.JsonlOutput). ``-`` as output streams the lines to stdout instead (for a live bridge feed);
a reader that closes it (``| head``) ends the run as an interrupt does (``stdout_closed``).
"""

from __future__ import annotations

import collections
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from seaeye_calib.atomic import atomic_open
from seaeye_calib.camera_file import CameraFile
from seaeye_calib.errors import SeaeyeError
from seaeye_calib.estimate.outputs import JsonlOutput, annotate, jsonl_line
from seaeye_calib.estimate.report import NoRangeTally, Skip, skipped_lines
from seaeye_calib.estimate.runner import Runner, RunnerSettings
from seaeye_calib.nav.timeutil import format_iso_utc, parse_iso_utc
from seaeye_calib.nav.ttm import TargetNumbers
from seaeye_calib.stdio import stdout_to_devnull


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
    run_notes: list = field(default_factory=list)  # (what, note): the run's, not a frame's (TTM)
    no_range: dict = field(default_factory=dict)   # detections without a range, by report.NO_RANGE key
    written: bool = True          # OUTPUT holds the run's frames (False: no frame written, an earlier file kept)
    stdout_closed: bool = False   # -o -: the reader closed stdout, which ended the run (interrupted too)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class _StdoutClosed(Exception):
    """-o -: the reader of stdout has gone (EPIPE): the run ends as at an interrupt."""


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


def run_estimate(inputs: list[str], camera_file: CameraFile, *, output: str, detector=None,
                 settings: RunnerSettings | None = None, annotate_dir: str | None = None,
                 nmea_udp: str | None = None, start_time: str | None = None, fps: float | None = None,
                 progress: bool = True, log=None) -> EstimateSummary:
    """Run the detector runner over INPUT frames; write detections.jsonl to ``output``."""
    from tqdm import tqdm

    if output != "-" and os.path.isdir(output):   # (it would fail only at the end, the records lost)
        raise SeaeyeError(f"output {output}: is a folder; give the detections file's name")

    from seaeye_calib.vision import horizon_io as hio

    if start_time:
        try:
            parse_iso_utc(start_time)
        except ValueError as e:
            raise SeaeyeError(f"--start-time: {e}") from None
    refs = hio.list_frames(inputs)
    vtimes, vrel = _video_times(refs, start_time, fps)
    ttm_numbers = TargetNumbers()
    runner = Runner(camera_file, detector if detector is not None else make_detector("classical"), settings)
    no_range = NoRangeTally(horizon_correction=runner.settings.horizon_correction)
    cam = camera_file.camera
    ann = Path(annotate_dir) if annotate_dir else None
    if ann is not None:
        ann.mkdir(parents=True, exist_ok=True)
    sender = None
    if nmea_udp:
        from seaeye_calib.nav.ttm import TtmSender
        sender = TtmSender(nmea_udp)
    skips, notes, run_notes, failures, n_det, interrupted = [], [], [], [], 0, False
    bad_times = []   # (frame, its frames.csv time that is no ISO UTC time)
    stdout_closed, stdout_frames, jsonl, ttm_warned = False, 0, None, False
    t_start = time.perf_counter()

    def skip(ref, problem, unreadable=False):
        skips.append(Skip(ref.name, problem, video=None if ref.video is None else ref.name.rpartition("#")[0],
                          index=ref.index, clip=ref.clip, unreadable=unreadable))

    def loop(write_frame):
        nonlocal n_det, interrupted, ttm_warned
        bar = tqdm(total=len(refs), unit="frame", file=sys.stderr, disable=(not progress) or None,
                   desc="estimate", leave=False, dynamic_ncols=True)
        last_clip = None
        overlay_names = hio.OverlayNames()
        frames = hio.iter_frames(refs)
        try:
            for fr in frames:
                bar.update(1)
                name = fr.ref.name
                if fr.image is None:
                    skip(fr.ref, fr.problem, unreadable=True)
                    continue
                h, w = fr.image.shape[:2]
                if (w, h) != tuple(cam.imagersize):
                    skip(fr.ref, f"frame is {w}×{h}, the camera is for {cam.imagersize[0]}×{cam.imagersize[1]}")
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
                        bad_times.append((name, t_utc))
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
                    skip(fr.ref, f"processing failed: {type(e).__name__}: {e}")
                    if not failures:
                        failures.append(traceback.format_exc())
                    continue
                # one write per frame: an interrupt between two records leaves no half a frame
                write_frame("".join(jsonl_line(rec) for rec in res.records))
                n_det += len(res.records)
                no_range.add(res)
                # the side outputs of one frame failing (a full disk for the pictures, a box the
                # annotation cannot draw) is that frame's note, not the end of the run's records
                try:
                    if sender is not None:
                        _send_ttm(sender, res.records, t_unix, runner.tracker, ttm_numbers)
                        if sender.errors and not ttm_warned:
                            # said at once, not only in the end's count: a bridge run may last days
                            ttm_warned = True
                            tqdm.write(f"seaeye estimate: --nmea-udp {nmea_udp}: TTM sentences are failing, "
                                       f"from frame {name} on: {_ttm_error_text(sender, nmea_udp)}; the run goes "
                                       "on (counts at its end)", file=log or sys.stderr)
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
        except _StdoutClosed:
            interrupted = True   # (stdout_closed was set)
        finally:
            # (the reader closed here, not whenever it is collected: an interrupt in its release
            # then ends the shutdown as any other would, rather than "Exception ignored" on stderr)
            frames.close()
            bar.close()

    try:
        if output == "-":
            def to_stdout(text):
                nonlocal stdout_closed, stdout_frames
                try:
                    sys.stdout.write(text)
                    sys.stdout.flush()
                except BrokenPipeError:   # the reader has gone (| head): the run stops there
                    stdout_closed = True
                    stdout_to_devnull()
                    raise _StdoutClosed from None
                stdout_frames += 1
            loop(to_stdout)
        else:
            # committed also when a second Ctrl-C ends the shutdown after a first (JsonlOutput); a
            # run that wrote no frame leaves an earlier file as it was
            try:
                jsonl = JsonlOutput(output)
            except OSError as e:
                raise SeaeyeError(f"output {output}: cannot be written ({e.strerror or e})") from None
            with jsonl:
                loop(jsonl.write_frame)
    except KeyboardInterrupt:
        interrupted = True   # (the frames written so far are in OUTPUT all the same)
    finally:
        if sender is not None:
            # the run's targets end with it: each number still shown is reported lost (a receiver
            # would keep them, and the next run's numbering starts afresh on other vessels)
            try:
                ttm_numbers.release_all()
                lost = _lost_sentences(ttm_numbers)
                if lost:
                    sender.send(lost)
            except Exception as e:  # noqa: BLE001 — the records are written; this is a side output
                run_notes.append((f"--nmea-udp {nmea_udp}", f"the last TTM (status L) failed: {type(e).__name__}: {e}"))
            sender.close()
            if sender.errors:
                run_notes.append((f"--nmea-udp {nmea_udp}", _ttm_send_note(sender, nmea_udp)))
            if ttm_numbers.overflow_frames or ttm_numbers.renumbered:
                run_notes.append((f"--nmea-udp {nmea_udp}",
                                  _ttm_overflow_note(ttm_numbers, tracking=runner.tracker is not None)))
    if bad_times:
        name, t = bad_times[0]
        run_notes.append(("frames.csv", f"{len(bad_times)} frame(s) with a time that is not an ISO 8601 UTC time "
                                        f"(first: {name}, {t!r}): their records keep it as written, and the "
                                        "tracks put each 1 s after the frame before"))
    out_log = log or sys.stderr
    video_frames = collections.Counter(r.clip for r in refs if r.video is not None)
    for line in skipped_lines(skips, video_frames):
        print(line, file=out_log)
    for name, note in notes + run_notes:
        print(f"  {name}: {note}", file=out_log)
    if failures:
        print("seaeye estimate: the first frame that failed, for a bug report (with that frame):\n"
              + failures[0].rstrip(), file=out_log)
    tm = runner.timings
    return EstimateSummary(frames=tm.frames, unreadable=len(skips), detections=n_det,
                           attitude_counts=dict(runner.counts), per_frame_ms=tm.per_frame_ms(),
                           seconds=time.perf_counter() - t_start, interrupted=interrupted,
                           problems=[(k.name, k.problem) for k in skips], notes=notes, run_notes=run_notes,
                           no_range=dict(no_range.counts),
                           written=stdout_frames > 0 if jsonl is None else jsonl.committed,
                           stdout_closed=stdout_closed)


def _ttm_error_text(sender, spec: str) -> str:
    """Why ``sender``'s TTM datagrams fail: the receiver's refusal, else the last error."""
    if sender.refused:
        return (f"refused by the receiver (ICMP port unreachable: nothing is listening at {spec} — is the "
                "chart plotter running, with its UDP input on that port?)")
    return str(sender.last_error)


def _ttm_send_note(sender, spec: str) -> str:
    """The run's one line on TTM datagrams that could not be sent (``sender``'s counts)."""
    text = f"{sender.errors} of {sender.errors + sender.sent} TTM sentences could not be sent"
    if sender.refused:
        # (the ICMP "port unreachable" of one datagram fails the send after it: about every
        # other sentence while nothing listens, the ones "sent" reached no one either)
        text += f": {sender.refused} {_ttm_error_text(sender, spec)}"
        others = sender.errors - sender.refused
        if others:
            text += f"; {others} other error(s)"
        if not isinstance(sender.last_error, ConnectionRefusedError):
            text += f" (last: {sender.last_error})"
        return text
    return f"{text} ({sender.last_error})"


def _ttm_overflow_note(numbers: TargetNumbers, *, tracking: bool) -> str:
    """The run's one line on TTM target numbers that ran short (``numbers``' counts)."""
    n = len(numbers.pool)
    parts = []
    if numbers.overflow_frames and tracking:
        parts.append(f"more targets in view than the {n} TTM target numbers in {numbers.overflow_frames} "
                     f"frame(s), up to {numbers.overflow_max} in one: the {n} nearest tracks were sent (a "
                     f"track keeps its number against one less than {numbers.keep_margin:.0%} nearer), "
                     f"{numbers.unsent} sentence(s) left out")
    elif numbers.overflow_frames:
        # (without tracks a target's number is its place among all the frame's detections, ranged
        # or not, and only ranged ones are sent: it is the detections that ran past the numbers)
        hi = numbers.pool[-1]
        parts.append(f"more than {hi} detections in {numbers.overflow_frames} frame(s), up to "
                     f"{numbers.overflow_max} in one, and TTM target numbers end at {hi} (without tracking "
                     f"a target's number is its place among all the frame's detections, ranged or not): "
                     f"{numbers.unsent} ranged target(s) numbered beyond {hi} were not sent")
    if numbers.renumbered:
        parts.append(f"more live tracks than the {n} TTM target numbers: {numbers.renumbered} time(s) a "
                     "coasting track (out of view) gave its number to a new one")
    return "; ".join(parts)


def _send_ttm(sender, records, t_unix: float | None, tracker=None, numbers: TargetNumbers | None = None):
    """One TTM per ranged record: with ``tracker``, per tracked record — its track's number
    (``numbers.assign``: the nearest when there are more tracks than numbers), filtered range and
    bearing, status Q until ``confirm_updates`` updates, then T — and none for a ranged record
    without a track; without, the frame's own target number and values (none beyond 99). What goes
    without a number for lack of them is counted in ``numbers``.

    Before them, in the same send (so in datagram order), one status-L sentence per number given
    up since the last frame, with the last range, bearing and time sent under it: with tracks, a
    dropped track's number, one taken for another track, or a far track's in a crowded frame;
    without, a number the frame no longer has (it has fewer targets than the last). A receiver so
    marks the old target lost before the number can show up on another vessel."""
    from datetime import datetime, timezone

    from seaeye_calib.nav.ttm import ttm_sentence
    numbers = numbers if numbers is not None else TargetNumbers()
    when = None if t_unix is None else datetime.fromtimestamp(t_unix, tz=timezone.utc)
    shown = []   # (number, the sentence's fields), the frame's Q/T sentences in order
    ranged = [rec for rec in records if rec.get("range_m") is not None]
    if tracker is not None:
        tracked = [rec for rec in ranged if rec.get("track") is not None]
        num = numbers.assign(tracker.ids, {rec["track"]: rec["track_range_m"] for rec in tracked})
        for rec in tracked:
            number = num.get(rec["track"])
            if number is not None:
                shown.append((number, dict(
                    range_m=rec["track_range_m"], bearing_deg=rec["track_rel_bearing_deg"], reference="R",
                    time_utc=when, name=f"CAM{number:02d}",
                    status="T" if rec["track_updates"] >= tracker.settings.confirm_updates else "Q")))
    else:
        numbered = [rec for rec in ranged if rec["target"] in numbers.pool]
        numbers.count_overflow(len(ranged), len(numbered), in_view=len(records))
        numbers.release_unsent(rec["target"] for rec in numbered)
        for rec in numbered:
            shown.append((rec["target"], dict(range_m=rec["range_m"], bearing_deg=rec["rel_bearing_deg"],
                                              reference="R", time_utc=when, name=f"CAM{rec['target']:02d}")))
    # (built before anything is noted as shown: a sentence that fails leaves the frame unsent as a whole)
    sentences = _lost_sentences(numbers) + [ttm_sentence(n, **f) for n, f in shown]
    for n, f in shown:
        numbers.shown(n, f)
    if sentences:
        sender.send(sentences)


def _lost_sentences(numbers: TargetNumbers) -> list[str]:
    """One status-L TTM per number ``numbers`` gave up (``take_lost``), repeating the fields last
    sent under it (range, bearing, reference, time of that data, name)."""
    from seaeye_calib.nav.ttm import ttm_sentence
    return [ttm_sentence(n, **(f | {"status": "L"})) for n, f in numbers.take_lost()]
