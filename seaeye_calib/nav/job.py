"""``seaeye match`` as a library call: find the inputs of a DATASET, read them, match, write.

``run_match_job`` is what the command calls; everything it reads is validated here, at the edge.
Defaults follow the dataset layout (INTERFACES): ``DATASET/nmea.log`` when neither ``nmea`` nor
``ais_csv`` is given, ``DATASET/frames.csv``, ``DATASET/detections.jsonl`` when ``detections`` is not
given. With ``strict`` any counted problem in any input file (NMEA, CSV, frames, detections) makes
the job fail with ``InputFileError`` before anything is written.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

from seaeye_calib.errors import InputFileError, RefusedError
from seaeye_calib.nav.ais_csv import read_ais_csv_files
from seaeye_calib.nav.dataset import read_detections_jsonl, read_frames_csv
from seaeye_calib.nav.matches_csv import write_candidates_csv, write_matches_csv
from seaeye_calib.nav.matching import MatchOptions, MatchResult, match
from seaeye_calib.nav.nmea import read_nmea_files
from seaeye_calib.nav.ownship import OwnShipOptions
from seaeye_calib.nav.records import NavLog
from seaeye_calib.nav.targets import TargetOptions


@dataclass
class MatchJob:
    result: MatchResult
    log: NavLog
    reports: list          # LineReport of every input file (logs, frames, detections)
    inputs: dict           # what was read: {"nmea": [...], "ais_csv": [...], "frames": ..., "detections": ...}


def _is_guess(camera_path) -> bool:
    """An INIT file with a datasheet field of view instead of intrinsics (lens unknown)."""
    try:
        with open(camera_path, encoding="utf-8") as f:
            d = json.load(f)
        return isinstance(d, dict) and "intrinsics" not in d
    except (OSError, ValueError):
        return False


def run_match_job(dataset, camera_path, output, *, nmea=None, ais_csv=None, detections=None, candidates=None,
                  strict=False, reference="waterline", heading_deg=None, position_deg=None,
                  estimate_attitude=True, gate_chi2=None, model_sigma_px=None) -> MatchJob:
    """Read, match, write ``output`` (and ``candidates`` if given). See the module docstring."""
    from seaeye_calib.camera_file import read_init

    if gate_chi2 is not None and not (gate_chi2 > 0 and math.isfinite(gate_chi2)):
        raise RefusedError(f"--gate must be a positive number, got {gate_chi2}")
    if model_sigma_px is not None and not (model_sigma_px >= 0 and math.isfinite(model_sigma_px)):
        raise RefusedError(f"--model-sigma-px must be a number >= 0, got {model_sigma_px}")
    if position_deg is not None:
        lat, lon = position_deg
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise RefusedError(f"--position {lat},{lon}: latitude must be in [-90, 90], longitude in [-180, 180]")
    dataset = Path(dataset)
    if not dataset.is_dir():
        raise InputFileError(dataset, "not a folder (expected a DATASET with frames.csv)")
    if not nmea and not ais_csv:
        default = dataset / "nmea.log"
        if not default.exists():
            raise InputFileError(default, "not found: give the navigation logs with --nmea and/or --ais-csv")
        nmea = [default]
    frames_path = dataset / "frames.csv"
    if not frames_path.exists():
        raise InputFileError(frames_path, "not found: the frame times come from DATASET/frames.csv")
    if detections is None:
        default = dataset / "detections.jsonl"
        if not default.exists():
            raise RefusedError("no detections: give --detections D.jsonl (for example from `seaeye estimate`), or "
                               "put detections.jsonl in the DATASET; match has no built-in detector yet")
        detections = default

    cam_file = read_init(camera_path)
    camera = cam_file.camera
    log = NavLog()
    if nmea:
        log.extend(read_nmea_files(nmea))
    if ais_csv:
        log.extend(read_ais_csv_files(ais_csv))
    frames, frames_report = read_frames_csv(frames_path)
    dets = read_detections_jsonl(detections, frames)
    reports = list(log.reports) + [frames_report, dets.report]
    # a bad line is counted and skipped, but a file of which no line is usable is the wrong file
    # (truth.json given as --nmea: 0 matches written, exit 0): refused when it is the frames, the
    # detections or every navigation log; one log of several is said (commands/match.py) and the
    # others are used (a day's logs with one garbled capture among them)
    nav = {id(r) for r in log.reports}
    every_nav = all(r.unusable for r in log.reports)
    fatal = [r for r in reports if r.unusable and (every_nav or id(r) not in nav)]
    if fatal:
        raise InputFileError(fatal[0].path, f"no usable line: {fatal[0].counts()} — is it the right file?")
    if strict:
        bad = [r for r in reports if r.n_problems]
        if bad:
            r = bad[0]
            more = f" (and {len(bad) - 1} more file(s) with problems)" if len(bad) > 1 else ""
            raise InputFileError(r.path, f"--strict: {r.counts()}{more}")
    if not frames:
        raise RefusedError(f"{frames_path}: no frame with a usable time")

    options = MatchOptions()
    options = replace(options, targets=TargetOptions(reference=reference),
                      own=OwnShipOptions(fixed_heading_deg=heading_deg,
                                         fixed_position_deg=None if position_deg is None else tuple(position_deg)))
    assoc = options.association
    if model_sigma_px is None and _is_guess(camera_path):
        model_sigma_px = 0.01 * camera.imagersize[0]   # a datasheet lens: edges may be tens of px off
    assoc = replace(assoc, estimate_attitude=estimate_attitude,
                    **({"gate_chi2": gate_chi2} if gate_chi2 is not None else {}),
                    **({"model_sigma_px": model_sigma_px} if model_sigma_px is not None else {}))
    options = replace(options, association=assoc)

    result = match(camera, log, frames, dets, options)
    write_matches_csv(output, result.rows)
    if candidates:
        write_candidates_csv(candidates, result.candidates)
    inputs = {"nmea": [os.fspath(p) for p in (nmea or [])], "ais_csv": [os.fspath(p) for p in (ais_csv or [])],
              "frames": os.fspath(frames_path), "detections": os.fspath(detections)}
    return MatchJob(result, log, reports, inputs)
