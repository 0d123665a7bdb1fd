"""The whole commissioning chain on the embedded default (simulated) data, with a summary table.

For thesis-sd (704×576, strong barrel lens, 30 m) and fullhd (1920×1080): simulate → calibrate in
its automatic mode (horizon → detect with INIT → match → fit → re-match → refit) → export →
estimate with the fitted camera → evaluate.
Each step is printed as the `seaeye` command it runs. Then, per range band, the median |range
error| of this toolkit, of the thesis's flat-sea model on the same detections, and the ±0.3 px and
±1 px floors of the camera, side by side; bearing error; and the fitted vs true camera.

OUT (default demo_out/) keeps everything for a person to open: per preset the dataset,
calibrate/ (horizon.csv, detections, matches per round), camera.json, report/report.html, products/ (range.npz, TIFFs, range_rings.png),
annotated/ frames, evaluation/ and evaluation_thesis/ (metrics.json and plots), evaluation_tracked/
(metrics.json of the frame-to-frame tracks' ranges), summary.txt.
A dataset already in OUT is reused (made again when its INIT has no pixel_aspect; delete OUT to
start afresh).
"""

from __future__ import annotations

import argparse

from seaeye_calib.commands.argtypes import int_at_least, output_folder

HELP = "the whole chain on simulated data: simulate → … → evaluate, with a comparison table"


def _presets(text: str) -> tuple[str, ...]:
    from seaeye_calib.demo import PRESETS
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [n for n in names if n not in PRESETS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown preset(s) {', '.join(map(repr, bad)) or '(none)'}: "
                                         f"choose from {', '.join(PRESETS)}")
    return names


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", nargs="?", default="demo_out", metavar="OUT", type=output_folder, help="output folder (default: demo_out)")
    p.add_argument("--presets", default="thesis-sd,fullhd", type=_presets,
                   help="comma-separated presets (default: thesis-sd,fullhd)")
    p.add_argument("--frames", type=int_at_least(5), help="frames per dataset (default: 60 thesis-sd, 20 fullhd)")
    p.add_argument("--seed", type=int, default=7, help="simulation seed (default: 7)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    from seaeye_calib.demo import run_demo
    run_demo(args.out, presets=args.presets, frames=args.frames, seed=args.seed, progress=not args.no_progress)
    return 0
