"""The whole commissioning chain on simulated data, and how it compares with the thesis's approach.

For each preset (thesis-sd, fullhd):

1. ``simulate`` a commissioning recording (frames, NMEA log, INIT, truth);
2. ``calibrate DATASET --init INIT`` in its automatic mode (fit/auto.py): horizon points, vessel
   detections with the INIT camera, AIS matching, a bootstrap fit, re-matching with the fitted
   camera and refits until the matches stop changing (intermediate files in OUT/<preset>/calibrate/);
3. ``export`` the products of the fitted camera (+ range rings on a frame);
4. ``estimate`` with the fitted camera → detections.jsonl;
5. ``evaluate`` against truth.json; and the same detections ranged by the thesis's flat-sea model
   (seed §3.4.3: FOV pinhole rectified by the lens, d = h / tan β, per-frame horizon correction of
   the pitch, INIT height) → a side-by-side table per range band with the ±0.3 / ±1 px floors.

Each step is the ``seaeye`` command a user would run (printed as it runs), so OUT holds exactly what
a commissioning engineer would have: datasets, CSVs, camera.json, report, products and plots.

The INIT handed to calibrate is the simulator's datasheet INIT as written, with the sensor's pixel
aspect (fy/fx), which a datasheet states (square pixels, or PAL's digitisation aspect): two datasheet
FOVs of a strongly distorted lens give a wrong aspect, and fy trades against the height (DESIGN §5).
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seaeye_calib.errors import SeaeyeError

PRESETS = {"thesis-sd": {"frames": 60, "targets": 14}, "fullhd": {"frames": 20, "targets": 14}}
BAND_NAMES = ["0–1 km", "1–2 km", "2–3 km", "3–5 km", "5–10 km", "10+ km"]


def _run(argv: list[str], log) -> None:
    from seaeye_calib.cli import main
    print("$ seaeye " + " ".join(shlex.quote(a) for a in argv), file=log, flush=True)
    t0 = time.perf_counter()
    rc = main(argv)
    if rc != 0:
        raise SeaeyeError(f"demo step failed (exit {rc}): seaeye {' '.join(argv)}")
    print(f"  ({time.perf_counter() - t0:.1f} s)", file=log, flush=True)


def thesis_ranges(records: list[dict], init: dict, fitted_lens: tuple[str, list], horizon_csv: Path) -> list[dict]:
    """The detections ranged by the thesis's flat-sea model instead (same waterline pixels).

    Model: ThesisFlat from INIT's FOVs, height and pitch (geometry/flat.py), pixels rectified by the
    fitted lens (the thesis rectified with a chessboard calibration), the pitch re-set per frame from
    that frame's horizon point nearest the centre column (its horizon correction). A frame without a
    horizon keeps the INIT pitch.
    """
    import jax.numpy as jnp

    from seaeye_calib.geometry import flat

    w, h = init["imagersize"]
    hfov = init.get("hfov_deg")
    vfov = init.get("vfov_deg")
    lensmodel, intr = fitted_lens
    base = flat.ThesisFlat.from_fov((w, h), hfov, vfov, init["mount"]["height_m"], init["mount"]["pitch_deg"],
                                    init["mount"].get("yaw_deg", 0.0), lensmodel=lensmodel, intrinsics=intr)
    hz = _horizon_by_frame(horizon_csv)
    out = []
    models = {}
    for rec in records:
        fr = rec["frame"]
        if fr not in models:
            pts = hz.get(fr)
            m = base
            if pts:
                pts = np.asarray(pts)
                m = flat.with_horizon_correction(base, pts[np.argmin(np.abs(pts[:, 0] - (w - 1) / 2))])
            models[fr] = m
        s, b = flat.pixel_to_range_bearing(models[fr], jnp.array([rec["u"], rec["v"]], float))
        s = float(s)
        r = dict(rec)
        r["range_m"] = s if math.isfinite(s) and s > 0 else None
        r["rel_bearing_deg"] = float(np.rad2deg(b))
        for k in ("range_near_m", "range_far_m", "range_sigma_m", "bearing_sigma_deg"):
            r[k] = None
        out.append(r)
    return out


def _horizon_by_frame(path: Path) -> dict:
    from seaeye_calib.csvio import csv_rows
    hz = {}
    for _, row in csv_rows(path, ["frame", "u", "v"]):
        hz.setdefault(row["frame"], []).append((float(row["u"]), float(row["v"])))
    return hz


@dataclass
class PresetResult:
    preset: str
    ours: object      # evaluate.Metrics
    thesis: object    # evaluate.Metrics
    fitted: dict      # camera.json of the fit
    truth: dict       # truth camera
    seconds: float
    tracked: object = None   # evaluate.Metrics of the same detections' track ranges and bearings


def run_preset(out: Path, preset: str, *, frames: int, targets: int, seed: int, log=sys.stderr,
               progress: bool = True) -> PresetResult:
    from seaeye_calib import evaluate as ev
    from seaeye_calib.atomic import atomic_open

    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    data = out / "dataset"
    quiet = [] if progress else ["--no-progress"]
    init_path = data / "camera_init.json"
    # (a dataset kept from before simulate wrote the sensor's pixel_aspect is made again)
    if not (data / "truth.json").exists() or "pixel_aspect" not in json.loads(init_path.read_text()):
        _run(["simulate", str(data), "--preset", preset, "--frames", str(frames), "--targets", str(targets),
              "--seed", str(seed), "--force"], log)
    truth = json.loads((data / "truth.json").read_text())
    init = json.loads(init_path.read_text())
    tc = truth["camera"]

    # the automatic chain: horizon → detect (INIT) → match → bootstrap fit → re-match → fit … (fit/auto.py)
    _run(["calibrate", str(data), "--init", str(init_path), "-o", str(out / "camera.json"),
          "--work", str(out / "calibrate"), "--report", str(out / "report")], log)
    first = data / truth["frames"][0]["file"]
    _run(["export", str(out / "camera.json"), "-o", str(out / "products"), "--frame", str(first)], log)
    _run(["estimate", "--camera", str(out / "camera.json"), str(data), "-o", str(out / "detections.jsonl"),
          "--annotate", str(out / "annotated")] + quiet, log)
    _run(["evaluate", "--detections", str(out / "detections.jsonl"), "--truth", str(data / "truth.json"),
          "-o", str(out / "evaluation"), "--label", f"{preset}: seaeye_calib"], log)

    fitted = json.loads((out / "camera.json").read_text())
    dets = ev.read_detections(out / "detections.jsonl")
    ours = ev.evaluate(dets, truth)
    th_recs = thesis_ranges(dets.records, init, (fitted["lensmodel"], fitted["intrinsics"]), out / "calibrate" / "horizon.csv")
    with atomic_open(out / "detections_thesis.jsonl", "w") as f:
        for r in th_recs:
            f.write(json.dumps(r, allow_nan=False) + "\n")
    thesis = ev.evaluate(th_recs, truth)
    ev.write_metrics(out / "evaluation_thesis", thesis)
    ev.write_plots(out / "evaluation_thesis", thesis, label=f"{preset}: thesis flat-sea model")
    tracked = ev.evaluate([ev.tracked(r) for r in dets.records], truth)
    ev.write_metrics(out / "evaluation_tracked", tracked)
    return PresetResult(preset, ours, thesis, fitted, tc, time.perf_counter() - t0, tracked)


def _pct(x) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:.1f}%"


def table(res: PresetResult) -> str:
    """The per-band comparison and the fitted-vs-true camera, as text."""
    lines = [f"== {res.preset}: median |range error| by true range (same detections) ==",
             f"{'band':<9} {'n':>4} {'no rng':>6} {'seaeye':>8} {'thesis':>8} {'±0.3px':>8} {'±1px':>8}  {'beats thesis':>12} {'≤1.2×0.3px':>10}"
             f"  {'tracked':>8}"]
    tracked = res.tracked.bands if res.tracked is not None else [None] * len(res.ours.bands)
    for i, (b, bt, btr) in enumerate(zip(res.ours.bands, res.thesis.bands, tracked)):
        if b.count == 0:   # (the thesis model and the tracks may still have values here)
            lines.append(f"{BAND_NAMES[i]:<9} {0:>4} {b.no_range:>6} {'—':>8} {_pct(bt.median_abs_rel_error):>8} "
                         f"{'':>8} {'':>8}  {'':>12} {'':>10}"
                         f"  {_pct(btr.median_abs_rel_error if btr is not None else None):>8}")
            continue
        f03, f1 = b.floor(0.3), b.floor(1.0)
        f03v = getattr(f03, "abs_rel_error", None) if f03 is not None else None
        f1v = getattr(f1, "abs_rel_error", None) if f1 is not None else None
        ours, th = b.median_abs_rel_error, bt.median_abs_rel_error
        beats = ("yes" if ours < th else "NO") if (ours is not None and th is not None) else "—"
        lo = b.range_min_m
        floor_ok = "—"
        if lo < 5000 and f03v is not None and ours is not None:
            floor_ok = "yes" if ours <= 1.2 * f03v else "NO"
        lines.append(f"{BAND_NAMES[i]:<9} {b.count:>4} {b.no_range:>6} {_pct(ours):>8} {_pct(th):>8} {_pct(f03v):>8} {_pct(f1v):>8}  "
                     f"{beats if lo >= 2000 else '(n/a)':>12} {floor_ok:>10}"
                     f"  {_pct(btr.median_abs_rel_error if btr is not None else None):>8}")
    o = res.ours
    deg = lambda x: "–" if x is None else f"{x:.3f}°"   # (None: no detection matched)
    met = "–" if o.bearing_mae_deg is None else ("met" if o.bearing_mae_deg <= 0.1 else "NOT met")
    lines.append(f"bearing MAE: seaeye {deg(o.bearing_mae_deg)} (goal ≤ 0.1°: {met}), "
                 f"thesis {deg(res.thesis.bearing_mae_deg)}; recall {_pct(o.recall)}, precision {_pct(o.precision)}")
    lines.append("no rng: matched detections with no range (waterline at or above the horizon), not in n nor in "
                 "the medians")
    if res.tracked is not None:
        lines.append("tracked: the same detections' frame-to-frame tracks (track_range_m, track_rel_bearing_deg: "
                     f"a Kalman filter over the frames so far); bearing MAE {deg(res.tracked.bearing_mae_deg)}")
    lines.append("camera: fitted vs true")
    fi, ti = res.fitted["intrinsics"], res.truth["intrinsics"]
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    sig = {}
    cov = res.fitted.get("covariance")
    if cov:
        for n, row in zip(cov["parameters"], cov["matrix"]):
            sig[n] = math.sqrt(max(row[cov["parameters"].index(n)], 0.0))
    for i, n in enumerate(names[:len(fi)]):
        s = sig.get(n) or (sig.get("f") if n in ("fx", "fy") else None)
        lines.append(f"  {n:<7} {fi[i]:>12.5g} {ti[i]:>12.5g}  Δ {fi[i] - ti[i]:+.4g}" + (f"  (σ {s:.3g})" if s else ""))
    for n, key in (("height", "height_m"), ("pitch", "pitch_deg"), ("roll", "roll_deg"), ("yaw", "yaw_deg")):
        a, b = res.fitted["mount"][key], res.truth["mount"][key]
        s = sig.get(n)
        lines.append(f"  {n:<7} {a:>12.5g} {b:>12.5g}  Δ {a - b:+.4g}" + (f"  (σ {s:.3g})" if s else ""))
    lines.append(f"({res.seconds:.0f} s)")
    return "\n".join(lines)


def run_demo(out: str | Path, *, presets=("thesis-sd", "fullhd"), frames: int | None = None, seed: int = 7,
             log=sys.stderr, progress: bool = True) -> list[PresetResult]:
    """Run the chain for each preset into OUT/<preset>/ and print the comparison tables on stdout."""
    out = Path(out)
    results = []
    for p in presets:
        if p not in PRESETS:
            raise SeaeyeError(f"unknown preset {p!r}: choose from {', '.join(PRESETS)}")
        cfg = dict(PRESETS[p])
        if frames:
            cfg["frames"] = frames
        print(f"\n### {p}: {cfg['frames']} frames, {cfg['targets']} vessels, seed {seed} → {out / p}", file=log, flush=True)
        r = run_preset(out / p, p, frames=cfg["frames"], targets=cfg["targets"], seed=seed, log=log, progress=progress)
        results.append(r)
        text = table(r)
        print(text, flush=True)
        (out / p / "summary.txt").write_text(text + "\n")
    return results
