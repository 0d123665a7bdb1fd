"""Writers of matches.csv and the optional candidates.csv (atomic; ``newline=""`` as csv wants).

matches.csv (INTERFACES): the fixed columns ``frame,time_utc,mmsi,u,v,range_m,rel_bearing_deg,
range_sigma_m`` first, then ``bearing_sigma_deg`` (read by the fit when present) and diagnostics:
``extrapolated`` (0/1), ``mode``, ``report_age_s``, ``pred_u``, ``pred_v`` (the predicted waterline
pixel), ``d2`` (its Mahalanobis distance² to the detection), the frame's estimated ``pitch_deg``,
``roll_deg`` and ``heading_offset_deg``, ``target_lat_deg``, ``target_lon_deg`` (the hull reference
point), ``own_lat_deg``, ``own_lon_deg``, ``own_heading_deg``, ``heading_source``, ``hull_shifted``
(0/1), ``length_m``, ``waterline`` (the detection's waterline method, when its record gives one).
Pixels with 3 decimals, metres with 3, degrees with 6 (1e-6° of bearing is
0.02 m at 1 km), positions with 8.
"""

from __future__ import annotations

import csv
import math
import os

from seaeye_calib.atomic import atomic_open
from seaeye_calib.nav.matching import CandidateRow, MatchRow
from seaeye_calib.nav.timeutil import format_iso_utc

MATCH_COLUMNS = ["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m",
                 "bearing_sigma_deg", "extrapolated", "mode", "report_age_s", "pred_u", "pred_v", "d2",
                 "pitch_deg", "roll_deg", "heading_offset_deg", "target_lat_deg", "target_lon_deg",
                 "own_lat_deg", "own_lon_deg", "own_heading_deg", "heading_source", "hull_shifted", "length_m",
                 "waterline"]

CANDIDATE_COLUMNS = ["frame", "time_utc", "mmsi", "range_m", "rel_bearing_deg", "range_sigma_m", "bearing_sigma_deg",
                     "mode", "report_age_s", "pred_u", "pred_v", "waterline_in_image", "matched", "target_lat_deg",
                     "target_lon_deg", "hull_shifted", "length_m"]


def _f(x: float, nd: int) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def write_matches_csv(path: str | os.PathLike, rows: list[MatchRow]) -> None:
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(MATCH_COLUMNS)
        for r in rows:
            w.writerow([r.frame, format_iso_utc(r.time_s), r.mmsi, _f(r.u, 3), _f(r.v, 3), _f(r.range_m, 3),
                        _f(r.rel_bearing_deg, 6), _f(r.range_sigma_m, 3), _f(r.bearing_sigma_deg, 6),
                        int(r.extrapolated), r.mode, _f(r.report_age_s, 3), _f(r.pred_u, 3), _f(r.pred_v, 3),
                        _f(r.d2, 3), _f(r.pitch_deg, 6), _f(r.roll_deg, 6), _f(r.heading_offset_deg, 6),
                        _f(r.target_lat_deg, 8), _f(r.target_lon_deg, 8), _f(r.own_lat_deg, 8),
                        _f(r.own_lon_deg, 8), _f(r.own_heading_deg, 6), r.heading_source, int(r.hull_shifted),
                        _f(r.length_m, 1), r.waterline])


def write_candidates_csv(path: str | os.PathLike, rows: list[CandidateRow]) -> None:
    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CANDIDATE_COLUMNS)
        for r in rows:
            t = r.target
            w.writerow([r.frame, format_iso_utc(r.time_s), t.mmsi, _f(t.range_m, 3), _f(t.rel_bearing_deg, 6),
                        _f(t.range_sigma_m, 3), _f(t.bearing_sigma_deg, 6), t.mode, _f(t.age_s, 3),
                        _f(r.pred_u, 3), _f(r.pred_v, 3), int(r.waterline_in_image), int(r.matched),
                        _f(t.lat_deg, 8), _f(t.lon_deg, 8), int(t.shifted), _f(t.length_m, 1)])
