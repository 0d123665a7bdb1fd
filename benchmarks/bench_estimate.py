"""The detector runner: per-frame time by stage at 1920×1080, and memory over a 10 000-frame video.

Stages (estimate/runner.py): horizon (+ this frame's attitude fit), detector (classical), waterline,
ranging (+ the frame-to-frame tracks). Goal: everything but the detector < 10 ms per 1080p frame. Frames are 8 simulated fullhd
frames rendered in memory (the truth camera is the runner's camera), processed in turn for a whole
number of horizon-tracking cycles (``RunnerSettings.horizon_track_frames`` tracked frames and one
full detection: the mean includes the full detections at their share); the first frames warm up
JIT. This is done in ``SEAEYE_BENCH_ROUNDS`` (default 4) rounds of the same frames (whole cycles,
at least 16 frames; one more round first to warm up) and the round with the smallest total of the
stages is printed, with the slowest-to-fastest ratio: the host is shared, and the minimum over
repeats is the usual estimate of a cost that other tenants only add to (Python's ``timeit``). The
horizon's peer is the same runner with a full detection on every frame.

Memory: a synthetic video (a few simulated 352×288 frames cycled, written with OpenCV's MJPG
writer in the benchmark) of ``SEAEYE_BENCH_VIDEO_FRAMES`` (default 10 000) frames streamed through
the runner; resident memory is sampled every 500 frames and its growth after the first 1 000 frames
reported (goal: flat, < 20 MB). The peer is the same loop with the runner replaced by only decoding
the frame (what the video reader itself costs).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from benchmarks import bench_rounds, one_thread


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _frames(preset, n, seed):
    from seaeye_calib import sim
    opt = sim.SimOptions.from_kwargs(frames=n, targets=12, seed=seed)
    sc = sim.build_scenario(sim.get_preset(preset), opt)
    fr = sim.FrameRenderer(sc)
    return [fr.render(i).image_bgr for i in range(n)], sc


def _stage_rows():
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner, RunnerSettings
    from seaeye_calib.vision.detector_classical import ClassicalDetector

    frames, sc = _frames("fullhd", 8, 3)
    cf = CameraFile(sc.camera)

    def timed(settings, n_frames, rounds):
        """Per-frame stage times (ms), wall time per frame (s) and targets per frame of the round
        with the smallest total of the stages, of ``rounds`` runs of the same ``n_frames`` frames
        (one runner throughout, after one such run to warm up: each new frame's shapes compile
        there), and the slowest round's total over the fastest's. The host is shared, and
        another tenant's burst only ever adds time."""
        runner = Runner(cf, ClassicalDetector(), settings)
        out = []
        for _ in range(rounds + 1):
            runner.timings.__init__()
            n_det = 0
            t0 = time.perf_counter()
            for k in range(n_frames):  # the frames in turn, again and again
                # (back at the first frame the time goes back too: the tracker starts afresh, a new clip)
                n_det += len(runner.process(frames[k % len(frames)], time_s=2.0 * (k % len(frames))).records)
            wall = (time.perf_counter() - t0) / runner.timings.frames
            out.append((runner.timings.per_frame_ms(), wall, n_det / runner.timings.frames))
        out = out[1:]
        sums = [sum(ms.values()) for ms, _, _ in out]
        return (*out[int(np.argmin(sums))], max(sums) / min(sums))

    st = RunnerSettings()
    # each round whole tracking cycles (tracked frames + the full detection after them), so that
    # its per-frame mean includes the periodic full detection at its real share; every round the
    # same frames, the full detections on the same ones (the runner's cycle count carries on)
    cycle = max(st.horizon_track_frames, 0) + 1
    rounds = bench_rounds()
    ms, wall, per, spread = timed(st, cycle * max(1, -(-16 // cycle)), rounds)
    ms_full, _, _, _ = timed(RunnerSettings(horizon_track_frames=0), 8, rounds)  # every frame a full detection
    rest = ms["horizon"] + ms["waterline"] + ms["ranging"]
    rows = [{"figure": f"1080p per frame: {k}", "value": v, "unit": "ms", "goal": None, "ok": None}
            for k, v in ms.items()]
    rows[0].update(peer="full detection every frame", peer_value=ms_full["horizon"],
                   ratio=ms_full["horizon"] / ms["horizon"])
    rows.append({"figure": "1080p per frame: all but the detector", "value": rest, "unit": "ms",
                 "goal": "< 10 ms", "ok": rest < 10.0})
    rows.append({"figure": f"1080p frame, whole runner ({per:.1f} targets/frame)",
                 "value": 1000 * wall, "unit": "ms", "goal": None, "ok": None})
    rows.append({"figure": f"slowest / fastest of the {rounds} rounds (host noise)", "value": spread,
                 "unit": "×", "goal": None, "ok": None})
    return rows


def _memory_rows():
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner
    from seaeye_calib.vision import horizon_io as hio
    from seaeye_calib.vision.detector_classical import ClassicalDetector

    n = int(os.environ.get("SEAEYE_BENCH_VIDEO_FRAMES", "10000"))
    if n < 3500:  # growth after frame 1000 needs samples (every 500 frames) to compare
        raise ValueError(f"SEAEYE_BENCH_VIDEO_FRAMES={n}: the memory check needs ≥ 3500 frames "
                         "(samples every 500 after the first 1000)")
    frames, sc = _frames("thesis-sd", 4, 5)
    cam = sc.camera
    # half-size camera: intrinsics scale with the image (pixel centres at integers: c' = (c + 0.5)/2 − 0.5)
    intr = np.asarray(cam.intrinsics, float).copy()
    intr[:2] /= 2
    intr[2:4] = (intr[2:4] + 0.5) / 2 - 0.5
    from seaeye_calib.geometry import Camera
    small = Camera.make(cam.lensmodel, intr, (352, 288), height_m=float(cam.height_m),
                        pitch_deg=float(np.degrees(cam.pitch_rad)), roll_deg=float(np.degrees(cam.roll_rad)),
                        yaw_deg=float(np.degrees(cam.yaw_rad)))
    frames = [cv2.resize(f, (352, 288), interpolation=cv2.INTER_AREA) for f in frames]
    with tempfile.TemporaryDirectory() as d:
        video = Path(d) / "run.avi"
        w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (352, 288))
        for i in range(n):
            w.write(frames[i % len(frames)])
        w.release()
        refs = hio.list_frames([str(video)])

        def loop(process):
            samples = []
            t0 = time.perf_counter()
            for k, fr in enumerate(hio.iter_frames(refs)):
                if fr.image is not None:
                    process(fr.image)
                if k % 500 == 0:
                    samples.append((k, _rss_mb()))
            return samples, time.perf_counter() - t0

        runner = Runner(CameraFile(small), ClassicalDetector())
        s_run, t_run = loop(lambda img: runner.process(img))
        s_dec, t_dec = loop(lambda img: None)
    def growth(samples):
        after = [m for k, m in samples if k >= 1000]
        return max(after) - after[0]

    # the slope over the later samples says whether it still grows (a leak) or has settled
    ks, ms = np.array([(k, m) for k, m in s_run if k >= 1000], float).T
    slope = float(np.polyfit(ks / 1000.0, ms, 1)[0])
    g_run = growth(s_run)
    peak = max(m for _, m in s_run)
    return [
        {"figure": f"memory growth over {n} video frames (after the first 1000; slope {slope:+.2f} MB per 1000 "
                   f"frames)", "value": g_run, "unit": "MB",
         "goal": "< 20 MB (flat)", "ok": g_run < 20.0, "peer": "decoding the video alone",
         "peer_value": growth(s_dec), "peer_unit": "MB"},
        {"figure": f"runner on a 352×288 video ({n} frames)", "value": n / t_run, "unit": "frames/s",
         "goal": None, "ok": None, "peer": "decoding the video alone", "peer_value": n / t_dec,
         "peer_unit": "frames/s"},
        {"figure": "peak resident memory of the run", "value": peak, "unit": "MB", "goal": None, "ok": None},
    ]


def run() -> list[dict]:
    with one_thread():
        return _stage_rows() + _memory_rows()


if __name__ == "__main__":
    for r in run():
        print(r)
