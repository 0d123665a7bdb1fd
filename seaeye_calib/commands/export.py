"""Export range and bearing products of a camera for other systems.

From camera.json (or an mrcal .cameramodel with a seaeye mount), at the camera's nominal attitude:
range_m, range_near_m / range_far_m (the range interval of each pixel's footprint), range_sigma_m
(from the camera's covariance; NaN and a note when it has none), bearing_deg, a compact bearing
formula with its stated maximum error, and the camera as an mrcal .cameramodel.

Files in DIR: range.npz, range_m.tif, bearing_deg.tif, range_m.csv, products.json,
camera.cameramodel, and range_rings.png (range rings and bearing ticks over --frame IMG, or over the
heatmap itself when no frame is given). See docs/formats.md.

Example:
    seaeye export examples/thesis_camera.json -o products/
    seaeye export camera.json -o products/ --frame DATASET/frames/frame_0000.png   # rings over a frame
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from seaeye_calib.commands.argtypes import output_folder

HELP = "range/bearing heatmaps, bearing model and .cameramodel for other systems"


def _formats(text: str) -> tuple[str, ...]:
    from seaeye_calib.products.writers import FORMATS
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in items if x not in FORMATS]
    if bad or not items:
        raise argparse.ArgumentTypeError(f"unknown format(s) {', '.join(bad) or '(none)'}; choose from {','.join(FORMATS)}")
    return items


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("camera", metavar="CAMERA", help="camera.json (seaeye-camera/1) or .cameramodel")
    p.add_argument("-o", "--output", metavar="DIR", required=True, type=output_folder, help="output folder (created if needed)")
    p.add_argument("--formats", type=_formats, default=("npz", "tiff", "csv", "cameramodel", "png"),
                   help="comma-separated subset of npz,tiff,csv,cameramodel,png (default: all); "
                        "products.json is always written")
    p.add_argument("--frame", metavar="IMG", help="frame to draw the range rings over (range_rings.png)")
    p.add_argument("--bearing-tolerance-deg", type=float, default=0.01,
                   help="target max error of the compact bearing formula (default 0.01°)")


def run(args) -> int:
    from seaeye_calib.camera_file import read_camera
    from seaeye_calib.errors import InputFileError
    from seaeye_calib.products import compute_products
    from seaeye_calib.products.writers import read_frame, write_products

    cf = read_camera(args.camera)
    frame = None
    if args.frame:
        frame = read_frame(args.frame)
        w, h = cf.camera.imagersize
        if frame.shape[1] != w or frame.shape[0] != h:
            raise InputFileError(args.frame, f"image is {frame.shape[1]}×{frame.shape[0]} px but the camera "
                                             f"is {w}×{h}")
    t0 = time.perf_counter()
    products = compute_products(cf.camera, cf.covariance, bearing_tolerance_deg=args.bearing_tolerance_deg)
    bm = products.bearing_model
    paths = write_products(args.output, cf, products, bm, formats=args.formats, frame=frame)
    dt = time.perf_counter() - t0
    for n in products.notes:
        print(f"note: {n}", file=sys.stderr)
    if bm is not None:
        print(f"bearing model: degree {bm.degree}, max error {bm.max_error_deg:.4f}°, rms {bm.rms_error_deg:.2g}°",
              file=sys.stderr)
    print(f"wrote {len(paths)} files to {args.output} in {dt:.2f} s: {', '.join(p.name for p in paths)}")
    return 0
