"""Shared helpers of the simulator tests (no tests here).

Datasets are generated once per test process and cached by their arguments; the measuring
functions read the images as a user would (files on disk) and never use simulator internals.
"""

from __future__ import annotations

import atexit
import json
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

_ROOT = Path(tempfile.mkdtemp(prefix="seaeye-sim-tests-"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)


@lru_cache(maxsize=None)
def dataset(preset: str = "thesis-sd", frames: int = 3, targets: int = 8, seed: int = 0, **kw) -> Path:
    """Path of a simulated dataset (generated on first use; keyword values must be hashable)."""
    from seaeye_calib.sim import simulate_dataset
    name = f"{preset}-{frames}-{targets}-{seed}-" + "-".join(f"{k}={v}" for k, v in sorted(kw.items()))
    return simulate_dataset(_ROOT / name.replace(" ", "").replace("/", "_"), preset, frames=frames,
                            targets=targets, seed=seed, **kw)


@lru_cache(maxsize=None)
def truth(path: Path) -> dict:
    return json.loads((Path(path) / "truth.json").read_text())


def main_sd() -> Path:
    """The thesis-sd dataset most tests share (3 frames, 12 targets, preview)."""
    return dataset("thesis-sd", frames=3, targets=12, seed=7, preview=True)


def scratch(name: str) -> Path:
    """A fresh folder path under the test root (not created)."""
    p = Path(tempfile.mkdtemp(prefix=name, dir=_ROOT))
    p.rmdir()
    return p


def linear_luma(img_bgr: np.ndarray, gamma: float) -> np.ndarray:
    """Undo the camera response (display = L^(1/γ)) and average the channels."""
    x = img_bgr.astype(np.float64) / 255.0
    return (x ** gamma).mean(axis=-1)


def read_linear(ds: Path, frame: dict) -> np.ndarray:
    t = truth(ds)
    return linear_luma(cv2.imread(str(Path(ds) / frame["file"])), t["simulation"]["sensor"]["gamma"])


def step_edge(col: np.ndarray, top: tuple[float, float], bottom: tuple[float, float]) -> float:
    """Sub-pixel row of a step edge in a column profile, by the area rule.

    Rows in [top] are the upper material, rows in [bottom] the lower one (each fitted by a straight
    line in the row index, to follow gradients); between them every row's fraction c of lower
    material is (I − upper)/(lower − upper), and the edge lies at (first row − ½) + Σ (1 − c): exact for
    a box-filtered step and unchanged by any symmetric blur. NaN if the materials do not differ.
    """
    tr = np.arange(int(np.ceil(top[0])), int(np.floor(top[1])) + 1)
    br = np.arange(int(np.ceil(bottom[0])), int(np.floor(bottom[1])) + 1)
    if len(tr) < 2 or len(br) < 2 or tr[0] < 0 or br[-1] >= len(col):
        return float("nan")
    rows = np.arange(tr[-1] + 1, br[0])
    T = np.polyval(np.polyfit(tr, col[tr], 1), rows)
    B = np.polyval(np.polyfit(br, col[br], 1), rows)
    if np.min(np.abs(B - T)) < 0.02:
        return float("nan")
    c = (col[rows] - T) / (B - T)
    return float(rows[0] - 0.5 + np.sum(1.0 - c))


def coverage_edge(alpha_col: np.ndarray, v_edge: float, half: int = 4) -> float:
    """Row of the lower boundary of a region whose coverage per row is ``alpha_col`` (1 inside).

    Rows above the window are taken as fully covered: edge = (first row − ½) + Σ α over the window.
    """
    k0 = int(np.floor(v_edge)) - half
    k1 = int(np.ceil(v_edge)) + half
    return float(k0 - 0.5 + np.sum(np.clip(alpha_col[k0:k1 + 1], 0.0, 1.0)))
