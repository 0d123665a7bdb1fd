"""Evaluate detections against truth: range error by range band, bearing error, recall, plots.

Each detection (detections.jsonl) is paired with a truth target of its frame by image position: the
waterline pixels must lie within max(--gate-px, --gate-box-fraction × the box's larger side), and
the Hungarian algorithm picks the pairs (visible targets first). Relative range error
(est − true) / true and bearing error (wrapped to (−180°, 180°]) are summarised in the bands 0–1,
1–2, 2–3, 3–5, 5–10, 10+ km of TRUE range, each [min, max), with median, mean and p90 of |error|
(numpy's linear percentile), the signed median (bias), bearing MAE, recall, and the ±0.3 / ±1 px
floors of the camera (the range change for the waterline moved by that many rows).

--truth takes a simulated truth.json (every target listed: recall and precision are computed; the
floor camera defaults to its `camera`). --matches takes matches.csv instead, for real data: its rows
are the truth points, recall and precision are then null; give --camera for the floors.

Files in DIR: metrics.json, associations.csv (every pair, false positive and miss),
rel_error_by_band.png, range_error_vs_range.png, bearing_error_vs_u.png. See docs/evaluate.md.

Example:
    seaeye evaluate --detections sd/detections.jsonl --truth sd/truth.json -o eval/ --label "thesis-sd"
"""

from __future__ import annotations

import argparse
import sys

from seaeye_calib.commands.argtypes import output_folder

HELP = "errors by range band, bearing error, recall/precision and plots of detections against truth"


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return x


def _px_list(text: str) -> tuple[float, ...]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if text.strip().lower() == "none":
        return ()
    return tuple(_positive(x) for x in items)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detections", metavar="D.jsonl", required=True, help="detections.jsonl (seaeye estimate)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--truth", metavar="truth.json", help="simulated ground truth (seaeye simulate)")
    g.add_argument("--matches", metavar="M.csv", help="matches.csv as the truth (real data; no recall/precision)")
    p.add_argument("-o", "--output", metavar="DIR", required=True, type=output_folder, help="output folder (created if needed)")
    p.add_argument("--camera", metavar="CAM.json",
                   help="camera for the pixel floors (default: truth.json's camera; none with --matches)")
    p.add_argument("--label", metavar="NAME", help="name for the plot titles and metrics.json")
    p.add_argument("--gate-px", metavar="PX", type=_positive, default=5.0,
                   help="smallest association gate, px (default 5)")
    p.add_argument("--gate-box-fraction", metavar="F", type=_positive, default=0.5,
                   help="gate as a fraction of the box's larger side (default 0.5)")
    p.add_argument("--floor-px", metavar="LIST", type=_px_list, default=(0.3, 1.0),
                   help="comma-separated row offsets of the floors, px (default 0.3,1; 'none' for none)")
    p.add_argument("--only-detected-frames", action="store_true",
                   help="count misses only in frames with at least one detection (detector run on a subset)")
    p.add_argument("--tracked", action="store_true",
                   help="evaluate each detection's track range and bearing (track_range_m, track_rel_bearing_deg "
                        "from seaeye estimate's tracking) instead of its frame's own")
    p.add_argument("--no-plots", action="store_true", help="write metrics.json and associations.csv only")


def _pct(x) -> str:
    return "   –  " if x is None else f"{100 * x:5.1f}%"


