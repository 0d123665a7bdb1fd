"""What the fit sees: horizon points and AIS-matched waterline points, per frame, as arrays.

Readers of horizon.csv and matches.csv live here too (the edge of the fit): they validate every
row, name the file and line of anything wrong, and never silently drop a valid row.

horizon.csv  ``frame,u,v,weight``   (weight in (0, 1]: 1 = a point of nominal accuracy)
matches.csv  ``frame,time_utc,mmsi,u,v,range_m,rel_bearing_deg,range_sigma_m`` [``bearing_sigma_deg``]
             [``waterline``]: a row whose waterline is a detector's fallback (``box-bottom``,
             ``box-offset``: no hull–sea edge was found) has its row counted with
             ``FALLBACK_V_SIGMA_PX`` and its column fully
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from seaeye_calib.csvio import csv_rows
from seaeye_calib.errors import InputFileError
from seaeye_calib.frame_names import base_name, unique_by_base

FALLBACK_WATERLINES = frozenset({"box-bottom", "box-offset"})
# a fallback waterline is not the hull–sea edge: on the simulated thesis-sd demo it lies +1.6 px
# (far) to +4.3 px (< 1 km) below the true one (median; edges: |median| ≤ 0.12 px) — a bias, which
# near AIS points turn into a metre of height — while its column, the box centre, is as good as an
# edge match's. So its row counts for nothing beside edges (σ 30 px) and its column fully: on the
# thesis-sd demo, bearing MAE 0.121° → 0.086° (173 such matches beside 199 edges, most of them far,
# where an AIS position's error is a small angle), the range bands within 0.2 points.
FALLBACK_V_SIGMA_PX = 30.0


@dataclass
class Observations:
    """All observations of one commissioning run, frames indexed 0 … F−1.

    Horizon: ``h_frame`` (int), ``h_q`` (N, 2) px, ``h_sigma_px`` (N,).
    AIS: ``a_frame`` (int), ``a_q`` (M, 2) px (detected waterline), ``a_range_m``, ``a_bearing_rad``
    (AIS truth at that frame's time), ``a_range_sigma_m``, ``a_bearing_sigma_rad``, ``a_mmsi``;
    ``a_v_sigma_px`` (M,) an extra σ of the waterline row (px: a fallback's, else 0; zeros when not
    given).
    """

    frames: list[str]
    h_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    h_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    h_sigma_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    a_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    a_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    a_range_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    a_bearing_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    a_range_sigma_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    a_bearing_sigma_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    a_mmsi: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    a_v_sigma_px: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        if len(self.a_v_sigma_px) != len(self.a_frame):
            self.a_v_sigma_px = np.zeros(len(self.a_frame))

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    def select_ais(self, keep: np.ndarray) -> "Observations":
        """A copy with only the AIS points where ``keep`` is True."""
        return Observations(frames=self.frames, h_frame=self.h_frame, h_q=self.h_q, h_sigma_px=self.h_sigma_px,
                            a_frame=self.a_frame[keep], a_q=self.a_q[keep], a_range_m=self.a_range_m[keep],
                            a_bearing_rad=self.a_bearing_rad[keep], a_range_sigma_m=self.a_range_sigma_m[keep],
                            a_bearing_sigma_rad=self.a_bearing_sigma_rad[keep], a_mmsi=self.a_mmsi[keep],
                            a_v_sigma_px=self.a_v_sigma_px[keep])

    def thin_horizon(self, per_frame: int) -> "Observations":
        """Keep at most ``per_frame`` horizon points per frame, evenly spread along the curve.

        Neighbouring horizon points are nearly redundant; the fit keeps enough to see each frame's
        height, tilt and curvature and stays fast.
        """
        keep = np.zeros(len(self.h_frame), bool)
        for f in np.unique(self.h_frame):
            idx = np.nonzero(self.h_frame == f)[0]
            idx = idx[np.argsort(self.h_q[idx, 0])]
            pick = idx if len(idx) <= per_frame else idx[np.round(np.linspace(0, len(idx) - 1, per_frame)).astype(int)]
            keep[pick] = True
        return Observations(frames=self.frames, h_frame=self.h_frame[keep], h_q=self.h_q[keep],
                            h_sigma_px=self.h_sigma_px[keep], a_frame=self.a_frame, a_q=self.a_q,
                            a_range_m=self.a_range_m, a_bearing_rad=self.a_bearing_rad,
                            a_range_sigma_m=self.a_range_sigma_m, a_bearing_sigma_rad=self.a_bearing_sigma_rad,
                            a_mmsi=self.a_mmsi, a_v_sigma_px=self.a_v_sigma_px)


def _float(path, line, row, key, *, lo=None, lo_open=False):
    try:
        x = float(row[key])
    except (TypeError, ValueError, KeyError):
        raise InputFileError(path, f"column '{key}': expected a number, got {row.get(key)!r}", line=line) from None
    if not math.isfinite(x):
        raise InputFileError(path, f"column '{key}': expected a finite number, got {row[key]!r}", line=line)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise InputFileError(path, f"column '{key}': {x} must be {'>' if lo_open else '>='} {lo}", line=line)
    return x


def read_horizon_csv(path: str | os.PathLike, *, sigma_px: float = 0.3):
    """(frame names, (N, 2) px, (N,) σ px) from horizon.csv; σ = ``sigma_px`` / √weight."""
    frames, q, sig = [], [], []
    for line, row in csv_rows(path, ["frame", "u", "v", "weight"], whole_rows=True):
        w = _float(path, line, row, "weight", lo=0.0, lo_open=True)
        frames.append(row["frame"])
        q.append((_float(path, line, row, "u"), _float(path, line, row, "v")))
        sig.append(sigma_px / math.sqrt(min(w, 1.0)))
    return frames, np.asarray(q, float).reshape(-1, 2), np.asarray(sig, float)


def read_matches_csv(path: str | os.PathLike):
    """Rows of matches.csv as arrays: frame names, (M, 2) px, range, bearing (rad), σs, mmsi, and
    each row's extra σ of v (``FALLBACK_V_SIGMA_PX`` for a fallback waterline, else 0)."""
    cols = ["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m"]
    out = {k: [] for k in ("frame", "q", "s", "b", "ss", "sb", "mmsi", "vs")}
    for line, row in csv_rows(path, cols, whole_rows=True):
        s = _float(path, line, row, "range_m", lo=0.0, lo_open=True)
        ss = _float(path, line, row, "range_sigma_m", lo=0.0, lo_open=True)
        out["frame"].append(row["frame"])
        out["q"].append((_float(path, line, row, "u"), _float(path, line, row, "v")))
        out["s"].append(s)
        out["b"].append(math.radians(_float(path, line, row, "rel_bearing_deg")))
        out["ss"].append(ss)
        out["vs"].append(FALLBACK_V_SIGMA_PX if (row.get("waterline") or "").strip() in FALLBACK_WATERLINES else 0.0)
        if row.get("bearing_sigma_deg") not in (None, ""):
            out["sb"].append(math.radians(_float(path, line, row, "bearing_sigma_deg", lo=0.0, lo_open=True)))
        else:
            out["sb"].append(ss / s)  # the position's σ seen across the line of sight
        try:
            out["mmsi"].append(int(row["mmsi"]))
        except ValueError:
            raise InputFileError(path, f"column 'mmsi': expected an integer, got {row['mmsi']!r}", line=line) from None
    return out


def _spelling_of(ref: list[str]):
    """A function: a frame name, or the one name of ``ref`` with its base name when the name itself
    is not in ``ref`` (another spelling of one frame)."""
    names, by_base = set(ref), unique_by_base(ref)
    return lambda name: name if name in names else by_base.get(base_name(name), name)


def observations_from_files(horizon_csv=None, matches_csv=None, *, frame_order: list[str] | None = None,
                            horizon_sigma_px: float = 0.3) -> Observations:
    """Assemble Observations from horizon.csv and/or matches.csv (frames ordered as ``frame_order``)."""
    h = read_horizon_csv(horizon_csv, sigma_px=horizon_sigma_px) if horizon_csv else ([], np.zeros((0, 2)), np.zeros(0))
    m = (read_matches_csv(matches_csv) if matches_csv
         else {k: [] for k in ("frame", "q", "s", "b", "ss", "sb", "mmsi", "vs")})
    # one frame, two spellings: `seaeye horizon DATASET/frames` names frame_0000.jpg what matches.csv
    # (from frames.csv) names frames/frame_0000.jpg — joined by the base name when that is unique
    # (else each frame's attitude was fitted twice, once per spelling)
    spelling = _spelling_of(list(frame_order) if frame_order else list(dict.fromkeys(m["frame"])))
    h = ([spelling(f) for f in h[0]], h[1], h[2])
    if frame_order:
        m["frame"] = [spelling(f) for f in m["frame"]]
    seen = set(h[0]) | set(m["frame"])
    order = [f for f in (frame_order or []) if f in seen]
    order += sorted(seen - set(order))
    index = {f: i for i, f in enumerate(order)}
    return Observations(frames=order,
                        h_frame=np.array([index[f] for f in h[0]], int), h_q=h[1], h_sigma_px=h[2],
                        a_frame=np.array([index[f] for f in m["frame"]], int),
                        a_q=np.asarray(m["q"], float).reshape(-1, 2), a_range_m=np.asarray(m["s"], float),
                        a_bearing_rad=np.asarray(m["b"], float), a_range_sigma_m=np.asarray(m["ss"], float),
                        a_bearing_sigma_rad=np.asarray(m["sb"], float), a_mmsi=np.asarray(m["mmsi"], np.int64),
                        a_v_sigma_px=np.asarray(m["vs"], float))
