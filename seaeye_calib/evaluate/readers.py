"""Readers of evaluate's inputs: detections.jsonl, truth.json, matches.csv — and their in-memory forms.

Files are validated here, at the edge: a malformed truth.json or matches.csv raises
``InputFileError`` naming the file and key or line; a malformed detections.jsonl line is counted and
skipped (``Detections.bad_lines``), and only a file with no valid line at all is an error.

The same parsers check in-memory inputs (``evaluate(list_of_dicts, truth_dict)`` from the demo), with
``<detections>`` / ``<truth>`` as the source name in messages.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from seaeye_calib.csvio import csv_rows
from seaeye_calib.errors import InputFileError

MATCHES_COLUMNS = ["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m"]


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _number_or_nan(x, key: str) -> float:
    """A number, or NaN for null / NaN / ±Infinity (e.g. a range above the horizon); else ValueError."""
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"'{key}': expected a number or null, got {x!r}")
    x = float(x)
    return x if math.isfinite(x) else math.nan


# ------------------------------------------------------------------------------------- detections

@dataclass(frozen=True, slots=True)
class Detection:
    """One detection, checked: the waterline pixel and what the runner estimated for it.

    ``range_m`` / ``rel_bearing_deg`` are NaN when the runner gave none (null, NaN or ±Infinity: a
    waterline at or above the horizon). ``line`` is the 1-based line of detections.jsonl, or the
    1-based position in an in-memory list.
    """

    line: int
    frame: Any
    time_utc: str | None
    u: float
    v: float
    box: tuple[float, float, float, float] | None
    range_m: float
    rel_bearing_deg: float
    score: float | None
    range_sigma_m: float = math.nan   # the runner's 1-σ of range_m (NaN when it gave none)
    bearing_sigma_deg: float = math.nan   # and of rel_bearing_deg


def parse_detection(d: Any, line: int) -> Detection:
    """Check one detections.jsonl object; raises ``ValueError`` with the reason."""
    if not isinstance(d, dict):
        raise ValueError(f"expected a JSON object, got {type(d).__name__}")
    fr = d.get("frame")
    t = d.get("time_utc")
    if not ((isinstance(fr, str) and fr.strip()) or (isinstance(fr, int) and not isinstance(fr, bool) and fr >= 0)):
        if fr is not None or not isinstance(t, str):
            raise ValueError(f"'frame': expected the frame's file name (or 0-based index), got {fr!r}")
        fr = None
    box = d.get("box")
    if box is not None:
        if not (isinstance(box, list) and len(box) == 4 and all(_finite(x) for x in box)):
            raise ValueError(f"'box': expected [x0, y0, x1, y1], four finite numbers, got {box!r}")
        if box[2] < box[0] or box[3] < box[1]:
            raise ValueError(f"'box': expected x0 <= x1 and y0 <= y1, got {box!r}")
        box = tuple(float(x) for x in box)
    u, v = d.get("u"), d.get("v")
    if _finite(u) and _finite(v):
        u, v = float(u), float(v)
    elif u is None and v is None and box is not None:
        u, v = 0.5 * (box[0] + box[2]), box[3]  # bottom-middle of the box stands in (as in `match`)
    else:
        raise ValueError(f"'u', 'v': expected the waterline pixel, two finite numbers, got {u!r}, {v!r}")
    s = _number_or_nan(d.get("range_m"), "range_m")
    if s <= 0:
        raise ValueError(f"'range_m': expected > 0 m, got {s!r}")
    b = _number_or_nan(d.get("rel_bearing_deg"), "rel_bearing_deg")
    sig = _number_or_nan(d.get("range_sigma_m"), "range_sigma_m")
    if sig < 0:
        raise ValueError(f"'range_sigma_m': expected >= 0 m, got {sig!r}")
    bsig = _number_or_nan(d.get("bearing_sigma_deg"), "bearing_sigma_deg")
    if bsig < 0:
        raise ValueError(f"'bearing_sigma_deg': expected >= 0°, got {bsig!r}")
    score = d.get("score")
    return Detection(line=line, frame=fr, time_utc=t if isinstance(t, str) else None, u=u, v=v, box=box,
                     range_m=s, rel_bearing_deg=b, score=float(score) if _finite(score) else None,
                     range_sigma_m=sig, bearing_sigma_deg=bsig)


@dataclass
class Detections:
    """The valid detections of a file, and the lines that were skipped.

    ``records``: the JSON objects of the valid lines, in file order; ``lines``: their 1-based line
    numbers; ``bad_lines``: (line, reason) of each skipped line; ``n_lines``: non-blank lines read.
    """

    path: str | None
    records: list[dict] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    bad_lines: list[tuple[int, str]] = field(default_factory=list)
    n_lines: int = 0


def tracked(record: dict) -> dict:
    """A detections.jsonl record with its track's filtered range and bearing (``track_range_m``,
    ``track_rel_bearing_deg``, ``track_range_sigma_m``, ``track_bearing_sigma_deg``, from
    ``seaeye estimate``'s tracking) in place of the frame's own; unchanged without a track."""
    if record.get("track_range_m") is None:
        return record
    return {**record, "range_m": record["track_range_m"], "rel_bearing_deg": record.get("track_rel_bearing_deg"),
            "range_sigma_m": record.get("track_range_sigma_m"), "bearing_sigma_deg": record.get("track_bearing_sigma_deg")}


def read_detections(path: str | os.PathLike, *, use_tracks: bool = False) -> Detections:
    """Read detections.jsonl; bad lines are kept in ``bad_lines``; no valid line is an InputFileError.
    ``use_tracks``: each record's track values in place of its frame's (``tracked``)."""
    path = os.fspath(path)
    try:
        f = open(path, encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    out = Detections(path=path)
    with f:
        for n, text in enumerate(f, start=1):
            text = text.strip()
            if not text:
                continue
            out.n_lines += 1
            try:
                d = json.loads(text)
            except json.JSONDecodeError as e:
                out.bad_lines.append((n, f"not valid JSON: {e.msg} (column {e.colno})"))
                continue
            if use_tracks and isinstance(d, dict):
                d = tracked(d)
            try:
                parse_detection(d, n)
            except ValueError as e:
                out.bad_lines.append((n, str(e)))
                continue
            out.records.append(d)
            out.lines.append(n)
    if not out.records:
        if out.bad_lines:
            n, why = out.bad_lines[0]
            raise InputFileError(path, f"{why}; no valid detection in the file ({len(out.bad_lines)} bad "
                                       f"line{'s' if len(out.bad_lines) != 1 else ''})", line=n)
        raise InputFileError(path, "no detections: the file is empty (expected one JSON object a line)")
    return out


def detection_list(detections: Sequence[dict] | Detections, source: str = "<detections>") -> list[Detection]:
    """Parsed detections of a ``Detections`` or a plain list of dicts (an invalid dict raises)."""
    if isinstance(detections, Detections):
        return [parse_detection(d, n) for d, n in zip(detections.records, detections.lines)]
    out = []
    for i, d in enumerate(detections):
        try:
            out.append(parse_detection(d, i + 1))
        except ValueError as e:
            raise InputFileError(source, str(e), key=f"[{i}]") from None
    return out


# ------------------------------------------------------------------------------------------- truth

@dataclass(frozen=True, slots=True)
class TruthPoint:
    """A truth target in one frame: waterline pixel (NaN when not in view), range, bearing.

    ``key`` identifies the target across frames (truth.json ``vessel_id``, or the matches.csv
    ``mmsi``); ``visible`` says whether a detector is expected to find it.
    """

    key: str
    u: float
    v: float
    box: tuple[float, float, float, float] | None
    range_m: float
    rel_bearing_deg: float
    visible: bool


@dataclass
class TruthFrame:
    file: str
    time_utc: str | None
    points: list[TruthPoint]


@dataclass
class TruthSet:
    """Truth per frame. ``complete``: every target is listed (truth.json), so recall and precision
    mean something; matches.csv lists only the AIS-matched ones."""

    kind: str  # "truth.json" or "matches.csv"
    complete: bool
    frames: list[TruthFrame]
    camera: dict | None = None
    source: str | None = None


def _truth_from_dict(d: Any, source: str) -> TruthSet:
    if not isinstance(d, dict):
        raise InputFileError(source, f"expected a JSON object (truth.json), got {type(d).__name__}")
    frames = d.get("frames")
    if not isinstance(frames, list):
        raise InputFileError(source, f"expected a list of frames, got {type(frames).__name__}", key="frames")
    out = []
    for i, fr in enumerate(frames):
        where = f"frames[{i}]"
        if not isinstance(fr, dict) or not isinstance(fr.get("file"), str):
            raise InputFileError(source, "expected an object with 'file' (string) and 'targets' (list)", key=where)
        targets = fr.get("targets", [])
        if not isinstance(targets, list):
            raise InputFileError(source, f"expected a list, got {type(targets).__name__}", key=f"{where}.targets")
        pts = []
        for j, t in enumerate(targets):
            tw = f"{where}.targets[{j}]"
            if not isinstance(t, dict):
                raise InputFileError(source, f"expected an object, got {type(t).__name__}", key=tw)
            try:
                u = _number_or_nan(t.get("u"), "u")
                v = _number_or_nan(t.get("v"), "v")
                s = _number_or_nan(t.get("range_m"), "range_m")
                b = _number_or_nan(t.get("rel_bearing_deg"), "rel_bearing_deg")
            except ValueError as e:
                raise InputFileError(source, str(e), key=tw) from None
            box = t.get("box")
            if box is not None:
                if not (isinstance(box, list) and len(box) == 4 and all(_finite(x) for x in box)):
                    raise InputFileError(source, f"expected [u0, v0, u1, v1] or null, got {box!r}", key=f"{tw}.box")
                box = tuple(float(x) for x in box)
            visible = bool(t.get("visible", False)) and math.isfinite(u) and math.isfinite(v)
            if visible and not (math.isfinite(s) and s > 0):
                raise InputFileError(source, f"a visible target needs range_m > 0, got {t.get('range_m')!r}",
                                     key=f"{tw}.range_m")
            key = t.get("vessel_id", t.get("mmsi", j))
            pts.append(TruthPoint(key=str(key), u=u, v=v, box=box, range_m=s, rel_bearing_deg=b, visible=visible))
        out.append(TruthFrame(file=fr["file"], time_utc=fr.get("time_utc") if isinstance(fr.get("time_utc"), str)
                              else None, points=pts))
    cam = d.get("camera")
    return TruthSet(kind="truth.json", complete=True, frames=out, camera=cam if isinstance(cam, dict) else None,
                    source=source)


def read_truth(path: str | os.PathLike) -> dict:
    """Read and check truth.json; returns the JSON object (``evaluate`` takes it as it is)."""
    path = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputFileError(path, f"not valid JSON: {e.msg}", line=e.lineno) from None
    _truth_from_dict(d, path)
    return d


def read_matches(path: str | os.PathLike) -> list[dict]:
    """Rows of matches.csv as dicts (numbers as floats, ``mmsi`` as given, ``line`` added)."""
    path = os.fspath(path)
    rows = []
    for line, row in csv_rows(path, MATCHES_COLUMNS, whole_rows=True):
        r: dict[str, Any] = {"line": line, "frame": (row.get("frame") or "").strip(),
                             "time_utc": (row.get("time_utc") or "").strip() or None,
                             "mmsi": (row.get("mmsi") or "").strip()}
        if not r["frame"]:
            raise InputFileError(path, "column 'frame': empty", line=line)
        for k in ("u", "v", "range_m", "rel_bearing_deg"):
            try:
                x = float(row[k])
            except (TypeError, ValueError):
                raise InputFileError(path, f"column '{k}': expected a number, got {row.get(k)!r}", line=line) from None
            if not math.isfinite(x) or (k == "range_m" and x <= 0):
                raise InputFileError(path, f"column '{k}': expected a finite number{' > 0' if k == 'range_m' else ''}, "
                                           f"got {row[k]!r}", line=line)
            r[k] = x
        rows.append(r)
    if not rows:
        raise InputFileError(path, "no rows: nothing to evaluate against")
    return rows


def _truth_from_matches(rows: Sequence[dict], source: str) -> TruthSet:
    frames: dict[str, TruthFrame] = {}
    for i, r in enumerate(rows):
        try:
            fr = r["frame"]
            u, v, s, b = (float(r[k]) for k in ("u", "v", "range_m", "rel_bearing_deg"))
        except (KeyError, TypeError, ValueError) as e:
            raise InputFileError(source, f"expected frame, u, v, range_m, rel_bearing_deg ({e})",
                                 line=r.get("line") if isinstance(r, dict) else None, key=f"[{i}]") from None
        f = frames.setdefault(fr, TruthFrame(file=fr, time_utc=r.get("time_utc"), points=[]))
        f.points.append(TruthPoint(key=str(r.get("mmsi", i)), u=u, v=v, box=None, range_m=s, rel_bearing_deg=b,
                                   visible=True))
    return TruthSet(kind="matches.csv", complete=False, frames=list(frames.values()), source=source)


def truth_set(truth: dict | Sequence[dict], source: str | None = None) -> TruthSet:
    """A truth.json object, or matches.csv rows (``read_matches``), as a ``TruthSet``."""
    if isinstance(truth, TruthSet):
        return truth
    if isinstance(truth, dict):
        return _truth_from_dict(truth, source or "<truth>")
    return _truth_from_matches(truth, source or "<matches>")
