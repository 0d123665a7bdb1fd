"""Pair AIS targets with detected vessels: image points with ground-truth range and bearing.

Reads the DATASET's frames.csv (frame times), its navigation logs — NMEA 0183 (AIS !AIVDM/!AIVDO,
own ship GGA/RMC/GLL/HDT/THS/VTG/ZDA; TAG-block, ISO-prefixed or plain serial captures) and/or AIS
CSV exports (Danish Maritime Authority or NOAA MarineCadastre layouts, detected from the header) —
and the detections (detections.jsonl: waterline pixel u, v per detection). For each frame it
interpolates the own ship and every AIS track to the frame time, moves each target's position from
its AIS antenna to the hull's near waterline point (type 5/24 dimensions), computes range and
relative bearing with GeographicLib, predicts the waterline pixel with the camera guess, estimates
the frame's attitude, gates and assigns. Written: matches.csv with the detected pixel and the AIS
range/bearing (columns in docs/match.md).

Defaults: --nmea DATASET/nmea.log when no log is given; --detections DATASET/detections.jsonl.
Bad input lines never stop the run: they are counted by kind and reported with their first line
numbers; --strict turns any of them into a failure (exit 1) before anything is written.

examples:
  seaeye match sim1 --camera sim1/camera_init.json -o sim1/matches.csv
  seaeye match trial --camera cam.json -o m.csv --nmea bridge.log ais_rx2.log --detections det.jsonl
  seaeye match shore --camera cam.json -o m.csv --ais-csv aisdk.csv --position 55.70,12.60 --heading-deg 212.5
"""

from __future__ import annotations

import argparse
import sys

from seaeye_calib.commands.argtypes import output_file

HELP = "AIS and own-ship logs → image points with ground-truth range and bearing (matches.csv)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="dataset folder (frames.csv, nmea.log, …)")
    parser.add_argument("--camera", required=True, metavar="CAM.json",
                        help="camera guess: camera.json or an INIT file (camera_init.json)")
    parser.add_argument("-o", "--output", required=True, metavar="matches.csv", type=output_file, help="matches to write")
    parser.add_argument("--nmea", nargs="+", action="extend", metavar="F", help="NMEA 0183 log file(s); repeatable")
    parser.add_argument("--ais-csv", nargs="+", action="extend", metavar="F",
                        help="AIS CSV export(s) (DMA or NOAA layout); repeatable")
    parser.add_argument("--detections", metavar="D.jsonl", help="detections (default DATASET/detections.jsonl)")
    parser.add_argument("--strict", action="store_true", help="fail on any bad input line")
    parser.add_argument("--candidates", metavar="C.csv", type=output_file,
                        help="also write every candidate target per frame with its predicted pixel")
    parser.add_argument("--reference", choices=("waterline", "centre", "antenna"), default="waterline",
                        help="target point: near-side waterline on the line of sight (default), hull centre, or "
                             "the AIS antenna itself")
    parser.add_argument("--heading-deg", type=float, metavar="DEG",
                        help="fixed own heading (true, degrees) instead of HDT/THS/COG: a shore or moored camera")
    parser.add_argument("--position", type=_latlon, metavar="LAT,LON",
                        help="fixed camera position (degrees) instead of GPS sentences: a shore camera")
    parser.add_argument("--no-attitude", action="store_true",
                        help="do not estimate each frame's pitch/roll/heading correction (a steady camera)")
    parser.add_argument("--gate", type=float, metavar="CHI2", help="association gate on d² (default 13.8)")
    parser.add_argument("--model-sigma-px", type=float, metavar="PX",
                        help="prediction error of the camera guess beyond attitude (default 2 px; 1%% of the "
                             "image width for a datasheet INIT)")


def _latlon(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    return lat, lon


def run(args) -> int:
    from seaeye_calib.nav.job import run_match_job
    job = run_match_job(args.dataset, args.camera, args.output, nmea=args.nmea, ais_csv=args.ais_csv,
                        detections=args.detections, candidates=args.candidates, strict=args.strict,
                        reference=args.reference, heading_deg=args.heading_deg, position_deg=args.position,
                        estimate_attitude=not args.no_attitude, gate_chi2=args.gate,
                        model_sigma_px=args.model_sigma_px)
    err = sys.stderr
    for rep in job.reports:
        print(rep.summary_line() + (" — warning: no usable line, is it the right file? (the other logs are used)"
                                    if rep.unusable else ""), file=err)
    for line in job.result.summary.lines():
        print(line, file=err)
    print(f"wrote {args.output}: {len(job.result.rows)} matches", file=err)
    return 0
