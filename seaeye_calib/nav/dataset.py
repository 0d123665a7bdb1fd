"""The parts of a DATASET that ``match`` reads besides the logs: frames.csv and detections.jsonl.

frames.csv (INTERFACES): ``file,time_utc`` — file relative to DATASET, time ISO 8601 UTC. A frame
without a usable time cannot be matched: such rows are counted (``LineReport``), not fatal; a file
without the two columns is an ``InputFileError``.

detections.jsonl: one JSON object per detection with ``frame`` (the frames.csv ``file``, its base
name, or the 0-based row of frames.csv) and the waterline pixel ``u``, ``v`` — or, without them, a
``box`` [x0, y0, x1, y1] whose bottom-middle stands in. ``pitch_deg``/``roll_deg`` (the attitude the
runner used for the frame, from its horizon) are kept when present. ``time_utc`` alone (no
``frame``) is matched to the frame within 1 ms. Bad lines are counted per kind.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from seaeye_calib.csvio import csv_rows
from seaeye_calib.errors import InputFileError
from seaeye_calib.frame_names import base_name, unique_by_base
from seaeye_calib.nav.linereport import LineReport
from seaeye_calib.nav.timeutil import parse_iso_utc, plausible


@dataclass(slots=True)
class Frame:
    index: int      # among the frames with a usable time
    file: str
    time_s: float
    row: int = -1   # frames.csv's 0-based data row (what a numeric ``frame`` of detections.jsonl counts)


@dataclass
class Detections:
    """Per frame index: (M, 2) waterline pixels, the JSON records, and the runner's attitude."""

    px: dict = field(default_factory=dict)         # frame index -> (M, 2) float array
    records: dict = field(default_factory=dict)    # frame index -> list of dict
    attitude_deg: dict = field(default_factory=dict)  # frame index -> (pitch_deg, roll_deg)
    report: LineReport | None = None

    def of(self, k: int) -> np.ndarray:
        return self.px.get(k, np.zeros((0, 2)))


def read_frames_csv(path: str | os.PathLike) -> tuple[list[Frame], LineReport]:
    path = os.fspath(path)
    rep = LineReport(path)
    frames = []
    rep.ignore("header")
    n = 1
    for row_no, (n, row) in enumerate(csv_rows(path, ["file", "time_utc"])):
        file = (row.get("file") or "").strip()
        try:
            t = parse_iso_utc(row.get("time_utc") or "")
            if not plausible(t):
                raise ValueError
        except ValueError:
            rep.drop("malformed", n)
            continue
        if not file:
            rep.drop("malformed", n)
            continue
        frames.append(Frame(len(frames), file, t, row_no))
        rep.use()
    rep.lines = n
    return frames, rep


def read_detections_jsonl(path: str | os.PathLike, frames: list[Frame]) -> Detections:
    path = os.fspath(path)
    rep = LineReport(path)
    by_file = {fr.file: fr.index for fr in frames}
    by_row = {(fr.row if fr.row >= 0 else fr.index): fr.index for fr in frames}
    # a base name two frames share pairs neither (it kept the first: a/f1.jpg for b/f1.jpg)
    by_base = {b: fr.index for b, fr in unique_by_base(frames, lambda fr: fr.file).items()}
    times = np.array([fr.time_s for fr in frames])
    order = np.argsort(times)
    out = Detections(report=rep)
    try:
        f = open(path, "r", encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    px: dict = {}
    with f:
        n = 0
        for n, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                rep.ignore("blank")
                continue
            try:
                d = json.loads(text)
                if not isinstance(d, dict):
                    raise ValueError
            except ValueError:
                rep.drop("malformed", n)
                continue
            k = _frame_index(d, by_file, by_base, by_row, times, order)
            if k is None:
                rep.drop("bad_value", n)
                continue
            uv = _waterline(d)
            if uv is None:
                rep.drop("malformed", n)
                continue
            px.setdefault(k, []).append(uv)
            out.records.setdefault(k, []).append(d)
            p, r = d.get("pitch_deg"), d.get("roll_deg")
            if _finite(p) and _finite(r):
                out.attitude_deg.setdefault(k, (float(p), float(r)))
            rep.use()
        rep.lines = n
    out.px = {k: np.asarray(v, float).reshape(-1, 2) for k, v in px.items()}
    return out


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _frame_index(d, by_file, by_base, by_row, times, order):
    fr = d.get("frame")
    if isinstance(fr, str):
        if fr in by_file:
            return by_file[fr]
        if base_name(fr) in by_base:
            return by_base[base_name(fr)]
        if fr.isascii() and fr.isdigit():   # ("²" is a digit to str.isdigit, not to int)
            fr = int(fr)
    if isinstance(fr, int) and not isinstance(fr, bool) and fr in by_row:
        return by_row[fr]   # frames.csv's row (a row without a usable time is no frame)
    t = d.get("time_utc")
    if isinstance(t, str) and len(times):
        try:
            ts = parse_iso_utc(t)
        except ValueError:
            return None
        i = int(np.searchsorted(times[order], ts))
        for j in (i - 1, i):
            if 0 <= j < len(order) and abs(times[order[j]] - ts) <= 0.0015:
                return int(order[j])
    return None


def _waterline(d):
    u, v = d.get("u"), d.get("v")
    if _finite(u) and _finite(v):
        return float(u), float(v)
    box = d.get("box")
    if isinstance(box, list) and len(box) == 4 and all(_finite(x) for x in box):
        return 0.5 * (box[0] + box[2]), float(box[3])
    return None