def summary_table(m) -> str:
    """The per-band table printed by the command. ``no rng`` counts the matched detections with no
    range (waterline at or above the horizon): they are not in ``n`` nor in the error columns."""
    lines = [f"{'band':>10} {'n':>5} {'no rng':>6} {'median':>7} {'mean':>7} {'p90':>7} {'bias':>7} {'brg MAE':>8} "
             f"{'recall':>7} {'1px fl.':>7} {'|e|/σ':>6} {'brg|e|/σ':>8}"]
    for b in m.bands + [m.overall]:
        name = ("all" if b is m.overall else
                f"{b.range_min_m / 1000:g}+ km" if b.range_max_m == float("inf")
                else f"{b.range_min_m / 1000:g}–{b.range_max_m / 1000:g} km")
        fl = b.floor(1.0)
        fl_s = "   –  " if fl is None else ("    ∞ " if fl.abs_rel_error == float("inf") else _pct(fl.abs_rel_error))
        brg = "     –  " if b.bearing_mae_deg is None else f"{b.bearing_mae_deg:7.3f}°"
        z = "    – " if b.median_abs_z is None else f"{b.median_abs_z:6.2f}"
        bz = "      – " if b.bearing_median_abs_z is None else f"{b.bearing_median_abs_z:8.2f}"
        lines.append(f"{name:>10} {b.count:5d} {b.no_range:6d} {_pct(b.median_abs_rel_error):>7} {_pct(b.mean_abs_rel_error):>7} "
                     f"{_pct(b.p90_abs_rel_error):>7} {_pct(b.median_rel_error):>7} {brg:>8} {_pct(b.recall):>7} "
                     f"{fl_s:>7} {z:>6} {bz:>8}")
    return "\n".join(lines)


def run(args) -> int:
    from seaeye_calib.camera_file import camera_from_dict, read_camera
    from seaeye_calib.evaluate import (read_detections, read_matches, read_truth, truth_set, evaluate,
                                       write_associations, write_metrics, write_plots)

    dets = read_detections(args.detections, use_tracks=args.tracked)
    camera = read_camera(args.camera).camera if args.camera else None
    if args.truth:
        t = read_truth(args.truth)
        ts = truth_set(t, source=args.truth)
        if camera is None and ts.camera is not None:
            camera = camera_from_dict(ts.camera, source=f"{args.truth}: camera").camera
    else:
        ts = truth_set(read_matches(args.matches), source=args.matches)
    for n, why in dets.bad_lines[:10]:
        print(f"seaeye evaluate: warning: {args.detections}:{n}: {why} (line skipped)", file=sys.stderr)
    if len(dets.bad_lines) > 10:
        print(f"seaeye evaluate: warning: … and {len(dets.bad_lines) - 10} more bad lines", file=sys.stderr)
    m = evaluate(dets, ts, camera=camera, floor_px=args.floor_px, gate_min_px=args.gate_px,
                 gate_box_fraction=args.gate_box_fraction, only_detected_frames=args.only_detected_frames,
                 label=args.label)
    if m.counts["detections_unknown_frame"] == m.counts["detections"]:
        from seaeye_calib.errors import InputFileError
        raise InputFileError(args.detections, f"no detection names a frame of {args.truth or args.matches} "
                                              f"({m.notes[0] if m.notes else ''})")
    m.inputs["camera"] = args.camera
    for note in m.notes:
        print(f"note: {note}", file=sys.stderr)
    paths = [write_metrics(args.output, m), write_associations(args.output, m)]
    if not args.no_plots:
        paths += write_plots(args.output, m, camera=camera, label=args.label)
    c = m.counts
    print(summary_table(m))
    rp = (f"recall {_pct(m.recall).strip()}, precision {_pct(m.precision).strip()}" if m.truth_complete
          else "recall/precision: not meaningful with matches.csv")
    brg = "–" if m.bearing_mae_deg is None else f"{m.bearing_mae_deg:.3f}°"
    print(f"{c['detections']} detections in {c['frames_evaluated']} frames: {c['matched']} matched, "
          f"{c['unmatched_detections']} unmatched, {c['unmatched_truth']} truth points not found, "
          f"{c['ignored_not_visible']} on not-visible targets; {rp}; bearing MAE {brg}")
    if m.overall.no_range:
        print(f"{m.overall.no_range} matched detections have no range (waterline at or above the horizon): "
              "counted as found, not in n nor in the range errors (column 'no rng')")
    print(f"wrote {len(paths)} files to {args.output}: {', '.join(p.name for p in paths)}")
    return 0
