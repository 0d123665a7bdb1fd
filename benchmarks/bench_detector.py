"""Classical vessel detector and waterline refinement: speed on one core, recall, false detections
and sub-pixel waterline accuracy on simulated datasets (written to a temporary folder).

Speed: ``ClassicalDetector.detect`` per frame with OpenCV and BLAS pinned to one thread (wall
clock, and frames per second of process CPU time, which depends less on other jobs), the
frame's ``FrameScene`` built beforehand (the runner builds it for the horizon anyway; its
``px_per_m`` / ``range_m`` calls made by the detector are included); the fastest of
``SEAEYE_BENCH_ROUNDS`` (4) passes over the frames, with the slowest-to-fastest ratio. Recall: visible targets below
5 km with a box ≥ 2 px tall and wide (``match_truth``: IoU ≥ 0.3, or the truth waterline inside a
box at most 3× the target's); false detections per detection. Waterline: median |v − v_true| at our
u (truth ``waterline_slope`` applied) over the matched hulls whose edge was found; the peer is the
detector's box bottom without refinement on the same hulls.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import bench_rounds, one_thread


def _frames(ds: Path):
    import cv2

    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.estimate.scene import frame_scene
    truth = json.loads((ds / "truth.json").read_text())
    cam = camera_from_dict(truth["camera"]).camera
    return [(cv2.imread(str(ds / f["file"])), frame_scene(cam, np.radians(f["pitch_deg"]), np.radians(f["roll_deg"])), f)
            for f in truth["frames"]]


def _fps(det, frames, rounds=None):
    """Frames per second of wall time and of CPU time, of the fastest of ``rounds`` (default
    ``SEAEYE_BENCH_ROUNDS``, 4) passes over the frames (at least 10 frames and 0.5 s each), and
    the slowest pass's time over the fastest's: the host is shared, and another tenant's burst
    only ever adds time (the minimum over repeats, as Python's ``timeit``)."""
    rounds = rounds or bench_rounds()
    for img, sc, _ in frames[:2]:
        det.detect(img, sc)  # warm-up (JAX compilations of the scene callables)
    passes = []
    for _ in range(rounds):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while n < max(10, len(frames)) or time.perf_counter() - t0 < 0.5:
            img, sc, _ = frames[n % len(frames)]
            det.detect(img, sc)
            n += 1
        passes.append(((time.perf_counter() - t0) / n, max(time.process_time() - c0, 1e-9) / n))
    best = min(passes)
    return 1.0 / best[0], 1.0 / best[1], max(p[0] for p in passes) / best[0]


def _score(det, frames):
    from seaeye_calib.vision.detector_classical import match_truth
    from seaeye_calib.vision.waterline import refine_waterline
    tp = n_eval = fp = n_det = 0
    wl_err, box_err, n_wl, n_fb, t_wl = [], [], 0, 0, 0.0
    for img, sc, f in frames:
        boxes = [d.box for d in det.detect(img, sc)]
        m = match_truth(boxes, f["targets"], min_box_px=2.0)
        tp, n_eval, fp, n_det = tp + m["tp"], n_eval + m["n_eval"], fp + m["fp"], n_det + m["n_det"]
        for j, b in m["matches"].items():
            t = f["targets"][j]
            if not (t["visible"] and t["u"] is not None and t["range_m"] < 5000 and t["box"][3] - t["box"][1] >= 2):
                continue
            refine_waterline(img, b, horizon_v=sc.horizon_v)   # warm: a box's first region shape compiles (~1 s)
            t0 = time.perf_counter()
            wl = refine_waterline(img, b, horizon_v=sc.horizon_v)
            t_wl += time.perf_counter() - t0
            n_wl += 1
            if not wl.found:
                n_fb += 1
                continue
            v_true = t["v"] + (t["waterline_slope"] or 0.0) * (wl.u - t["u"])
            wl_err.append(abs(wl.v - v_true))
            box_err.append(abs(b[3] - v_true))
    return dict(recall=tp / max(n_eval, 1), n_eval=n_eval, fp_rate=fp / max(n_det, 1), fp=fp, n_det=n_det,
                wl_median=float(np.median(wl_err)) if wl_err else float("nan"),
                wl_p90=float(np.percentile(wl_err, 90)) if wl_err else float("nan"),
                box_median=float(np.median(box_err)) if box_err else float("nan"),
                fallback=n_fb / max(n_wl, 1), n_wl=n_wl, ms_wl=1000 * t_wl / max(n_wl, 1))


def run() -> list[dict]:
    with one_thread():
        return _rows()


def _rows() -> list[dict]:
    from seaeye_calib.sim import simulate_dataset
    from seaeye_calib.vision.detector_classical import ClassicalDetector

    det = ClassicalDetector()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_detector_") as tmp:
        sets = {}
        for preset, frames, seed in (("thesis-sd", 12, 11), ("fullhd", 4, 12)):
            ds = simulate_dataset(Path(tmp) / preset, preset, frames=frames, seed=seed)
            sets[preset] = _frames(ds)
        for preset, label, goal in (("thesis-sd", "704×576", 25.0), ("fullhd", "1920×1080", None)):
            fps, fps_cpu, spread = _fps(det, sets[preset])
            peer = {}
            if preset == "fullhd":
                # what the fine far strip costs (docs/detector.md, step 1): the same frames without it
                fps0, _, _ = _fps(ClassicalDetector(fine_strip_m=0.0), sets[preset])
                peer = dict(peer="without the fine far strip", peer_value=fps0, ratio=fps / fps0)
            rows.append(dict(figure=f"classical detector fps {label}, 1 core, fastest pass", value=fps, unit="fps",
                             goal=f"≥ {goal:g} fps" if goal else None, ok=(fps >= goal) if goal else None, **peer))
            rows.append(dict(figure=f"classical detector fps {label}, by CPU time (less load-dependent)",
                             value=fps_cpu, unit="fps", goal=None, ok=None))
            rows.append(dict(figure=f"classical detector {label}: slowest / fastest pass (host noise)",
                             value=spread, unit="×", goal=None, ok=None))
        for preset in ("thesis-sd", "fullhd"):
            r = _score(det, sets[preset])
            n = len(sets[preset])
            rows.append(dict(figure=f"detector recall, {preset} ({n} frames, {r['n_eval']} vessels < 5 km, box ≥ 2 px)",
                             value=100 * r["recall"], unit="%", goal="≥ 90 %", ok=bool(r["recall"] >= 0.9)))
            rows.append(dict(figure=f"detector false detections, {preset} ({r['fp']} of {r['n_det']})",
                             value=100 * r["fp_rate"], unit="%", goal="≤ 5 %", ok=bool(r["fp_rate"] <= 0.05)))
            rows.append(dict(figure=f"waterline median |dv|, {preset} ({r['n_wl']} hulls, fallback {100 * r['fallback']:.0f} %, "
                                    f"p90 {r['wl_p90']:.2f} px)",
                             value=r["wl_median"], unit="px", goal="≤ 0.3 px", ok=bool(r["wl_median"] <= 0.3),
                             peer="detector box bottom", peer_value=r["box_median"],
                             ratio=(r["box_median"] / r["wl_median"]) if r["wl_median"] > 0 else None))
            rows.append(dict(figure=f"waterline refinement time per hull, {preset} (warm, one box per call)", value=r["ms_wl"], unit="ms",
                             goal=None, ok=None))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
