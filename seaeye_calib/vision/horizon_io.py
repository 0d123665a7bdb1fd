"""Frames in, horizon.csv / summary / overlays out (the file side of ``seaeye horizon``).

INPUT forms (INTERFACES.md): image files, a folder of images, a video file, or a DATASET folder
(``frames.csv`` with columns ``file,time_utc``, files relative to DATASET). Each frame gets a name:
the ``file`` of frames.csv for a DATASET, the path relative to the folder for a folder of images
(the folder as given joined to it when there are several INPUTs, so that two folders' frames keep
apart), the path as given for an image file, and ``VIDEO#index`` for a video's frames. Each frame
also names its ``clip``, the sequence it belongs to: its DATASET, folder or video, or for an image
file its parent folder (``frames/*.png`` given one by one is one sequence).

A frame that cannot be read is not an error of the run: ``iter_frames`` yields it with
``image = None`` and the problem, and the run goes on.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from seaeye_calib.atomic import atomic_open
from seaeye_calib.csvio import csv_rows
from seaeye_calib.errors import InputFileError

IMAGE_EXTS = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp"}
VIDEO_EXTS = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm"}
CSV_COLUMNS = ["frame", "u", "v", "weight", "sigma_px", "confidence"]


@dataclass
class FrameRef:
    name: str  # the frame column of horizon.csv
    path: Path | None  # image file (None for a video frame)
    video: Path | None = None
    index: int | None = None
    time_utc: str | None = None  # ISO 8601 from frames.csv, when the input is a DATASET
    clip: str = ""  # the sequence the frame belongs to (its DATASET, folder, video or image's folder)


@dataclass
class Frame:
    ref: FrameRef
    image: np.ndarray | None
    problem: str = ""


def _dataset_frames(root: Path, clip: str) -> list[FrameRef]:
    path = root / "frames.csv"
    refs = []
    for i, row in csv_rows(path, ["file"]):
        name = (row.get("file") or "").strip()
        if not name:
            raise InputFileError(path, "empty 'file' value", line=i, key="file")
        refs.append(FrameRef(name, root / name, time_utc=(row.get("time_utc") or "").strip() or None, clip=clip))
    return refs


def list_frames(inputs: list[str | os.PathLike]) -> list[FrameRef]:
    """Frame references for the command line's INPUT arguments, in order."""
    refs: list[FrameRef] = []
    for k, arg in enumerate(inputs):
        p = Path(arg)
        clip = f"{k}:{arg}"   # (the same folder given twice is two sequences)
        if p.is_dir():
            if (p / "frames.csv").is_file():
                refs += _dataset_frames(p, clip)
            else:
                files = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in IMAGE_EXTS)
                if not files:
                    raise InputFileError(p, "folder has no images (and no frames.csv)")
                top = Path(arg) if len(inputs) > 1 else Path()
                refs += [FrameRef((top / q.relative_to(p)).as_posix(), q, clip=clip) for q in files]
        elif p.is_file() and p.suffix.lower() in VIDEO_EXTS:
            cap = cv2.VideoCapture(str(p))
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
            cap.release()
            if n <= 0:
                raise InputFileError(p, "cannot read the video (no frames)")
            refs += [FrameRef(f"{arg}#{i}", None, p, i, clip=clip) for i in range(n)]
        elif p.is_file():
            refs.append(FrameRef(str(arg), p, clip=str(p.resolve().parent)))
        else:
            raise InputFileError(p, "no such file or folder")
    return refs


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """A frame as a new 8-bit BGR picture to draw on: grey made BGR, other depths (uint16, float)
    stretched to 0–255 over their own range (a 16-bit infrared frame uses a sliver of its scale)."""
    img = image
    if img.dtype != np.uint8:
        img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()


