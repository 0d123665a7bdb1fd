"""Range and bearing errors of detections against truth, by range band (docs/evaluate.md).

Per matched pair (a detection on a visible truth target, associate.py):

    relative range error   e = (s_est − s_true) / s_true
    bearing error          β = wrap(b_est − b_true) into (−180°, 180°]

Bands are by TRUE range, half-open [min, max): 0–1, 1–2, 2–3, 3–5, 5–10, 10+ km (a target at
exactly 1000 m is in 1–2 km). In each band: count, median / mean / p90 of |e| (p90 with numpy's
default linear interpolation, ``np.percentile(x, 90)``: Hyndman & Fan type 7), the signed median
and mean (bias), bearing MAE, detections with no range (NaN: waterline at or above the horizon;
they have no e but do count as found), recall, and the ±Δv px floor of the camera at the band's
median true range (floor.py).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from seaeye_calib.atomic import atomic_open
from seaeye_calib.evaluate.associate import (IGNORED, MATCHED, UNMATCHED_DETECTION, UNMATCHED_TRUTH, FrameIndex, Pair,
                                             associate_frame)
from seaeye_calib.evaluate.readers import Detections, detection_list, truth_set
from seaeye_calib.nav.geodesy import wrap180

FORMAT = "seaeye-metrics/1"

#: The evaluation bands by true range, metres, each [min, max).
BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 1000.0), (1000.0, 2000.0), (2000.0, 3000.0), (3000.0, 5000.0),
                                           (5000.0, 10000.0), (10000.0, math.inf))

PERCENTILE_METHOD = "numpy.percentile default 'linear' (Hyndman & Fan type 7)"


wrap_deg = wrap180   # (the name evaluate's API has used)


def band_index(range_m: float, bands=BANDS_M) -> int | None:
    """Index of the band [min, max) holding ``range_m``; None when outside every band or not finite."""
    if not math.isfinite(range_m):
        return None
    for i, (lo, hi) in enumerate(bands):
        if lo <= range_m < hi:
            return i
    return None


@dataclass
class Floor:
    """The ±dv_px floor (floor.py) at one range and bearing: near ≤ 0, far ≥ 0 (inf: past the horizon)."""

    dv_px: float
    range_m: float
    rel_bearing_deg: float
    near_rel_error: float
    far_rel_error: float

    @property
    def abs_rel_error(self) -> float:
        return max(abs(self.near_rel_error), self.far_rel_error)

    def to_dict(self) -> dict:
        far_inf = math.isinf(self.far_rel_error)
        return {"dv_px": self.dv_px, "range_m": self.range_m, "rel_bearing_deg": self.rel_bearing_deg,
                "near_rel_error": self.near_rel_error, "far_rel_error": None if far_inf else self.far_rel_error,
                "abs_rel_error": None if far_inf else self.abs_rel_error, "far_beyond_horizon": far_inf}


@dataclass
class BandStats:
    """Statistics of one range band (or of all ranges: ``Metrics.overall``). None = no data."""

    range_min_m: float
    range_max_m: float                       # inf for the last band (null in metrics.json)
    count: int = 0                           # pairs with a range error (finite range estimate)
    median_abs_rel_error: float | None = None
    mean_abs_rel_error: float | None = None
    p90_abs_rel_error: float | None = None
    median_rel_error: float | None = None    # signed: bias
    mean_rel_error: float | None = None
    max_abs_rel_error: float | None = None
    bearing_mae_deg: float | None = None
    bearing_median_error_deg: float | None = None
    bearing_count: int = 0
    matched: int = 0                         # true positives (with or without a range estimate)
    no_range: int = 0                        # matched detections whose range is NaN (above the horizon)
    truth_visible: int = 0
    missed: int = 0
    recall: float | None = None
    median_true_range_m: float | None = None
    # is the stated σ right: median |range error| / range_sigma_m (0.674 for an honest Gaussian σ)
    # and the share within 1 σ (0.683), over the pairs with a σ
    sigma_count: int = 0
    median_abs_z: float | None = None
    within_1_sigma: float | None = None
    bearing_median_abs_z: float | None = None  # median |bearing error| / bearing_sigma_deg, the same test
    floors: list[Floor] = field(default_factory=list)

    def floor(self, dv_px: float) -> Floor | None:
        for f in self.floors:
            if abs(f.dv_px - dv_px) < 1e-12:
                return f
        return None

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "floors"}
        d["floors"] = [f.to_dict() for f in self.floors]
        return d


@dataclass
class Metrics:
    """What ``evaluate`` found. ``to_dict()`` is metrics.json (JSON-safe: no NaN, inf → null)."""

    bands: list[BandStats]
    overall: BandStats
    bearing_mae_deg: float | None
    bearing_median_error_deg: float | None
    recall: float | None
    precision: float | None
    counts: dict
    truth_kind: str
    truth_complete: bool
    pairs: list[Pair]
    floor_px: tuple[float, ...] = ()
    floor_bearing_deg: float | None = None
    association: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    label: str | None = None
    notes: list[str] = field(default_factory=list)

    def matched(self) -> list[Pair]:
        return [p for p in self.pairs if p.status == MATCHED]

    def to_dict(self) -> dict:
        d = {"format": FORMAT, "label": self.label, "inputs": self.inputs, "truth_kind": self.truth_kind,
             "truth_complete": self.truth_complete,
             "bands": [b.to_dict() for b in self.bands], "overall": self.overall.to_dict(),
             "bearing_mae_deg": self.bearing_mae_deg, "bearing_median_error_deg": self.bearing_median_error_deg,
             "recall": self.recall, "precision": self.precision, "counts": self.counts,
             "association": self.association,
             "definitions": {
                 "rel_error": "(range_est_m - range_true_m) / range_true_m; bands by true range, [min, max)",
                 "bearing_error_deg": "rel_bearing_est - rel_bearing_true wrapped to (-180, 180]",
                 "percentiles": PERCENTILE_METHOD,
                 "median_abs_z": "median of |range_est_m - range_true_m| / range_sigma_m over the pairs with a "
                                 "σ (sigma_count); 0.674 when σ is an honest Gaussian 1-σ, within_1_sigma then 0.683",
                 "bearing_median_abs_z": "median of |bearing error| / bearing_sigma_deg over the pairs with a σ; "
                                         "0.674 when honest",
                 "recall": "matched / visible truth targets (null when the truth is not complete)",
                 "precision": "matched / (matched + unmatched detections), detections on not-visible targets "
                              "excluded (null when the truth is not complete)",
                 "floors": "relative range change for the waterline moved dv_px rows down (near) / up (far) at "
                           "the band's median true range and the median true bearing, ship level; "
                           "abs_rel_error = max(|near|, far), null when far reaches beyond the horizon",
             },
             "floor_px": list(self.floor_px), "floor_bearing_deg": self.floor_bearing_deg,
             "notes": self.notes}
        return json_safe(d)


def json_safe(x: Any) -> Any:
    """Plain JSON values: numpy scalars → Python, NaN / ±inf → None, tuples → lists."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def _fill_range_stats(b: BandStats, e: np.ndarray, be: np.ndarray, z: np.ndarray, bz: np.ndarray) -> None:
    z = np.abs(z[np.isfinite(z)])
    b.sigma_count = int(z.size)
    if z.size:
        b.median_abs_z = float(np.median(z))
        b.within_1_sigma = float(np.mean(z <= 1.0))
    bz = np.abs(bz[np.isfinite(bz)])
    if bz.size:
        b.bearing_median_abs_z = float(np.median(bz))
    e = e[np.isfinite(e)]
    be = be[np.isfinite(be)]
    b.count = int(e.size)
    if e.size:
        a = np.abs(e)
        b.median_abs_rel_error = float(np.median(a))
        b.mean_abs_rel_error = float(np.mean(a))
        b.p90_abs_rel_error = float(np.percentile(a, 90))
        b.max_abs_rel_error = float(np.max(a))
        b.median_rel_error = float(np.median(e))
        b.mean_rel_error = float(np.mean(e))
    b.bearing_count = int(be.size)
    if be.size:
        b.bearing_mae_deg = float(np.mean(np.abs(be)))
        b.bearing_median_error_deg = float(np.median(be))


