"""The detector runner: every vessel's range and bearing, frame by frame.

Per frame: the horizon is found and this frame's pitch and roll fitted to it (unless
--no-horizon-correction); the detector finds vessels; each box is refined to its waterline pixel
(the hull–sea edge, sub-pixel; when no edge is found, the box bottom moved up by the detector's
median box-to-edge offset, flagged "box-offset", or the box bottom itself, "box-bottom"); the
camera model turns the waterline pixel into range, the range interval of its pixel footprint, 1-σ
(calibration covariance + waterline σ + this frame's attitude σ) and relative bearing.

INPUT is image files, a folder of images, a video file, or a DATASET folder (frame times from its
frames.csv; a video's from --start-time plus the frame index over the container's frame rate).

Output (-o): detections.jsonl, one JSON object per detection (INTERFACES.md): frame, time_utc, box
[x0, y0, x1, y1], score, class, u, v (waterline pixel), range_m, range_near_m, range_far_m (null:
the footprint reaches the horizon), range_sigma_m, rel_bearing_deg (clockwise from the bow),
bearing_sigma_deg, pitch_deg, roll_deg (the ship attitude used), attitude ("horizon",
"last-horizon" or "nominal"), waterline ("edge", "box-offset" or "box-bottom"). `-o -` streams to stdout.
Each ranged detection is also followed from frame to frame (unless --no-tracking): track (its
number, kept while the vessel is seen), track_updates, track_range_m, track_range_sigma_m,
track_range_rate_mps, track_rel_bearing_deg, track_bearing_sigma_deg — a Kalman filter over the
frames so far (a far waterline's noise averages out; the calibration's share of σ stays).

--detector classical (default; no weights needed) or onnx:PATH (a YOLOv5/v8/v11 ONNX model run by
OpenCV DNN; COCO class "boat"); --detector-option NAME=VALUE sets one of its settings (repeatable).
--annotate DIR writes each frame with boxes, waterline points and
"2.4 km, 12.3°" labels. --nmea-udp HOST:PORT sends one NMEA 0183 $RATTM sentence per target per
frame (range in NM, bearing relative to the bow) for chart plotters such as OpenCPN: with tracking,
the track's number, filtered range and bearing, and status Q until its third update, then T.

Exit status: 0 when the run finished (unreadable frames are listed and skipped; a run of a video's
frames that cannot be read, e.g. a truncated file's tail, in one line with the count), 1 when no
frame could be processed (nothing is written: an earlier OUTPUT is left as it was) or the job
failed (bad camera file, input, model), 2 on bad arguments (OUTPUT an existing folder, too).
Ctrl-C or SIGTERM ends the run with the frames so far written, exit 0 and the summary; from the
first on, SIGINT and SIGTERM are ignored until the command exits (they come while it shuts down,
and the output is kept; only SIGKILL ends a shutdown that hangs). With `-o -`, a reader that closes
stdout (`| head`) ends the run the same way: exit 0, no traceback. Detections that got no range are
counted at the end by why (e.g. the waterline above the camera's horizon), with what to do.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from seaeye_calib.commands.argtypes import checked_by, number_above, output_file_or_stdout, output_folder
from seaeye_calib.errors import SeaeyeError
from seaeye_calib.nav.timeutil import parse_iso_utc
from seaeye_calib.nav.ttm import parse_udp_target
from seaeye_calib.vision.detector_onnx import DetectorSpecError, split_detector_spec

HELP = "detector runner: vessels → waterline → range and bearing per frame (detections.jsonl)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, a folder of images, a video, or a DATASET")
    p.add_argument("--camera", required=True, metavar="CAM.json",
                   help="calibrated camera (seaeye-camera/1; an INIT with hfov_deg is accepted as a first guess)")
    p.add_argument("-o", "--output", required=True, metavar="D.jsonl", type=output_file_or_stdout, help="detections (JSON lines); - for stdout")
    p.add_argument("--detector", type=checked_by(split_detector_spec), default="classical", metavar="classical|onnx:PATH",
                   help="vessel detector (default: classical)")
    p.add_argument("--detector-option", action="append", default=[], metavar="NAME=VALUE",
                   help="a detector setting, repeatable. classical: a ClassicalSettings field, e.g. "
                        "fine_strip_m=0 (no second, finer pass over the far sea: faster at 1080p, small "
                        "far boats missed) or min_range_m=300; onnx: conf_threshold, nms_iou, input_size, "
                        "layout, max_detections (docs/detector.md lists them)")
    p.add_argument("--classes", type=_classes, default=("boat",), metavar="NAMES",
                   help="with onnx: comma-separated class names to keep (default: boat; 'all' keeps every class)")
    p.add_argument("--annotate", metavar="DIR", type=output_folder, help="write annotated frames (PNG) into DIR")
    p.add_argument("--nmea-udp", type=checked_by(parse_udp_target, SeaeyeError), metavar="HOST:PORT", help="send NMEA 0183 TTM target sentences over UDP")
    p.add_argument("--no-horizon-correction", action="store_true",
                   help="use the calibrated nominal attitude instead of each frame's horizon")
    p.add_argument("--no-tracking", action="store_true",
                   help="no frame-to-frame tracks (no track* keys; TTM numbers are per frame)")
    p.add_argument("--start-time", type=checked_by(parse_iso_utc), metavar="ISO", help="UTC time of a video's first frame, e.g. 2020-06-01T10:00:00Z")
    p.add_argument("--fps", type=number_above(0.0),
                   help="video frame rate (frames/s), used instead of the container's; needed when it has none")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _classes(text: str):
    """--classes: None for "all", else the names (an empty list keeps nothing: refused)."""
    if text.strip().lower() == "all":
        return None
    names = tuple(c.strip() for c in text.split(",") if c.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r} names no class; give names (e.g. boat) or all")
    return names


class _Interrupts:
    """The command's SIGINT and SIGTERM handler, ``install``-ed for the run and ``uninstall``-ed
    after it. The first signal ends the run as Ctrl-C does (a KeyboardInterrupt: the frames so far
    are written, the summary printed, exit 0), and from then on SIGINT and SIGTERM are ignored
    (SIG_IGN), also once the run is over: the command is about to exit. A signal after the first
    comes while it shuts down (the output's commit, the summary, the interpreter's exit with JAX's
    clean-up: tens of milliseconds) and asks for what is already under way; acting on it cut that
    short (the summary lost, exit 1 or death by the signal, for a run whose output was whole).
    Nothing but SIGKILL ends a shutdown that hangs. Without a signal ``uninstall`` puts the
    handlers before back. SIGINT is taken only from Python's own handler (a background job of a
    non-interactive shell starts with it ignored, and so it stays)."""

    def __init__(self):
        self.count = 0
        self.old = {}   # signal → the handler before
        self.done = False   # the run is over, its output committed: a signal now changes nothing

    def finished(self) -> None:
        """The run has returned (its output committed): a signal from now until ``uninstall`` —
        while the summary is printed — is ignored, not an interrupt of a run that is complete
        (it ended such a run with exit 1, "interrupted", after its summary said it was whole)."""
        self.done = True

    def install(self) -> None:
        self.old[signal.SIGTERM] = signal.signal(signal.SIGTERM, self)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self.old[signal.SIGINT] = signal.signal(signal.SIGINT, self)

    def __call__(self, signum, frame):
        if self.done:
            return
        self.count += 1
        if self.count == 1:
            for s in self.old:
                signal.signal(s, signal.SIG_IGN)
            raise KeyboardInterrupt

    def uninstall(self) -> None:
        if self.count:
            return   # (ignored since the first: the command exits)
        for s, handler in self.old.items():
            signal.signal(s, handler)


def run(args) -> int:
    from seaeye_calib.camera_file import read_init
    from seaeye_calib.estimate.job import make_detector, run_estimate
    from seaeye_calib.estimate.runner import RunnerSettings

    try:  # a bad --detector-option is a bad argument (exit 2); an unreadable model a failed job (1)
        detector = make_detector(args.detector, classes=args.classes, options=args.detector_option)
    except DetectorSpecError as e:
        print(f"seaeye estimate: error: {e}", file=sys.stderr)
        return 2
    cf = read_init(args.camera)  # a datasheet INIT (hfov_deg) is accepted: ranges are then a first guess
    if cf.covariance is None:
        print(f"seaeye estimate: note: {args.camera} has no covariance (not from calibrate): "
              "range σ covers only the waterline and attitude", file=sys.stderr)
    settings = RunnerSettings(horizon_correction=not args.no_horizon_correction, tracking=not args.no_tracking)
    # SIGTERM (a service manager stopping a day's run) ends the run as Ctrl-C does: the frames so
    # far are written (_Interrupts)
    interrupts = _Interrupts()
    interrupts.install()
    try:
        s = run_estimate(args.inputs, cf, output=args.output, detector=detector, settings=settings,
                         annotate_dir=args.annotate, nmea_udp=args.nmea_udp, start_time=args.start_time,
                         fps=args.fps, progress=not args.no_progress)
        interrupts.finished()
        _print_summary(s, args.output)
    finally:
        interrupts.uninstall()
    if s.frames == 0:
        problem = s.problems[0][1] if s.problems else ""
        hint = ("; give the camera file of the camera these frames come from" if "the camera is for" in problem
                else "")
        raise SeaeyeError("no frame could be processed" + (f" ({problem}){hint}" if problem else ""))
    return 0


def _print_summary(s, output: str) -> None:
    """The run's summary line on stderr, and the line on detections without a range."""
    from seaeye_calib.estimate.report import no_range_line
    ms = s.per_frame_ms
    att = ", ".join(f"{k} {v}" for k, v in s.attitude_counts.items() if v)
    where = "stdout" if output == "-" else output
    # (a run that wrote nothing says so: no frame processed, or none written before an interrupt;
    # an OUTPUT that was there before is left as it was)
    to = f" → {where}" if s.written else ""
    nothing = "" if s.written else ("; nothing written" + (f" ({where} left as it was)" if output != "-"
                                                           and os.path.exists(output) else ""))
    if not s.frames:   # (no frame processed: no timings to give, the error follows)
        print(f"seaeye estimate: 0 frames processed{nothing}"
              + (f"; {s.unreadable} frames skipped" if s.unreadable else "")
              + ("; INTERRUPTED" if s.interrupted else ""), file=sys.stderr)
        return
    print(f"seaeye estimate: {s.frames} frames, {s.detections} targets{to} in {s.seconds:.1f} s "
          f"({s.frames / max(s.seconds, 1e-9):.1f} frames/s){nothing}; attitude: {att or 'none'}; "
          f"per frame: detector {ms['detector']:.1f} ms, horizon {ms['horizon']:.1f} ms, "
          f"waterline {ms['waterline']:.1f} ms, ranging {ms['ranging']:.1f} ms"
          + (f"; {s.unreadable} frames skipped" if s.unreadable else "")
          + (f"; {len(s.notes)} frames without their picture or TTM" if s.notes else "")
          + ("; stdout closed by its reader: the run stopped there" if s.stdout_closed else
             "; INTERRUPTED" + (" (frames so far kept)" if s.written else "") if s.interrupted else ""),
          file=sys.stderr)
    line = no_range_line(s.no_range, s.detections)
    if line:
        print(line, file=sys.stderr)
