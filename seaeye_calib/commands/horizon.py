"""Find the sea horizon in each frame: sub-pixel points, or an honest "no horizon".

INPUT is image files, a folder of images, a video file, or a DATASET folder (its frames.csv gives
the frames; the `frame` column of the output is then the file name as in frames.csv).

Output (-o): horizon.csv with columns frame,u,v,weight,sigma_px,confidence — sampled horizon points
(u, v in pixels, (0, 0) the centre of the top-left pixel), weight = (0.1 px / sigma_px)² capped at
1, sigma_px the 1-σ uncertainty of v, confidence of the frame in [0, 1]. A frame with no horizon
found (fog, land, deck, low confidence) has no rows; its reason is in the summary.

Beside the CSV: a JSON summary (default HORIZON.summary.json) with each frame's verdict,
confidence, reason and fit statistics. On stderr: a progress bar, then one line per refused or
unreadable frame and the totals. An unreadable frame is reported and skipped; the run goes on.

--camera CAM.json limits the search to the band where that camera's horizon can be for the
ship-attitude range given by --max-pitch-deg / --max-roll-deg.

Exit status: 0 when the job ran (whether or not a horizon was found, and even when some frames
could not be read: they are listed), 1 when no frame at all could be read or the job failed
(bad INPUT, camera file or frames.csv), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from seaeye_calib.atomic import atomic_open
from seaeye_calib.commands.argtypes import int_at_least, number_in, output_file, output_folder
from seaeye_calib.errors import InputFileError, SeaeyeError

HELP = "sub-pixel horizon points per frame (horizon.csv), refusing frames without a horizon"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, a folder of images, a video, or a DATASET")
    p.add_argument("-o", "--output", required=True, metavar="HORIZON.csv", type=output_file, help="output CSV")
    p.add_argument("--overlay", metavar="DIR", type=output_folder, help="write each frame with its points and curve drawn, as PNG")
    p.add_argument("--camera", metavar="CAM.json", help="camera file (seaeye-camera/1) to limit the search band")
    p.add_argument("--summary", metavar="FILE.json", type=output_file, help="JSON summary (default: beside the CSV)")
    p.add_argument("--min-confidence", type=number_in(0.0, 1.0), default=None, help="refuse frames below this confidence (0.5)")
    p.add_argument("--max-pitch-deg", type=float, default=None, help="with --camera: ship pitch range searched (8)")
    p.add_argument("--max-roll-deg", type=float, default=None, help="with --camera: ship roll range searched (20)")
    p.add_argument("--columns", type=int_at_least(8), default=None, help="sampled columns per frame (64; at least 8)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _settings(args):
    from seaeye_calib.vision.horizon import HorizonSettings
    kw = {}
    if args.min_confidence is not None:
        if not 0.0 <= args.min_confidence <= 1.0:
            raise SeaeyeError(f"--min-confidence must be in [0, 1], got {args.min_confidence}")
        kw["min_confidence"] = args.min_confidence
    if args.max_pitch_deg is not None:
        kw["max_ship_pitch_deg"] = abs(args.max_pitch_deg)
    if args.max_roll_deg is not None:
        kw["max_ship_roll_deg"] = abs(args.max_roll_deg)
    if args.columns is not None:
        if args.columns < 8:
            raise SeaeyeError(f"--columns must be at least 8, got {args.columns}")
        kw["n_columns"] = args.columns
    return HorizonSettings(**kw)


def run(args) -> int:
    from tqdm import tqdm

    from seaeye_calib.vision import horizon_io as hio
    from seaeye_calib.vision.horizon import detect_horizon

    settings = _settings(args)
    camera = None
    if args.camera:
        from seaeye_calib.camera_file import read_camera
        camera = read_camera(args.camera).camera
    refs = hio.list_frames(args.inputs)
    out = Path(args.output)
    summary_path = Path(args.summary) if args.summary else out.with_name(out.stem + ".summary.json")
    if summary_path.is_dir():   # (the default, beside the CSV: checked before the frames, as -o is)
        raise SeaeyeError(f"{summary_path}: is a folder; the summary goes there by default — give --summary FILE.json")
    overlay = Path(args.overlay) if args.overlay else None
    if overlay is not None:
        overlay.mkdir(parents=True, exist_ok=True)

    rows, frames = [], []
    n_found = n_refused = n_error = 0
    t_start = time.perf_counter()
    bar = tqdm(total=len(refs), unit="frame", file=sys.stderr, disable=args.no_progress or None,
               desc="horizon", leave=False)
    overlay_names = hio.OverlayNames()
    n_size = 0   # frames read but of another size than the camera's (n_error: unreadable ones)
    for fr in hio.iter_frames(refs):
        bar.update(1)
        entry = {"frame": fr.ref.name}
        if fr.image is None:
            n_error += 1
            entry.update(status="error", found=False, reason=fr.problem)
            frames.append(entry)
            continue
        cam = camera
        if cam is not None and tuple(cam.imagersize) != (fr.image.shape[1], fr.image.shape[0]):
            n_size += 1
            entry.update(status="error", found=False,
                         reason=f"frame is {fr.image.shape[1]}×{fr.image.shape[0]}, the camera is for "
                                f"{cam.imagersize[0]}×{cam.imagersize[1]}")
            frames.append(entry)
            continue
        res = detect_horizon(fr.image, camera=cam, settings=settings)
        ft = res.features
        entry.update(status="found" if res.found else "refused", found=res.found, confidence=res.confidence,
                     reason=res.reason, n_points=len(res.points), polarity=res.polarity,
                     time_ms=1000 * res.time_s,
                     **{k: ft[k] for k in ("coverage", "span", "rms_px", "snr", "blur_px", "degree") if k in ft})
        if res.found:
            n_found += 1
            for (u, v), wt, sg in zip(res.points, res.weights, res.sigma_px):
                rows.append((fr.ref.name, u, v, wt, sg, res.confidence))
        else:
            n_refused += 1
        frames.append(entry)
        if overlay is not None:
            ok, buf = cv2.imencode(".png", hio.draw_overlay(fr.image, res))
            if ok:
                with atomic_open(overlay / overlay_names(fr.ref.name), "wb") as f:
                    f.write(buf.tobytes())
    bar.close()
    elapsed = time.perf_counter() - t_start
    for f in frames:
        if f["status"] == "refused":
            print(f"  {f['frame']}: no horizon: {f['reason']} (confidence {f['confidence']:.2f})", file=sys.stderr)
        elif f["status"] == "error":
            print(f"  {f['frame']}: skipped: {f['reason']}", file=sys.stderr)
    confs = [f["confidence"] for f in frames if f.get("found")]
    conf_txt = f", median confidence {np.median(confs):.2f}" if confs else ""
    counts = (f"seaeye horizon: {len(frames)} frames: {n_found} with a horizon ({len(rows)} points{conf_txt}), "
              f"{n_refused} refused, {n_error} unreadable" + (f", {n_size} of the wrong size" if n_size else ""))
    if n_error + n_size == len(frames):   # (also none at all: a frames.csv with its header only)
        # a failed command writes nothing (docs/formats.md): a header-only CSV was left, "written"
        why = "no frame could be read" if not n_size else (
            f"no frame could be processed: {n_size} of {len(frames)} are of another size than the camera's "
            "(give the camera these frames were taken with)")
        print(f"{counts}; nothing written", file=sys.stderr)
        print(f"seaeye horizon: error: {why}", file=sys.stderr)
        return 1
    hio.write_csv(out, rows)
    summary = {"format": "seaeye-horizon-summary/1", "csv": str(out), "camera": args.camera,
               "settings": asdict(settings),
               "totals": {"frames": len(frames), "found": n_found, "refused": n_refused, "unreadable": n_error,
                          "wrong_size": n_size,
                          "points": len(rows), "median_confidence": float(np.median(confs)) if confs else None,
                          "seconds": elapsed},
               "frames": frames}
    hio.write_summary(summary_path, summary)
    print(f"{counts}; {out} and {summary_path} written in {elapsed:.1f} s", file=sys.stderr)
    return 0


def main(argv=None) -> int:  # for `python -m seaeye_calib.commands.horizon`
    p = argparse.ArgumentParser(prog="seaeye horizon", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except (SeaeyeError, InputFileError) as e:
        print(f"seaeye horizon: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