def _median_true_ranges(stats, pairs, bands) -> None:
    """Each band's ``median_true_range_m``: of its matched targets, else of its missed ones (with a
    camera or without: a band of misses only had none without one), else None."""
    for i, st in enumerate(stats):
        s_in = [p.truth.range_m for p in pairs if p.status == MATCHED and band_index(p.truth.range_m, bands) == i]
        if not s_in:
            s_in = [p.truth.range_m for p in pairs if p.status == UNMATCHED_TRUTH
                    and band_index(p.truth.range_m, bands) == i]
        st.median_true_range_m = float(np.median(s_in)) if s_in else None


def evaluate(detections: Sequence[dict] | Detections, truth: dict | Sequence[dict], *, camera=None,
             floor_px: Sequence[float] = (0.3, 1.0), gate_min_px: float = 5.0, gate_box_fraction: float = 0.5,
             only_detected_frames: bool = False, bands=BANDS_M, label: str | None = None) -> Metrics:
    """Errors of ``detections`` against ``truth`` by range band, bearing error, recall and precision.

    SYNOPSIS
        m = evaluate(read_detections("det.jsonl"), read_truth("sd/truth.json"))
        m.bands[0].median_abs_rel_error, m.bearing_mae_deg, m.recall
        m = evaluate(dets, read_matches("matches.csv"), camera=cf.camera)   # real data: no recall

    ARGUMENTS
        detections: detections.jsonl objects (a list of dicts, or ``read_detections``'s result)
        truth: a truth.json object (every target listed: recall and precision are computed), or the
            rows of matches.csv (``read_matches``: the truth points are the AIS-matched ones only, so
            recall and precision are None)
        camera: ``geometry.Camera`` for the pixel floors; default: truth.json's ``camera``; None with
            matches (no floors). ``floor_px``: the Δv of the floors (empty: none)
        gate_min_px, gate_box_fraction: the association gate (associate.py)
        only_detected_frames: count misses only in frames that have at least one detection (when the
            detector was run on a subset of the frames); default: every truth frame
        bands: [min, max) metres, by true range

    RETURNED VALUE
        ``Metrics``; ``Metrics.to_dict()`` is metrics.json.
    """
    from seaeye_calib.evaluate.floor import as_camera
    ts = truth_set(truth)
    dets = detection_list(detections)
    camera = as_camera(camera)
    if camera is None and ts.camera is not None and len(floor_px):
        from seaeye_calib.camera_file import camera_from_dict
        camera = camera_from_dict(ts.camera, source=f"{ts.source}: camera").camera
    index = FrameIndex(ts.frames)
    per_frame: dict[int, list] = {}
    unknown = []
    for d in dets:
        k = index.find(d)
        if k is None:
            unknown.append(d)
        else:
            per_frame.setdefault(k, []).append(d)
    notes = []
    if unknown:
        ex = unknown[0].frame if unknown[0].frame is not None else unknown[0].time_utc
        notes.append(f"{len(unknown)} detection(s) name no frame of the truth (e.g. {ex!r}, line {unknown[0].line}): "
                     f"left out")
    pairs: list[Pair] = []
    frames_used = 0
    for k, fr in enumerate(ts.frames):
        fd = per_frame.get(k, [])
        if only_detected_frames and not fd:
            continue
        frames_used += 1
        pairs += associate_frame(fr.file, fd, fr.points, gate_min_px=gate_min_px, gate_box_fraction=gate_box_fraction)

    nb = len(bands)
    e_band = [[] for _ in range(nb)]
    be_band = [[] for _ in range(nb)]
    z_band = [[] for _ in range(nb)]
    bz_band = [[] for _ in range(nb)]
    stats = [BandStats(lo, hi) for lo, hi in bands]
    all_e, all_be, all_z, all_bz, all_s, all_b = [], [], [], [], [], []
    for p in pairs:
        if p.status not in (MATCHED, UNMATCHED_TRUTH):
            continue
        i = band_index(p.truth.range_m, bands)
        if i is None:
            continue
        st = stats[i]
        st.truth_visible += 1
        if p.status == UNMATCHED_TRUTH:
            st.missed += 1
            continue
        st.matched += 1
        s_est, s_true = p.detection.range_m, p.truth.range_m
        e = (s_est - s_true) / s_true if math.isfinite(s_est) else math.nan
        if not math.isfinite(s_est):
            st.no_range += 1
        be = float(wrap_deg(p.detection.rel_bearing_deg - p.truth.rel_bearing_deg))
        sig = p.detection.range_sigma_m
        z = (s_est - s_true) / sig if math.isfinite(s_est) and sig > 0 else math.nan
        bsig = p.detection.bearing_sigma_deg
        bz = be / bsig if bsig > 0 else math.nan
        e_band[i].append(e)
        be_band[i].append(be)
        z_band[i].append(z)
        bz_band[i].append(bz)
        all_e.append(e)
        all_be.append(be)
        all_z.append(z)
        all_bz.append(bz)
        all_s.append(s_true)
        all_b.append(p.truth.rel_bearing_deg)
    for i, st in enumerate(stats):
        _fill_range_stats(st, *(np.asarray(a[i], float) for a in (e_band, be_band, z_band, bz_band)))
        if ts.complete and st.truth_visible:
            st.recall = st.matched / st.truth_visible
    overall = BandStats(bands[0][0], bands[-1][1])
    _fill_range_stats(overall, *(np.asarray(a, float) for a in (all_e, all_be, all_z, all_bz)))
    for st in stats:
        overall.matched += st.matched
        overall.no_range += st.no_range
        overall.truth_visible += st.truth_visible
        overall.missed += st.missed
    if ts.complete and overall.truth_visible:
        overall.recall = overall.matched / overall.truth_visible

    # the pixel floors at each band's median true range (matched targets, else every visible one)
    floor_bearing = None
    if camera is not None and len(floor_px):
        visible_b = [p.truth.rel_bearing_deg for p in pairs if p.status in (MATCHED, UNMATCHED_TRUTH)]
        bsrc = [b for b in (all_b or visible_b) if math.isfinite(b)]
        floor_bearing = float(np.median(bsrc)) if bsrc else float(np.rad2deg(camera.yaw_rad))
        _median_true_ranges(stats, pairs, bands)
        todo = [(i, st.median_true_range_m) for i, st in enumerate(stats) if st.median_true_range_m is not None]
        if todo:
            from seaeye_calib.evaluate.floor import floor_relative_error
            s_arr = np.array([s for _, s in todo])[:, None]
            dv_arr = np.asarray(floor_px, float)[None, :]
            near, far = floor_relative_error(camera, s_arr, floor_bearing, dv_arr, sides=True)
            for r, (i, s) in enumerate(todo):
                stats[i].floors = [Floor(float(dv), float(s), floor_bearing, float(near[r, c]), float(far[r, c]))
                                   for c, dv in enumerate(floor_px)]
    else:
        _median_true_ranges(stats, pairs, bands)

    n_match = sum(p.status == MATCHED for p in pairs)
    n_fp = sum(p.status == UNMATCHED_DETECTION for p in pairs)
    n_miss = sum(p.status == UNMATCHED_TRUTH for p in pairs)
    n_ign = sum(p.status == IGNORED for p in pairs)
    n_vis = n_match + n_miss
    recall = n_match / n_vis if ts.complete and n_vis else None
    precision = n_match / (n_match + n_fp) if ts.complete and (n_match + n_fp) else None
    if not ts.complete:
        notes.append("truth from matches.csv lists only the AIS-matched vessels: recall and precision are not "
                     "meaningful and are null; unmatched detections are not counted as false positives")
    out_of_bands = sum(1 for p in pairs if p.status in (MATCHED, UNMATCHED_TRUTH)
                       and band_index(p.truth.range_m, bands) is None)
    if out_of_bands:
        notes.append(f"{out_of_bands} truth point(s) with a range outside every band: not in the band statistics")
    bad = detections.bad_lines if isinstance(detections, Detections) else []
    counts = {
        "frames": len(ts.frames), "frames_evaluated": frames_used, "frames_with_detections": len(per_frame),
        "detections": len(dets), "detections_unknown_frame": len(unknown),
        "detections_without_range": sum(1 for d in dets if not math.isfinite(d.range_m)),
        "bad_detection_lines": len(bad),
        "matched": n_match, "true_positives": n_match if ts.complete else None,
        "unmatched_detections": n_fp, "false_positives": n_fp if ts.complete else None,
        "missed": n_miss if ts.complete else None, "unmatched_truth": n_miss,
        "ignored_not_visible": n_ign, "truth_visible": n_vis,
        "matched_without_range": overall.no_range,
    }
    inputs = {"detections": detections.path if isinstance(detections, Detections) else None, "truth": ts.source
              if ts.kind == "truth.json" else None, "matches": ts.source if ts.kind == "matches.csv" else None}
    association = {"rule": "gated Hungarian on waterline-pixel distance, visible targets first (docs/evaluate.md)",
                   "gate_min_px": gate_min_px, "gate_box_fraction": gate_box_fraction,
                   "only_detected_frames": only_detected_frames}
    return Metrics(bands=stats, overall=overall, bearing_mae_deg=overall.bearing_mae_deg,
                   bearing_median_error_deg=overall.bearing_median_error_deg, recall=recall, precision=precision,
                   counts=counts, truth_kind=ts.kind, truth_complete=ts.complete, pairs=pairs,
                   floor_px=tuple(float(x) for x in floor_px) if camera is not None else (),
                   floor_bearing_deg=floor_bearing, association=association, inputs=inputs, label=label, notes=notes)