def read_image(path: Path) -> tuple[np.ndarray | None, str]:
    """(image, "") or (None, problem). Grey or BGR uint8/uint16; alpha is dropped."""
    try:
        data = np.fromfile(path, np.uint8)
    except OSError as e:
        return None, f"cannot read: {e.strerror or e}"
    if data.size == 0:
        return None, "empty file"
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        return None, "not a readable image (corrupt or unknown format)"
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3 and img.shape[2] == 3 and np.array_equal(img[..., 0], img[..., 1]) \
            and np.array_equal(img[..., 1], img[..., 2]):
        img = img[..., 0]
    if img.dtype not in (np.uint8, np.uint16):
        img = img.astype(np.float32)
    return img, ""


def iter_frames(refs: list[FrameRef]) -> Iterator[Frame]:
    """Read the frames one by one (videos sequentially)."""
    cap, cap_path, pos = None, None, -1
    try:
        for ref in refs:
            if ref.video is None:
                img, problem = read_image(ref.path)
                yield Frame(ref, img, problem)
                continue
            if cap_path != ref.video:
                if cap is not None:
                    cap.release()
                cap, cap_path, pos = cv2.VideoCapture(str(ref.video)), ref.video, -1
            if ref.index != pos + 1:
                cap.set(cv2.CAP_PROP_POS_FRAMES, ref.index)
            ok, img = cap.read()
            pos = ref.index
            yield Frame(ref, img if ok else None, "" if ok else "cannot decode this video frame")
    finally:
        if cap is not None:
            cap.release()


def write_csv(path, rows: list[tuple]) -> None:
    """horizon.csv: ``frame,u,v,weight,sigma_px,confidence``, atomically."""
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for frame, u, v, wt, sg, conf in rows:
            w.writerow([frame, f"{u:.3f}", f"{v:.4f}", f"{wt:.4f}", f"{sg:.4f}", f"{conf:.3f}"])


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def write_summary(path, summary: dict) -> None:
    with atomic_open(path, "w") as f:
        json.dump(_jsonable(summary), f, indent=1)
        f.write("\n")


def draw_overlay(image: np.ndarray, result) -> np.ndarray:
    """BGR uint8 picture of the frame with the detected points (green), the fitted curve (red) and
    a one-line verdict, for a person to check."""
    img = to_bgr8(image)
    h, w = img.shape[:2]
    sc = 16  # fixed-point shift for sub-pixel drawing
    if result.curve is not None and result.found:
        u = np.arange(0, w, max(1, w // 200), dtype=float)
        v = result.curve(u)
        pts = np.round(np.stack([u, v], -1) * (1 << 4)).astype(np.int32)
        cv2.polylines(img, [pts], False, (0, 0, 255), 1, cv2.LINE_AA, shift=4)
        for (pu, pv) in result.points:
            cv2.circle(img, (int(round(pu * sc)), int(round(pv * sc))), 3 * sc, (0, 255, 0), 1, cv2.LINE_AA, shift=4)
        text = f"horizon: confidence {result.confidence:.2f}, {len(result.points)} points"
        colour = (0, 255, 0)
    else:
        text = f"no horizon: {result.reason}"
        colour = (0, 165, 255)
    fs = max(0.4, w / 1600)
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)
    cv2.rectangle(img, (0, 0), (min(w - 1, tw + 12), th + base + 10), (0, 0, 0), -1)
    cv2.putText(img, text, (6, th + 5), cv2.FONT_HERSHEY_SIMPLEX, fs, colour, 1, cv2.LINE_AA)
    return img


def overlay_name(frame_name: str) -> str:
    """A flat, safe PNG file name for a frame name (no "~" in it: ``OverlayNames`` adds one)."""
    stem, ext = os.path.splitext(frame_name)
    if ext.lower() in IMAGE_EXTS:
        frame_name = stem
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in frame_name.replace("/", "__"))
    return f"{safe}.png"


class OverlayNames:
    """``overlay_name`` made unique over one run, in frame order: a frame whose flat name an earlier
    frame took (a.jpg and a.png, x/y.png and x__y.png) gets "~2", "~3", … (it overwrote the other)."""

    def __init__(self):
        self._count: dict[str, int] = {}

    def __call__(self, frame_name: str) -> str:
        base = overlay_name(frame_name)
        n = self._count[base] = self._count.get(base, 0) + 1
        return base if n == 1 else f"{base[:-4]}~{n}.png"
