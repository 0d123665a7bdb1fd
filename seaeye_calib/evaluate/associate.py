"""Detections ↔ truth targets, per frame, by image position (docs/evaluate.md, *Association*).

Rule. A detection d and a truth point t of the same frame may be paired when the distance between
their waterline pixels is within the gate:

    |q_d − q_t| ≤ g,   g = max(gate_min_px, gate_box_fraction · max(box width, box height))

with the detection's box (else the truth's box, else g = gate_min_px). Among the allowed pairs the
assignment maximises the number of pairs and then minimises Σ |q_d − q_t| (Hungarian algorithm,
``scipy.optimize.linear_sum_assignment``). Two stages: first against the *visible* truth points
(``visible`` true, u and v known) — these pairs are true positives; then the detections left over
against the not-visible targets that still have a waterline pixel (occluded, …), or a box (hull-down:
the middle of the box's bottom stands for it): those pairs are ``ignored`` (neither true nor false
positive, no error statistics). Detections left after both are
unmatched (false positives when the truth is complete); visible truth points left are misses.

Frames are identified as ``match`` does: the detection's ``frame`` equals the truth frame's file, or
its normalised path ends with it, or has the same base name (when unique), or is a 0-based frame
index; without ``frame``, ``time_utc`` within 1.5 ms of the frame's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from seaeye_calib.evaluate.readers import Detection, TruthFrame, TruthPoint
from seaeye_calib.frame_names import base_name, norm, unique_by_base

MATCHED = "matched"
UNMATCHED_DETECTION = "unmatched_detection"
UNMATCHED_TRUTH = "unmatched_truth"
IGNORED = "ignored"

_BIG = 1e9


@dataclass(frozen=True, slots=True)
class Pair:
    """One association record: a detection and/or a truth point of one frame.

    ``status``: ``matched`` (true positive), ``unmatched_detection`` (false positive when the truth
    is complete), ``unmatched_truth`` (a visible target missed) or ``ignored`` (a detection on a
    target that is not visible). ``distance_px`` and ``gate_px`` are NaN without a pair.
    """

    status: str
    frame: str
    detection: Detection | None
    truth: TruthPoint | None
    distance_px: float
    gate_px: float


def gate_px(det: Detection, tp: TruthPoint, gate_min_px: float, gate_box_fraction: float) -> float:
    """The gate g of a detection–truth pair (module docstring)."""
    box = det.box if det.box is not None else tp.box
    if box is None:
        return gate_min_px
    return max(gate_min_px, gate_box_fraction * max(box[2] - box[0], box[3] - box[1]))


def _assign(dets: list[Detection], pts: list[TruthPoint], gate_min_px: float, gate_box_fraction: float):
    """(i_det, j_truth, distance, gate) of the gated minimum-cost assignment."""
    if not dets or not pts:
        return []
    qd = np.array([(d.u, d.v) for d in dets])
    qt = np.array([(t.u, t.v) for t in pts])
    dist = np.hypot(qd[:, None, 0] - qt[None, :, 0], qd[:, None, 1] - qt[None, :, 1])
    gate = np.array([[gate_px(d, t, gate_min_px, gate_box_fraction) for t in pts] for d in dets])
    ok = dist <= gate
    if not ok.any():
        return []
    # the gate admits a pair, the distance ranks them: of two detections on one target the nearer
    # is its pair (per gate, a big box's detection farther away won)
    cost = np.where(ok, dist, _BIG)
    rows, cols = linear_sum_assignment(cost)
    return [(int(i), int(j), float(dist[i, j]), float(gate[i, j])) for i, j in zip(rows, cols) if ok[i, j]]


def associate_frame(frame: str, dets: list[Detection], points: list[TruthPoint], *, gate_min_px: float = 5.0,
                    gate_box_fraction: float = 0.5) -> list[Pair]:
    """Association records of one frame (module docstring): every detection and visible truth point
    appears exactly once."""
    visible = [t for t in points if t.visible]
    hidden = [_hidden_point(t) for t in points if not t.visible]
    hidden = [t for t in hidden if t is not None]
    out = []
    first = _assign(dets, visible, gate_min_px, gate_box_fraction)
    used_d = {i for i, _, _, _ in first}
    used_t = {j for _, j, _, _ in first}
    for i, j, dist, g in first:
        out.append(Pair(MATCHED, frame, dets[i], visible[j], dist, g))
    rest = [i for i in range(len(dets)) if i not in used_d]
    second = _assign([dets[i] for i in rest], hidden, gate_min_px, gate_box_fraction)
    for k, j, dist, g in second:
        used_d.add(rest[k])
        out.append(Pair(IGNORED, frame, dets[rest[k]], hidden[j], dist, g))
    for i in range(len(dets)):
        if i not in used_d:
            out.append(Pair(UNMATCHED_DETECTION, frame, dets[i], None, math.nan, math.nan))
    for j, t in enumerate(visible):
        if j not in used_t:
            out.append(Pair(UNMATCHED_TRUTH, frame, None, t, math.nan, math.nan))
    return out


def _hidden_point(t: TruthPoint) -> TruthPoint | None:
    """A not-visible target as a point to associate with: its waterline pixel, else (hull-down: the
    Earth hides its waterline, a detector still sees its superstructure) the middle of its box's
    bottom; None with neither."""
    if math.isfinite(t.u) and math.isfinite(t.v):
        return t
    if t.box is None:
        return None
    return dataclasses.replace(t, u=0.5 * (t.box[0] + t.box[2]), v=float(t.box[3]))


class FrameIndex:
    """Finds the truth frame of a detection (module docstring)."""

    def __init__(self, frames: list[TruthFrame]):
        from seaeye_calib.nav.timeutil import parse_iso_utc
        self.frames = frames
        self.by_file = {}
        for k, fr in enumerate(frames):
            self.by_file.setdefault(fr.file, k)
            self.by_file.setdefault(norm(fr.file), k)
        self.by_base = unique_by_base(range(len(frames)), lambda k: frames[k].file)
        times = []
        for k, fr in enumerate(frames):
            try:
                times.append((parse_iso_utc(fr.time_utc), k) if fr.time_utc else None)
            except ValueError:
                times.append(None)
        self.times = sorted(t for t in times if t is not None)

    def find(self, det: Detection) -> int | None:
        fr = det.frame
        if isinstance(fr, str):
            fr = fr.strip()
            for key in (fr, norm(fr)):
                if key in self.by_file:
                    return self.by_file[key]
            n = norm(fr)
            for k, f in enumerate(self.frames):
                if n.endswith("/" + norm(f.file)):
                    return k
            b = base_name(n)
            if b in self.by_base:
                return self.by_base[b]
            if fr.isascii() and fr.isdigit():   # ("²" is a digit to str.isdigit, not to int)
                fr = int(fr)
        if isinstance(fr, int) and 0 <= fr < len(self.frames):
            return fr
        if fr is None and det.time_utc and self.times:
            from seaeye_calib.nav.timeutil import parse_iso_utc
            try:
                t = parse_iso_utc(det.time_utc)
            except ValueError:
                return None
            best = min(self.times, key=lambda x: abs(x[0] - t))
            if abs(best[0] - t) <= 0.0015:
                return best[1]
        return None