def metrics_json(metrics: Metrics) -> str:
    """metrics.json text (strict JSON: ``allow_nan=False``)."""
    return json.dumps(metrics.to_dict(), indent=2, allow_nan=False) + "\n"


def write_metrics(out_dir: str | os.PathLike, metrics: Metrics) -> Path:
    """Write ``out_dir/metrics.json`` atomically; returns its path."""
    path = Path(out_dir) / "metrics.json"
    text = metrics_json(metrics)
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


ASSOCIATION_COLUMNS = ["frame", "status", "detection_line", "truth_key", "visible", "det_u", "det_v", "truth_u",
                       "truth_v", "distance_px", "gate_px", "range_true_m", "range_est_m", "rel_error",
                       "bearing_true_deg", "bearing_est_deg", "bearing_error_deg", "score"]


def write_associations(out_dir: str | os.PathLike, metrics: Metrics) -> Path:
    """Write ``out_dir/associations.csv``: one row per association record (empty cells = none)."""
    import csv

    def f(x, nd):
        return "" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"

    path = Path(out_dir) / "associations.csv"
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(ASSOCIATION_COLUMNS)
        for p in metrics.pairs:
            d, t = p.detection, p.truth
            e = be = None
            if d is not None and t is not None:
                e = (d.range_m - t.range_m) / t.range_m
                be = float(wrap_deg(d.rel_bearing_deg - t.rel_bearing_deg))
            w.writerow([p.frame, p.status, "" if d is None else d.line, "" if t is None else t.key,
                        "" if t is None else int(t.visible),
                        f(d.u if d else None, 3), f(d.v if d else None, 3), f(t.u if t else None, 3),
                        f(t.v if t else None, 3), f(p.distance_px, 3), f(p.gate_px, 3),
                        f(t.range_m if t else None, 3), f(d.range_m if d else None, 3), f(e, 6),
                        f(t.rel_bearing_deg if t else None, 6), f(d.rel_bearing_deg if d else None, 6), f(be, 6),
                        f(d.score if d and d.score is not None else None, 4)])
    return path
