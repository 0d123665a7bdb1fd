"""The per-frame loop of ``seaeye estimate``: horizon → attitude → detector → waterline → ranging.

``Runner.process(image)`` does one frame and returns its records (plain dicts in the
detections.jsonl layout, INTERFACES.md) and what it used; ``run`` streams frames through it and
feeds the outputs (JSON lines, annotated frames, NMEA TTM over UDP). Nothing here keeps more than
one frame in memory.

Attitude per frame (``attitude`` key of each record):
* ``"horizon"`` — pitch and roll fitted to this frame's detected horizon (estimate/attitude.py);
* ``"last-horizon"`` — no trustworthy horizon in this frame: the last good frame's attitude;
* ``"nominal"`` — no horizon yet (or ``horizon_correction=False``): the calibrated mount, zero ship
  pitch and roll.
``pitch_deg`` / ``roll_deg`` are the ship's attitude about its own axes on top of the mount, as in
truth.json (docs/conventions.md).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from seaeye_calib.camera_file import CameraFile
from seaeye_calib.estimate.attitude import attitude_from_horizon
from seaeye_calib.estimate.ranging import range_points
from seaeye_calib.estimate.scene import frame_scene
from seaeye_calib.estimate.tracking import Tracker, TrackerSettings
from seaeye_calib.nav.timeutil import parse_iso_utc
from seaeye_calib.vision.detection import Detection, Detector, FrameScene
from seaeye_calib.vision.horizon_curve import masked_median
from seaeye_calib.vision.waterline import box_bottom_sigma_px


@dataclass(frozen=True)
class RunnerSettings:
    """horizon_correction: fit each frame's pitch/roll to its horizon (else the nominal mount).
    tracking: follow the vessels from frame to frame (estimate/tracking.py): each ranged record
        gets its track's number and filtered range and bearing (``track*`` keys).
    sigma_u_px: 1-σ of the waterline column per frame (the box's quantisation); the share the
        vessel keeps is the waterline's ``u_sigma_px`` (the box centre is not the hull centre).
    max_attitude_deg: a fitted |pitch| or |roll| beyond this is treated as a wrong horizon.
    max_horizon_rms_px: a horizon fitting the camera's dip cone worse than this is not used.
    horizon_track_frames: with the built-in horizon detector, a frame after a good horizon is first
        tracked from it (vision.horizon.track_horizon: the fine stage only, ~5× faster); after this
        many tracked frames in a row the next frame gets the full detection again (which also
        re-measures the rival edges and the sea texture above that tracking carries over).
        0: never track.
    box_offset_window, box_offset_min: a box-bottom fallback waterline is moved up by the median
        (box bottom − edge waterline) of the last ``box_offset_window`` detections whose edge was
        found — those with boxes of about its height when there are ``box_offset_min`` of them —,
        once there are ``box_offset_min`` in all (method "box-offset"). A detector's box
        bottom is not the waterline: the classical one's lies +1.3 … +1.9 px below it on
        simulated frames (its work image is downsampled), edge found or not. 0: no correction.
    box_offset_outlier, box_offset_outlier_min_px, box_offset_outlier_share: an edge whose offset
        lies more than this many robust σ (1.4826 × MAD) from that median — and more than the px
        given and this share of the box's height (a near hull's box ends anywhere on its bow
        wave) — gets the box-offset waterline too (the reason says why): the box and the edge are
        two measurements of one hull that disagree. On simulated frames every edge found at or
        below a classical box's bottom was wrong, by +2.5 … +3.6 px in median (sea texture under
        a small far hull; docs/estimate.md).
    box_offset_outlier_max_px: the robust-σ part of that spread is at most this: where most
        edges are wrong (hulls 4–5 px tall beyond 5 km on thesis-sd, whose edges are the sea's
        texture 1–3 px below them) their own scatter would otherwise widen the spread until it
        passes them all (docs/estimate.md, step 4: demo data, 5–10 km median range error
        27.8 → 14.5 % on thesis-sd, 16.0 → 13.1 % on fullhd)."""

    horizon_correction: bool = True
    tracking: bool = True
    sigma_u_px: float = 0.5
    max_attitude_deg: float = 20.0
    max_horizon_rms_px: float = 2.0
    horizon_track_frames: int = 25
    box_offset_window: int = 200
    box_offset_min: int = 20
    box_offset_outlier: float = 3.0
    box_offset_outlier_min_px: float = 0.75
    box_offset_outlier_share: float = 0.1
    box_offset_outlier_max_px: float = 1.5


@dataclass
class Timings:
    """Seconds spent per stage, summed over the frames processed."""

    horizon: float = 0.0
    detector: float = 0.0
    waterline: float = 0.0
    ranging: float = 0.0
    frames: int = 0

    def per_frame_ms(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {k: 1000.0 * getattr(self, k) / n for k in ("horizon", "detector", "waterline", "ranging")}


@dataclass
class FrameResult:
    records: list[dict]
    horizon: object | None  # vision.HorizonResult, or None when not run
    attitude: str
    pitch_rad: float
    roll_rad: float
    waterlines: list = field(default_factory=list)


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _default_waterline():
    from seaeye_calib.vision.waterline import refine_waterline
    return refine_waterline


class Runner:
    """One camera, one detector, the state carried from frame to frame (last attitude, last horizon).

    The horizon state only speeds up and stabilises the next frame (the search band and tracking,
    the attitude used when a frame has no horizon). Two kinds of state do change what a frame
    reports: the tracks (the ``track*`` keys) and the detector's running box-bottom offsets (the
    box-offset waterlines, and edges refused as outliers of them). A
    tracked horizon (``vision.horizon.track_horizon``) agrees with a full detection's to a few
    thousandths of a pixel; anything tracking cannot vouch for gets the full detection.
    """

    def __init__(self, camera_file: CameraFile, detector: Detector, settings: RunnerSettings | None = None,
                 *, refine_waterline=None, detect_horizon=None, tracker_settings: TrackerSettings | None = None):
        self.cf = camera_file
        self.cam = camera_file.camera
        self.detector = detector
        self.settings = settings or RunnerSettings()
        # the built-in stages have batched / tracking forms the runner uses; injected ones (tests'
        # oracles, other detectors) are called one box / one full detection at a time
        self._batch_waterline = None
        if refine_waterline is None:
            from seaeye_calib.vision.waterline import refine_waterlines
            self._batch_waterline = refine_waterlines
        self.refine_waterline = refine_waterline or _default_waterline()
        self._track = None
        if detect_horizon is None:
            from seaeye_calib.vision.horizon import detect_horizon, track_horizon
            self._track = track_horizon
        self.detect_horizon = detect_horizon
        self._n_tracked = 0  # frames tracked in a row
        self.timings = Timings()
        self._last = None  # (pitch, roll, cov) of the last frame with a good horizon
        self._prior = None  # last found HorizonResult (narrows the next search)
        self.counts = {"horizon": 0, "last-horizon": 0, "nominal": 0}
        # the last found edges' box heights and box-bottom-to-edge offsets (px)
        self._box_heights = collections.deque(maxlen=max(self.settings.box_offset_window, 1))
        self._box_offsets = collections.deque(maxlen=max(self.settings.box_offset_window, 1))
        self.tracker = (Tracker(tracker_settings or TrackerSettings(), height_m=float(self.cam.height_m),
                                r_eff_m=float(self.cam.r_eff_m)) if self.settings.tracking else None)
        self._last_t = None   # the last frame's time for the tracks (s)

    # -- waterline ----------------------------------------------------------------------------
    def _offset_fallbacks(self, dets, wls):
        """Box-bottom fallbacks moved up by this detector's median box-bottom-to-edge offset among
        found edges of boxes of about the same height (×/÷ 1.5; all of them when too few), over
        the last ``box_offset_window`` found edges; this frame's edges update them first. Edges
        whose offset is an outlier of that distribution get the same moved box bottom instead."""
        st = self.settings
        if st.box_offset_window <= 0:
            return wls
        for d, wl in zip(dets, wls):
            if wl.method == "edge":
                y1 = float(d.box[3])
                self._box_heights.append(y1 - float(d.box[1]))
                self._box_offsets.append(y1 - float(wl.v))
        if len(self._box_offsets) < st.box_offset_min:
            return wls
        movable = [wl.method == "box-bottom" and wl.reason != "hull-down" and dataclasses.is_dataclass(wl)
                   for wl in wls]
        edge = [wl.method == "edge" and dataclasses.is_dataclass(wl) for wl in wls]
        if not (any(movable) or any(edge)):
            return wls
        # (np.fromiter: np.array of the deques' tuples cost ~35 µs a frame)
        n = len(self._box_offsets)
        hs, offs = np.fromiter(self._box_heights, float, n), np.fromiter(self._box_offsets, float, n)
        # all boxes at once: each one's offsets of boxes of about its height (×/÷ 1.5: a box's
        # overhang grows with its size), or all of them when those are too few; the spread only
        # for the edges (the only ones it can refuse)
        y1 = np.array([float(d.box[3]) for d in dets])
        h = np.maximum(y1 - np.array([float(d.box[1]) for d in dets]), 1e-6)
        like = (hs[None] >= h[:, None] / 1.5) & (hs[None] <= h[:, None] * 1.5)
        like[like.sum(1) < st.box_offset_min] = True
        off = masked_median(np.broadcast_to(offs, like.shape), like)
        ie = np.flatnonzero(edge)
        spread = np.zeros(len(dets))
        spread[ie] = np.maximum.reduce([
            np.minimum(st.box_offset_outlier * 1.4826 * masked_median(np.abs(offs[None] - off[ie, None]), like[ie]),
                       st.box_offset_outlier_max_px),
            np.full(ie.size, st.box_offset_outlier_min_px), st.box_offset_outlier_share * h[ie]])
        out = []
        y1, off, spread = y1.tolist(), off.tolist(), spread.tolist()
        for i, wl in enumerate(wls):
            o = off[i]
            if movable[i]:
                wl = dataclasses.replace(wl, v=y1[i] - o, method="box-offset",
                                         reason=f"{wl.reason}; box bottom − {o:.2f} px (median edge offset)")
            elif edge[i] and abs(y1[i] - float(wl.v) - o) > spread[i]:
                # (fit_sigma_px stays the rejected fit's: the rest of sigma_px, most of it, is then
                # ranged as the vessel's kept share. Made all per-frame, as a fallback's is, the
                # tracks averaged these down: thesis-sd demo tracked 3–5 km 7.4 → 10.7 %, 10+ km
                # 43 → 49 %)
                wl = dataclasses.replace(
                    wl, v=y1[i] - o, method="box-offset", found=False, sigma_px=box_bottom_sigma_px(dets[i].box),
                    reason=(f"edge {y1[i] - float(wl.v):.2f} px above the box bottom, this detector's are "
                            f"{o:.2f} ± {spread[i]:.2f} px; box bottom − {o:.2f} px"))
            out.append(wl)
        return out

    # -- tracking -----------------------------------------------------------------------------
    def new_sequence(self) -> None:
        """The next frame starts another clip: no tracks, horizon prior or last attitude carry over."""
        if self.tracker is not None:
            self.tracker.reset()
        self._last_t = None
        self._prior, self._last, self._n_tracked = None, None, 0

    def _frame_time(self, time_utc, time_s) -> float:
        """This frame's time for the tracks (s): ``time_s`` when given, else its UTC time, else 1 s
        after the last frame's (an unreadable time counts as none)."""
        t = None
        if time_s is not None and math.isfinite(time_s):
            t = float(time_s)
        elif time_utc:
            try:
                t = parse_iso_utc(time_utc)
            except ValueError:
                t = None
        if t is None:
            t = self._last_t + 1.0 if self._last_t is not None else 0.0
        self._last_t = t
        return t

    def _track_records(self, records, rg, t):
        """Each ranged record gets its track (estimate/tracking.py): ``track`` (its number, kept
        from frame to frame), ``track_updates``, ``track_range_m``, ``track_range_sigma_m``,
        ``track_range_rate_mps``, ``track_rel_bearing_deg``, ``track_bearing_sigma_deg``."""
        ests = self.tracker.update(t, rg.range_m, rg.range_sigma_frame_m, rg.rel_bearing_deg,
                                   rg.bearing_sigma_frame_deg, rg.range_sigma_kept_m, rg.bearing_sigma_kept_deg)
        for rec, est in zip(records, ests):
            if est is not None:
                rec.update({"track": est.track, "track_updates": est.updates,
                            "track_range_m": est.range_m, "track_range_sigma_m": est.range_sigma_m,
                            "track_range_rate_mps": est.range_rate_mps,
                            "track_rel_bearing_deg": est.rel_bearing_deg,
                            "track_bearing_sigma_deg": est.bearing_sigma_deg})

    # -- attitude -----------------------------------------------------------------------------
    def _attitude(self, image):
        s = self.settings
        if not s.horizon_correction:
            return None, "nominal", 0.0, 0.0, None
        t0 = time.perf_counter()
        res = None
        if self._track is not None and self._prior is not None and self._n_tracked < s.horizon_track_frames:
            res = self._track(image, self._prior)
        self._n_tracked = self._n_tracked + 1 if res is not None else 0
        if res is None:
            res = self.detect_horizon(image, camera=self.cam, prior=self._prior)
        att = None
        if res.found and len(res.points) >= 3:
            p0, r0 = (self._last[0], self._last[1]) if self._last else (0.0, 0.0)
            pitch, roll, cov, rms = attitude_from_horizon(self.cam, res.points, res.sigma_px,
                                                          pitch0_rad=p0, roll0_rad=r0)
            lim = math.radians(s.max_attitude_deg)
            if abs(pitch) <= lim and abs(roll) <= lim and rms <= s.max_horizon_rms_px:
                att = (pitch, roll, cov)
            else:
                # the image's horizon is still where the sea ends (the detector's band), but the camera
                # cannot be put through it: a lens far from this one (a datasheet INIT) or a wrong edge
                res.features = dict(res.features, attitude_rejected=(
                    f"horizon does not fit the camera (attitude {math.degrees(pitch):.1f}°, "
                    f"{math.degrees(roll):.1f}°, RMS {rms:.2f} px)"))
        self.timings.horizon += time.perf_counter() - t0
        if att is not None:
            self._last, self._prior = att, res
            return res, "horizon", att[0], att[1], att[2]
        self._prior = None
        if self._last is not None:
            return res, "last-horizon", self._last[0], self._last[1], self._last[2]
        return res, "nominal", 0.0, 0.0, None

    # -- one frame ----------------------------------------------------------------------------
    def process(self, image: np.ndarray, *, frame: str = "", time_utc: str | None = None,
                time_s: float | None = None) -> FrameResult:
        """Detect, refine, range one frame; returns its detections.jsonl records. ``time_s``: the
        frame's time in seconds from any origin for the tracks (UNIX s when known; else, e.g., a
        video's own clock); without it the tracks use ``time_utc``."""
        t_track = self._frame_time(time_utc, time_s) if self.tracker is not None else None
        hres, source, pitch, roll, att_cov = self._attitude(image)
        w = self.cam.imagersize[0]
        horizon_v = None
        if hres is not None and hres.found:
            # the band the detector searches is the image's own horizon even when the attitude is not
            # from it (see _attitude); the camera model's horizon is the fall-back
            horizon_v = np.asarray(hres.v_at(np.arange(w, dtype=float)), float)
        if horizon_v is not None and source != "horizon":
            # the camera does not fit this image's horizon (a datasheet INIT, or a wrong edge): its
            # ranges and sizes there would be wrong, so the detector gets only the image's horizon
            # (pixel-only size filters) — seen: INIT's sizes rejected every vessel nearer than 2 km
            scene = FrameScene(horizon_v=horizon_v)
        else:
            scene = frame_scene(self.cam, pitch, roll, horizon_v=horizon_v)

        t0 = time.perf_counter()
        # a box with a NaN or infinite side is no detection (the Detector protocol is public: any
        # detector's output passes here, before waterline, ranging, records and pictures)
        dets: list[Detection] = [d for d in self.detector.detect(image, scene)
                                 if all(math.isfinite(float(x)) for x in d.box)]
        t1 = time.perf_counter()
        if self._batch_waterline is not None:
            wls = self._batch_waterline(image, [d.box for d in dets], horizon_v=scene.horizon_v, scene=scene)
        else:
            wls = [self.refine_waterline(image, d.box, horizon_v=scene.horizon_v, scene=scene) for d in dets]
        wls = self._offset_fallbacks(dets, wls)
        t2 = time.perf_counter()
        records = []
        if dets:
            # the waterline's σ shares a vessel keeps frame after frame (vision/waterline.py):
            # ranged into the kept part of σ, which tracks do not average down (an injected
            # waterline without them: all of its σ is per frame)
            u, v, sv_frame, sv_kept, su_kept = np.array(
                [(wl.u, wl.v, getattr(wl, "frame_sigma_px", wl.sigma_px), getattr(wl, "kept_sigma_px", 0.0),
                  getattr(wl, "u_sigma_px", 0.0)) for wl in wls], float).T
            rg = range_points(self.cam, u, v, sigma_u_px=self.settings.sigma_u_px, sigma_v_px=sv_frame,
                              sigma_u_kept_px=su_kept, sigma_v_kept_px=sv_kept,
                              pitch_rad=pitch, roll_rad=roll, attitude_cov=att_cov, covariance=self.cf.covariance)
            p_sig = r_sig = None
            if att_cov is not None:
                p_sig, r_sig = (math.degrees(math.sqrt(max(att_cov[i, i], 0.0))) for i in (0, 1))
            # what every record of the frame shares, built once (the keys in the records' order)
            head = {"frame": frame} if time_utc is None else {"frame": frame, "time_utc": time_utc}
            tail = {"pitch_deg": round(math.degrees(pitch), 5), "roll_deg": round(math.degrees(roll), 5),
                    "pitch_sigma_deg": p_sig, "roll_sigma_deg": r_sig, "attitude": source}
            ranged = zip(*(a.tolist() for a in (rg.range_m, rg.range_near_m, rg.range_far_m, rg.range_sigma_m,
                                                 rg.rel_bearing_deg, rg.bearing_sigma_deg)))
            for i, (d, wl, r) in enumerate(zip(dets, wls, ranged)):
                records.append({
                    **head,
                    "target": i + 1,
                    "box": [round(float(b), 2) for b in d.box],
                    "score": round(float(d.score), 4),
                    "class": d.label,
                    "u": round(float(wl.u), 3), "v": round(float(wl.v), 3),
                    "waterline": wl.method, "waterline_sigma_px": round(float(wl.sigma_px), 3),
                    "range_m": _finite(r[0]), "range_near_m": _finite(r[1]), "range_far_m": _finite(r[2]),
                    "range_sigma_m": _finite(r[3]), "rel_bearing_deg": _finite(r[4]),
                    "bearing_sigma_deg": _finite(r[5]),
                    **tail,
                })
            if self.tracker is not None:
                self._track_records(records, rg, t_track)
        t3 = time.perf_counter()
        tm = self.timings
        tm.detector += t1 - t0
        tm.waterline += t2 - t1
        tm.ranging += t3 - t2
        tm.frames += 1
        self.counts[source] += 1   # (a frame whose detector failed is not counted)
        return FrameResult(records, hres, source, pitch, roll, wls)
