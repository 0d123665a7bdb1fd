"""Simulator throughput: issue 3 asks for ``--frames 100`` thesis-sd in < 60 s on the project machine.

Rows: wall time of a 100-frame thesis-sd dataset (goal < 60 s), and seconds per frame of a 20-frame
full-HD dataset (no goal; the issue asks only that it stay reasonable). Each run includes start-up
(JAX compilation, mostly cached), the NMEA log and the truth files.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path


def _run(preset: str, frames: int) -> float:
    from seaeye_calib.sim import simulate_dataset
    root = Path(tempfile.mkdtemp(prefix="bench-sim-"))
    try:
        t = time.perf_counter()
        simulate_dataset(root / "ds", preset, frames=frames, targets=12, seed=0)
        return time.perf_counter() - t
    finally:
        shutil.rmtree(root, ignore_errors=True)


def run() -> list[dict]:
    sd = _run("thesis-sd", 100)
    hd = _run("fullhd", 20)
    return [
        {"figure": "simulate thesis-sd, 100 frames (wall)", "value": sd, "unit": "s", "goal": "< 60 s",
         "ok": sd < 60.0},
        {"figure": "simulate fullhd, per frame (20 frames, wall)", "value": hd / 20, "unit": "s", "goal": None,
         "ok": None},
    ]


if __name__ == "__main__":
    for r in run():
        print(r)
