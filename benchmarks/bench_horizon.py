"""Horizon detection: speed on one core and accuracy, against a plain Canny + Hough baseline.

The baseline is the thesis-era method: 5×5 Gaussian blur, Canny (50, 150), ``cv2.HoughLines``
(1 px, 0.5°), the strongest line within ±25° of horizontal taken as the horizon (a straight line,
integer parameters, no refusal). Both run on the same frames in the same process with OpenCV pinned
to one thread: scenes of the tests' own renderer (vision/horizon_scenes.py: clouds, glitter, boats,
mast and bow) at 704×576 and 1920×1080, and, when the simulator is there, thesis-sd sim frames.
Accuracy = median |Δv| of each method's horizon against the exact one at 64 columns (the detector:
at its own points; a refused frame counts as a miss, listed separately).

Speed is given twice: as throughput (frames per second of wall time, the frames in turn) and as the
best of 7 runs per frame (process CPU time; on a shared machine other processes slow the first down),
and, for the detector, with ``prior=`` (the previous frame's result, as a video runner calls it).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from benchmarks import one_thread

STYLES = ("clear", "clouds", "glitter", "boats", "occluded")


def canny_hough(image):
    """Thesis-era baseline: v(u) of the strongest near-horizontal Hough line, or None."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    g = cv2.GaussianBlur(g, (5, 5), 0)
    edges = cv2.Canny(g, 50, 150)
    lines = cv2.HoughLines(edges, 1, np.pi / 360, max(50, g.shape[1] // 8))
    if lines is None:
        return None
    for rho, theta in lines[:, 0]:  # sorted by votes
        if abs(np.degrees(theta) - 90.0) <= 25.0:
            s, c = np.sin(theta), np.cos(theta)
            return lambda u, rho=rho, s=s, c=c: (rho - np.asarray(u, float) * c) / s
    return None


def _time(fn, frames, min_s=1.5, min_n=10):
    """Throughput (frames per second of wall time) over the frames in turn."""
    for f in frames:
        fn(f)  # warm-up
    n, t0 = 0, time.perf_counter()
    while n < min_n or time.perf_counter() - t0 < min_s:
        fn(frames[n % len(frames)])
        n += 1
    return n / (time.perf_counter() - t0)


def _time_best(fn, frames, reps=7):
    """1 / mean over the frames of each frame's best time of ``reps`` runs (process CPU time): on a
    shared machine the best of several runs is the cost of the work, the mean adds the neighbours'."""
    for f in frames:
        fn(f)  # warm-up
    best = [min(_cpu(fn, f) for _ in range(reps)) for f in frames]
    return 1.0 / float(np.mean(best))


def _cpu(fn, f):
    # process CPU time: the jitted edge fit runs on XLA's own threads, which thread time misses
    # (12–20 % of a frame); OpenCV is on one thread here, so this is the frame's cost on one core
    t0 = time.process_time()
    fn(f)
    return time.process_time() - t0


def _errors(frames, truths, detect):
    from seaeye_calib.vision import detect_horizon
    meds, missed = [], 0
    for img, hv in zip(frames, truths):
        u = np.linspace(0, len(hv) - 1, 64)
        if detect == "ours":
            r = detect_horizon(img)
            if not r.found:
                missed += 1
                continue
            u, v = r.points[:, 0], r.points[:, 1]
        else:
            line = canny_hough(img)
            if line is None:
                missed += 1
                continue
            v = line(u)
        t = np.interp(u, np.arange(len(hv)), hv)
        meds.append(np.abs(v - t))
    return (float(np.median(np.concatenate(meds))) if meds else float("nan")), missed


def run() -> list[dict]:
    with one_thread():
        return _rows()


def _rows() -> list[dict]:
    from seaeye_calib.vision import detect_horizon
    from seaeye_calib.vision.horizon_scenes import render_scene

    rows = []
    sets = {}
    for size in ((1920, 1080), (704, 576)):
        scenes = [render_scene(s, seed=40 + i, size=size) for i, s in enumerate(STYLES[:3] if size[0] > 1000 else STYLES)]
        sets[size] = ([s.image for s in scenes], [s.horizon_v for s in scenes])
    try:
        import seaeye_calib.sim as sim
        fr = sim.FrameRenderer(sim.build_scenario(sim.get_preset("thesis-sd"), sim.SimOptions.from_kwargs(frames=3, seed=7)))
        rfs = [fr.render(i) for i in range(3)]
        sets["sim thesis-sd"] = ([r.image_bgr for r in rfs], [r.horizon_v for r in rfs])
    except ImportError:
        pass

    for size in ((1920, 1080), (704, 576)):
        frames, truths = sets[size]
        fps = _time(lambda f: detect_horizon(f), frames)
        fps_b = _time(canny_hough, frames)
        label = f"{size[0]}×{size[1]}"
        hd = size[0] > 1000
        rows.append(dict(figure=f"horizon fps {label}, 1 core", value=fps, unit="fps",
                         goal="≥ 30 fps" if hd else None, ok=(fps >= 30) if hd else None,
                         peer="Canny+Hough (thesis-era)", peer_value=fps_b, ratio=fps / fps_b))
        # the same, as the best of 7 runs per frame (less sensitive to other work on the machine)
        fps = _time_best(lambda f: detect_horizon(f), frames)
        fps_b = _time_best(canny_hough, frames)
        rows.append(dict(figure=f"horizon fps {label}, 1 core, best of 7 per frame", value=fps, unit="fps",
                         goal="≥ 30 fps" if hd else None, ok=(fps >= 30) if hd else None,
                         peer="Canny+Hough (thesis-era)", peer_value=fps_b, ratio=fps / fps_b))
        # as a video runner calls it: with the previous frame's result as ``prior`` (a steady
        # camera: each frame's own earlier result)
        priors = {id(f): detect_horizon(f) for f in frames}
        fps_p = _time_best(lambda f: detect_horizon(f, prior=priors[id(f)]), frames)
        rows.append(dict(figure=f"horizon fps {label}, 1 core, with prior=, best of 7 per frame", value=fps_p,
                         unit="fps", goal=None, ok=None, peer="Canny+Hough (thesis-era)", peer_value=fps_b,
                         ratio=fps_p / fps_b))
    for key, (frames, truths) in sets.items():
        label = key if isinstance(key, str) else f"own scenes {key[0]}×{key[1]}"
        e, miss = _errors(frames, truths, "ours")
        e_b, miss_b = _errors(frames, truths, "baseline")
        rows.append(dict(figure=f"horizon median |dv|, {label} ({len(frames)} frames; refused {miss}, baseline misses {miss_b})",
                         value=e, unit="px", goal="≤ 0.3 px", ok=bool(e <= 0.3), peer="Canny+Hough (thesis-era)",
                         peer_value=e_b, ratio=(e_b / e) if e > 0 else None))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
