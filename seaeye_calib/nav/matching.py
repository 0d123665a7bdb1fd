"""The match job: navigation logs + frames + detections + a camera guess → matched image points.

SYNOPSIS

    result = match(camera, log, frames, detections)
    result.rows[0]        # MatchRow(frame='frames/000.png', mmsi=…, u=…, v=…, range_m=…, …)
    result.summary.lines()

Per frame (time from frames.csv): the own ship's position and heading are interpolated
(``ownship.py``); every AIS track is interpolated (or briefly extrapolated / held) to the frame time
and its hull reference point put at range, azimuth and relative bearing from the own ship
(``targets.py``, GeographicLib); targets that could be seen (``visibility.py``: horizon distance plus
the target's, field of view with a margin) whose waterline may be in the image are the frame's
candidates; they are associated with the frame's detections (``associate.py``), the frame's attitude
being estimated on the way. A matched row carries the *detected* waterline pixel and the *AIS*
range and bearing, as calibrate wants them, plus the prediction and the diagnostics.

Frames without an own-ship position or heading are skipped and counted by reason.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from seaeye_calib.nav.associate import AssociationOptions, FrameInput, associate
from seaeye_calib.nav.dataset import Detections, Frame
from seaeye_calib.nav.ownship import OwnShipOptions, OwnShipTrack
from seaeye_calib.nav.records import NavLog
from seaeye_calib.nav.sigma import HEADING_SIGMA_DEG
from seaeye_calib.nav.targets import Target, TargetOptions, latest_statics, own_state_at, targets_at
from seaeye_calib.nav.tracks import TrackOptions, TrackStats, build_tracks
from seaeye_calib.nav.visibility import VisibilityOptions, in_image, visibility


@dataclass(frozen=True)
class MatchOptions:
    targets: TargetOptions = field(default_factory=TargetOptions)
    tracks: TrackOptions = field(default_factory=TrackOptions)
    own: OwnShipOptions = field(default_factory=OwnShipOptions)
    visibility: VisibilityOptions = field(default_factory=VisibilityOptions)
    association: AssociationOptions = field(default_factory=AssociationOptions)
    candidate_margin_frac: float = 0.2   # nominal prediction this far outside the image still a candidate


@dataclass(slots=True)
class MatchRow:
    frame: str
    time_s: float
    mmsi: int
    u: float                 # detected waterline pixel
    v: float
    range_m: float           # AIS, at the frame time
    rel_bearing_deg: float
    range_sigma_m: float
    bearing_sigma_deg: float
    mode: str                # report / interpolated / held / extrapolated
    report_age_s: float
    pred_u: float            # predicted waterline pixel at the frame's estimated attitude
    pred_v: float
    d2: float                # Mahalanobis distance² of the match
    pitch_deg: float         # the frame's estimated ship attitude and own-heading correction
    roll_deg: float
    heading_offset_deg: float
    target_lat_deg: float
    target_lon_deg: float
    own_lat_deg: float
    own_lon_deg: float
    own_heading_deg: float
    heading_source: str
    hull_shifted: bool
    length_m: float
    waterline: str = ""      # the detection's waterline method ("edge", "box-offset", "box-bottom"; "" not given)

    @property
    def extrapolated(self) -> bool:
        return self.mode == "extrapolated"


@dataclass(slots=True)
class CandidateRow:
    frame: str
    time_s: float
    target: Target
    pred_u: float
    pred_v: float
    could_see: bool
    waterline_in_image: bool
    matched: bool


@dataclass
class MatchSummary:
    frames: int = 0
    frames_used: int = 0
    frames_skipped: Counter = field(default_factory=Counter)
    frames_without_detections: int = 0
    targets: int = 0              # AIS targets with a position at frame times, all frames
    could_see: int = 0
    hull_down: int = 0            # could be seen, waterline beyond the horizon
    candidates: int = 0           # waterline expected in the image
    matched: int = 0
    matched_extrapolated: int = 0
    ambiguous: int = 0
    unmatched_candidates: int = 0
    detections: int = 0
    unmatched_detections: int = 0
    unmatched_by_mmsi: Counter = field(default_factory=Counter)
    track_stats: TrackStats | None = None
    own_fixes: int = 0
    own_headings: int = 0
    line_reports: list = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"frames: {self.frames} ({self.frames_used} matched against, "
               f"{self.frames_without_detections} without detections)"]
        for why, n in self.frames_skipped.most_common():
            out.append(f"  skipped {n}: {why}")
        out.append(f"own ship: {self.own_fixes} fixes, {self.own_headings} headings")
        if self.track_stats is not None:
            ts = self.track_stats
            out.append(f"AIS: {ts.reports} position reports, {ts.tracks} tracks ({ts.untimed} untimed, "
                       f"{ts.duplicates} duplicates, {ts.conflicts} conflicts, {ts.outliers} outliers set aside)")
        out.append(f"targets at frame times: {self.targets}; could be seen {self.could_see} (hull-down "
                   f"{self.hull_down}); waterline in image {self.candidates}")
        out.append(f"matched {self.matched} ({self.matched_extrapolated} extrapolated), ambiguous {self.ambiguous}, "
                   f"unmatched candidates {self.unmatched_candidates}")
        out.append(f"detections {self.detections}, unmatched {self.unmatched_detections} (vessels without AIS, "
                   "false detections, or AIS targets not predicted)")
        if self.unmatched_by_mmsi:
            top = ", ".join(f"{m} ×{n}" for m, n in self.unmatched_by_mmsi.most_common(8))
            out.append(f"  most often unmatched AIS targets: {top}")
        return out


@dataclass
class MatchResult:
    rows: list[MatchRow]
    candidates: list[CandidateRow]
    summary: MatchSummary


def match(camera, log: NavLog, frames: list[Frame], detections: Detections,
          options: MatchOptions | None = None) -> MatchResult:
    """Run the match job (see the module docstring)."""
    options = options or MatchOptions()
    summary = MatchSummary(frames=len(frames), line_reports=list(log.reports))
    own = OwnShipTrack.from_log(log, options.own)
    summary.own_fixes, summary.own_headings = len(own), len(own.hdg_t)
    tracks, summary.track_stats = build_tracks(log.positions, options.tracks)
    statics = latest_statics(log.statics)

    # targets per frame
    per_frame: list[tuple[Frame, object, list[Target]]] = []
    for fr in frames:
        st = own_state_at(own, fr.time_s)
        if isinstance(st, str):
            summary.frames_skipped[st] += 1
            continue
        per_frame.append((fr, st, targets_at(st, tracks, statics, options.targets)))

    # visibility at the nominal attitude (one batched projection for all frames)
    flat = [tg for _, _, tgs in per_frame for tg in tgs]
    summary.targets = len(flat)
    if flat:
        vis = visibility(camera, np.array([t.range_m for t in flat]), np.array([t.rel_bearing_deg for t in flat]),
                         options=options.visibility)
        w, h = camera.imagersize
        wide = in_image(camera, vis.q_px, options.candidate_margin_frac * max(w, h))
        cand_mask = vis.could_see & np.isfinite(vis.q_px[:, 0]) & wide
    else:
        vis = None
        cand_mask = np.zeros(0, bool)

    inputs, cand_lists = [], []
    k = 0
    for fr, st, tgs in per_frame:
        n = len(tgs)
        sel = np.flatnonzero(cand_mask[k:k + n])
        if vis is not None:
            summary.could_see += int(vis.could_see[k:k + n].sum())
            summary.hull_down += int((vis.could_see[k:k + n] & ~np.isfinite(vis.q_px[k:k + n, 0])).sum())
        cands = [tgs[i] for i in sel]
        k += n
        det = detections.of(fr.index)
        att = detections.attitude_deg.get(fr.index)
        # the own heading's error is common to the frame's candidates: with the attitude estimated it is
        # the frame's heading correction, so only the per-target part of the bearing σ stays
        h_sig = HEADING_SIGMA_DEG.get(st.heading_source, 0.0) if options.association.estimate_attitude else 0.0
        b_sig = np.sqrt(np.maximum(np.array([c.bearing_sigma_deg for c in cands]) ** 2 - h_sig ** 2, 0.0))
        inputs.append(FrameInput(np.array([c.range_m for c in cands]), np.array([c.rel_bearing_deg for c in cands]),
                                 np.array([c.range_sigma_m for c in cands]), b_sig, det,
                                 None if att is None else (math.radians(att[0]), math.radians(att[1]))))
        cand_lists.append(cands)
        summary.detections += len(det)
        if len(det) == 0:
            summary.frames_without_detections += 1

    results = associate(camera, inputs, options.association) if inputs else []
    rows, cand_rows = [], []
    for (fr, st, _), cands, inp, res in zip(per_frame, cand_lists, inputs, results):
        summary.frames_used += 1
        matched = {i: (j, d2) for i, j, d2 in res.pairs}
        summary.ambiguous += len(res.ambiguous)
        q = res.pred_px if res.pred_px is not None else np.zeros((0, 2))
        inside = in_image(camera, q, options.visibility.margin_px) if len(q) else np.zeros(0, bool)
        summary.candidates += int(inside.sum())
        pitch, roll, dh = (math.degrees(x) for x in res.theta_rad)
        for i, c in enumerate(cands):
            if i in matched:
                j, d2 = matched[i]
                u, v = inp.det_px[j]
                method = str(detections.records[fr.index][j].get("waterline") or "")
                rows.append(MatchRow(fr.file, fr.time_s, c.mmsi, float(u), float(v), c.range_m, c.rel_bearing_deg,
                                     c.range_sigma_m, c.bearing_sigma_deg, c.mode, c.age_s, float(q[i, 0]),
                                     float(q[i, 1]), d2, pitch, roll, dh, c.lat_deg, c.lon_deg, st.lat_deg,
                                     st.lon_deg, st.heading_deg, st.heading_source, c.shifted, c.length_m,
                                     method))
                summary.matched += 1
                summary.matched_extrapolated += c.mode == "extrapolated"
            elif inside[i]:
                summary.unmatched_candidates += 1
                summary.unmatched_by_mmsi[c.mmsi] += 1
            cand_rows.append(CandidateRow(fr.file, fr.time_s, c, float(q[i, 0]), float(q[i, 1]), True,
                                          bool(inside[i]), i in matched))
        summary.unmatched_detections += len(inp.det_px) - len(matched)
    return MatchResult(rows, cand_rows, summary)
