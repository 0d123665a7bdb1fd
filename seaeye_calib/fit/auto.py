"""``calibrate DATASET`` with nothing else: horizon → detections → match → fit → re-match → refit.

The loop (DESIGN §6, "refit and re-associate"):

1. horizon points of every frame (vision/horizon.py) → WORK/horizon.csv;
2. vessel detections: DATASET/detections.jsonl when present, else the runner's built-in classical
   detector with the INIT camera (estimate/job.py) → WORK/detections.jsonl;
3. match AIS to the detections with the INIT camera → WORK/matches_0.csv; a bootstrap fit of the
   few parameters a datasheet INIT gets most wrong and the first matches can carry (f, k1, pitch,
   roll, yaw — or only the attitude when the first matches come from too few vessels);
   matches whose waterline is the box-bottom fallback (no hull–sea edge) are fitted by their
   column only (fit/observations.py, ``FALLBACK_V_SIGMA_PX``): their row is biased by pixels;
4. re-match with the fitted camera (a tighter prediction, so more and surer pairs) → matches_k.csv;
   refit; stop when the set of (frame, MMSI) pairs changes by at most 1% (pairs at the gate's
   edge flip), or after ``max_rounds``.

WORK (default: beside the output, ``<output stem>.auto/``) keeps every intermediate file, so a
person can see what the fit was given and rerun any step by hand.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import Callable

from seaeye_calib.atomic import atomic_open
from seaeye_calib.camera_file import CameraFile, write_camera
from seaeye_calib.errors import RefusedError
from seaeye_calib.fit.observations import FALLBACK_WATERLINES


def detect_horizons(dataset: Path, out_csv: Path, camera=None, progress: bool = True) -> tuple[int, int]:
    """horizon.csv for every frame of DATASET; returns (frames with a horizon, frames)."""
    from tqdm import tqdm

    from seaeye_calib.vision import horizon_io as hio
    from seaeye_calib.vision.horizon import detect_horizon

    refs = hio.list_frames([dataset])
    rows, found = [], 0
    for fr in tqdm(hio.iter_frames(refs), total=len(refs), unit="frame", desc="horizon", file=sys.stderr,
                   disable=(not progress) or None, leave=False):
        if fr.image is None:
            continue
        res = detect_horizon(fr.image, camera=camera)
        if res.found:
            found += 1
            rows += [(fr.ref.name, u, v, w, s, res.confidence)
                     for (u, v), w, s in zip(res.points, res.weights, res.sigma_px)]
    hio.write_csv(out_csv, rows)
    return found, len(refs)


def _fit_matches(mcsv: Path, out: Path, say, min_kept: int = 20) -> Path:
    """The matches to fit: ``mcsv`` itself, whose fallback waterlines (matches.csv's ``waterline``
    column) the fit counts by their column only (fit/observations.py); or, when fewer than
    ``min_kept`` edge waterlines would carry the rows, a copy (→ ``out``) with the fallbacks'
    method blanked, so that their rows count too (biased, but the only range information).

    A box-bottom fallback is not the waterline: on the simulated thesis-sd demo it lies +1.6 px
    (far) to +4.3 px (< 1 km) below the true one (median), while edge waterlines are unbiased
    (|median| ≤ 0.12 px); near AIS points fix the height, so biased rows moved it by a metre and
    more. Their columns are the box centres, as good as an edge match's (before session 7 they were
    left out altogether: thesis-sd demo bearing MAE 0.121°, now 0.086°). Waterlines given without a
    method (by hand, from truth) count fully.
    """
    with open(mcsv, newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames or [], list(reader)
    fb = [r for r in rows if (r.get("waterline") or "").strip() in FALLBACK_WATERLINES]
    if not fb:
        return mcsv
    if len(rows) - len(fb) >= min_kept:
        say(f"auto: {len(fb)} of {len(rows)} matches have no hull–sea edge (box-bottom or "
            f"box-offset waterline): "
            f"their column is fitted, not their row")
        return mcsv
    for r in fb:
        r["waterline"] = ""
    with atomic_open(out, newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    say(f"auto: {len(fb)} of {len(rows)} matches have no hull–sea edge (box-bottom or "
        f"box-offset waterline), too many to "
        f"leave their rows out: fitted fully → {out.name}")
    return out


def _pairs(matches_csv: Path) -> set[tuple[str, str]]:
    with open(matches_csv, newline="", encoding="utf-8") as f:
        return {(r["frame"], r["mmsi"]) for r in csv.DictReader(f)}


def auto_calibrate(dataset: Path, init_path: Path, init_cf: CameraFile, work: Path,
                   fit: Callable[..., tuple[object, CameraFile]], *, free: tuple[str, ...], max_rounds: int = 5,
                   say=lambda m: None, progress: bool = True):
    """Run the loop; ``fit(horizon_csv, matches_csv, names) -> (FitResult, CameraFile)`` does one fit.

    Returns (FitResult, CameraFile, info dict: files and per-round match counts).
    """
    from seaeye_calib.nav.job import run_match_job

    if not (dataset / "frames.csv").exists():
        raise RefusedError(f"{dataset}: no frames.csv — the automatic chain needs the DATASET's frames; "
                           "give --matches (and --horizon) to fit from files alone")
    if not (dataset / "nmea.log").exists():
        # (checked before the horizon and detector runs; calibrate has no --nmea of its own)
        raise RefusedError(f"{dataset}: no nmea.log — the automatic chain matches AIS from the DATASET's log; "
                           "for logs elsewhere run `seaeye match DATASET --nmea … --ais-csv …` and give "
                           "calibrate --matches (and --horizon)")
    work.mkdir(parents=True, exist_ok=True)  # (after the refusals up front: a refused run leaves nothing)
    hcsv = work / "horizon.csv"
    n_h, n_f = detect_horizons(dataset, hcsv, progress=progress)
    say(f"auto: horizon found in {n_h} of {n_f} frames → {hcsv}")
    dets = dataset / "detections.jsonl"
    if dets.exists():
        say(f"auto: using the DATASET's detections {dets}")
    else:
        from seaeye_calib.estimate.job import make_detector, run_estimate
        from seaeye_calib.estimate.runner import RunnerSettings
        dets = work / "detections.jsonl"
        s = run_estimate([str(dataset)], init_cf, output=str(dets), detector=make_detector("classical"),
                         settings=RunnerSettings(), progress=progress)
        if s.interrupted:   # (Ctrl-C in the detector's run ends the chain: nothing is fitted)
            raise KeyboardInterrupt
        if s.frames == 0:
            # (run_estimate leaves an earlier run's file as it was: it must not be fitted to)
            why = f" ({s.problems[0][0]}: {s.problems[0][1]})" if s.problems else ""
            raise RefusedError(f"{dataset}: no frame could be processed by the detector{why}; nothing to match")
        say(f"auto: {s.detections} vessel detections in {s.frames} frames (classical detector, INIT camera) → {dets}")
    cam_path, rounds = init_path, []
    result = cf = None
    prev = None
    converged = False
    for k in range(max_rounds):
        mcsv = work / f"matches_{k}.csv"
        # round 0 predicts with a datasheet lens: tens of px off towards the edges (a wide lens's FOV
        # read as a pinhole), so its gate is wider; later rounds use match's own model σ
        sigma = 0.03 * init_cf.camera.imagersize[0] if k == 0 else None
        job = run_match_job(dataset, cam_path, mcsv, detections=dets, model_sigma_px=sigma)
        pairs = _pairs(mcsv)
        rounds.append({"round": k, "camera": str(cam_path), "matches": len(pairs), "file": str(mcsv)})
        say(f"auto: round {k}: {len(pairs)} AIS matches with {'INIT' if k == 0 else cam_path.name} → {mcsv}")
        if not pairs and k == 0:
            raise RefusedError("no AIS target could be matched to a detection with the INIT camera: check INIT's "
                               "mount (yaw, pitch), the logs' time base and the detections (see " + str(work) + ")")
        if prev is not None and len(pairs ^ prev) <= max(2, 0.01 * len(pairs)):
            # a pair or two at the gate's edge may flip each round; that does not move the fit
            say(f"auto: the matches changed by {len(pairs ^ prev)} pairs (≤ max(2, 1 %)): converged after {k} refits")
            converged = True
            break
        fit_csv = _fit_matches(mcsv, work / f"matches_{k}_fit.csv", say)
        if k == 0:
            result, cf = _bootstrap(fit, hcsv, fit_csv, free, say)
            prev = None  # the bootstrap camera is not the answer: always re-match and fit everything
        else:
            result, cf = fit(hcsv, fit_csv, free)
            prev = pairs
        cam_path = work / f"camera_{k + 1}.json"
        write_camera(cam_path, cf)
        del job
    if not converged:
        say(f"auto: warning: the matches still changed after {max_rounds} rounds "
            f"({rounds[-1]['matches']} in the last): the camera is the last fit's, not a converged one")
    return result, cf, {"work": str(work), "horizon": str(hcsv), "detections": str(dets), "rounds": rounds,
                        "converged": converged}


def _bootstrap(fit, hcsv, mcsv, free, say):
    """First fit from INIT's matches: only what they can carry."""
    for names in (("f", "k1", "pitch", "roll", "yaw"), ("pitch", "roll", "yaw")):
        names = tuple(n for n in names if n in free) or ("pitch", "roll", "yaw")
        try:
            out = fit(hcsv, mcsv, names)
            say(f"auto: bootstrap fit of {','.join(names)} done")
            return out
        except RefusedError as e:
            say(f"auto: bootstrap fit of {','.join(names)} refused ({e}); trying fewer")
    raise RefusedError("even the attitude could not be fitted from the first matches: check INIT and the detections")
