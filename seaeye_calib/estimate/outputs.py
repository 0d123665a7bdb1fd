"""The runner's outputs: detections.jsonl lines and annotated frames (the file side of estimate)."""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

from seaeye_calib.atomic import temp_beside
from seaeye_calib.vision.horizon_io import to_bgr8


def jsonl_line(record: dict) -> str:
    """One detections.jsonl line; non-finite numbers become null (JSON has no NaN)."""
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x
    return json.dumps(clean(record), allow_nan=False, separators=(",", ":")) + "\n"


class JsonlOutput:
    """detections.jsonl of a run that may be interrupted, written a frame at a time into a temporary
    file beside ``path``, which replaces ``path`` when the run ends (a reader never sees a run in
    progress).

    ``write_frame(text)``: one frame's complete lines, in one write. Leaving the ``with`` block —
    normally, or by KeyboardInterrupt (Ctrl-C, and SIGTERM through the command's handler), also one
    that comes while the run is already shutting down after a first — commits the frames written
    so far: they are a valid prefix of the run. The file is cut back to the frames counted by
    ``frames`` (an interrupt between a write and its count leaves a frame the run does not report).
    Leaving by any other exception (a full disk: the job failed), or with no frame written, removes
    the temporary file, and an earlier ``path`` stays as it was. A KeyboardInterrupt that lands in
    the commit (flush, close, replace) has it done again from where it stopped — a replace already
    done is not done twice — and is raised once ``path`` is in place. (The command ignores every
    signal after its first, so in ``seaeye estimate`` only a first can land there.) ``committed``:
    whether ``path`` now holds this run's frames.

    (``atomic.atomic_open`` removes its file on a KeyboardInterrupt too: right for a job that either
    finishes or leaves nothing, wrong for a day's records that are whole up to the interrupt.)
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._tmp = temp_beside(self.path)
        self._f = open(self._tmp, "wb")
        self.frames = 0   # frames written
        self.size = 0     # bytes of those frames
        self._done = False
        self._replacing = False   # os.replace called (it may have moved the file when an interrupt came)
        self.committed = False    # os.replace done: ``path`` holds the frames

    def write_frame(self, text: str) -> None:
        data = text.encode("utf-8")
        self._f.write(data)
        self.size += len(data)
        self.frames += 1

    def __enter__(self) -> JsonlOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        keep = self.frames > 0 and (exc_type is None or issubclass(exc_type, KeyboardInterrupt))
        late = None
        for _ in range(3):   # (bounded: a commit that keeps being interrupted leaves the temporary file)
            try:
                self._finish(keep)
            except KeyboardInterrupt as k:   # (the commit is done again, from where it stopped)
                late = k
            if self._done:
                break
        if late is not None:
            raise late
        return False

    def _finish(self, keep: bool) -> None:
        """Commit (``keep``) or remove the temporary file; idempotent: called again after an
        interrupt it goes on from where it stopped, a replace done is not done again."""
        try:
            if not self._f.closed:
                if keep:
                    self._f.truncate(self.size)
                self._f.close()
            if keep and not self.committed:
                # (an interrupt just after the replace, before it was noted: the file is gone from
                # the temporary name, it is ``path`` now)
                if not (self._replacing and not os.path.lexists(self._tmp)):
                    self._replacing = True
                    os.replace(self._tmp, self.path)
                self.committed = True
        except KeyboardInterrupt:
            raise
        except BaseException:
            # the commit failed (a full disk at the flush, a folder made read-only): nothing is
            # committed, and no temporary file is left behind
            keep = False
            raise
        finally:
            if not keep:
                with contextlib.suppress(FileNotFoundError):
                    self._tmp.unlink()
                self._done = True
        self._done = True


def range_label(range_m: float | None, bearing_deg: float | None) -> str:
    """"2.4 km, 12.3°" (metres below 1 km); "beyond horizon" when the range is unknown."""
    b = "" if bearing_deg is None else f", {bearing_deg:.1f}°"
    if range_m is None:
        return "beyond horizon" + b
    if range_m < 1000.0:
        return f"{range_m:.0f} m{b}"
    return f"{range_m / 1000.0:.1f} km{b}"


def annotate(image: np.ndarray, result, *, frame: str = "") -> np.ndarray:
    """BGR uint8 picture of one frame with boxes, waterline points, range/bearing labels and the
    horizon used, for a person to check."""
    img = to_bgr8(image)
    h, w = img.shape[:2]
    fs = max(0.35, w / 2200)
    sh = 4  # fixed-point bits for sub-pixel drawing
    k = 1 << sh
    hz = result.horizon
    if hz is not None and getattr(hz, "found", False) and hz.curve is not None:
        u = np.arange(0, w, max(1, w // 200), dtype=float)
        pts = np.round(np.stack([u, hz.curve(u)], -1) * k).astype(np.int32)
        cv2.polylines(img, [pts], False, (0, 255, 255), 1, cv2.LINE_AA, shift=sh)
    lim = 8.0 * max(w, h)   # (cv2's fixed-point coordinates are int32)
    for rec in result.records:
        # a detector's box may be anything (the Detector protocol is public): what cannot be
        # drawn is left out, the record itself is written as it is
        box = [min(max(float(b), -lim), lim) if b is not None else math.nan for b in rec["box"]]
        if not all(math.isfinite(b) for b in box):
            continue
        x0, y0, x1, y1 = box
        edge = rec.get("waterline") == "edge"
        colour = (0, 220, 0) if edge else (0, 165, 255)
        cv2.rectangle(img, (int(round(x0 * k)), int(round(y0 * k))), (int(round(x1 * k)), int(round(y1 * k))),
                      colour, 1, cv2.LINE_AA, shift=sh)
        cu, cv_ = rec["u"], rec["v"]
        r = 4 * k
        if cu is not None and cv_ is not None and abs(cu) < lim and abs(cv_) < lim:
            cv2.line(img, (int((cu) * k) - r, int(cv_ * k)), (int(cu * k) + r, int(cv_ * k)), (0, 0, 255), 1,
                     cv2.LINE_AA, shift=sh)
            cv2.line(img, (int(cu * k), int(cv_ * k) - r), (int(cu * k), int(cv_ * k) + r), (0, 0, 255), 1,
                     cv2.LINE_AA, shift=sh)
        text = range_label(rec.get("range_m"), rec.get("rel_bearing_deg"))
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)
        tx = int(min(max(0, x0), w - tw - 2))
        ty = int(y0 - 4) if y0 - th - 6 > 0 else int(y1 + th + 4)
        cv2.rectangle(img, (tx - 1, ty - th - 2), (tx + tw + 1, ty + base), (0, 0, 0), -1)
        cv2.putText(img, text, (tx, ty), cv2.FONT_HERSHEY_SIMPLEX, fs, colour, 1, cv2.LINE_AA)
    line = (f"{frame}  attitude: {result.attitude} pitch {math.degrees(result.pitch_rad):+.2f}° "
            f"roll {math.degrees(result.roll_rad):+.2f}°  {len(result.records)} targets")
    (tw, th), base = cv2.getTextSize(line, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)
    cv2.rectangle(img, (0, h - th - base - 8), (min(w - 1, tw + 10), h - 1), (0, 0, 0), -1)
    cv2.putText(img, line, (5, h - base - 4), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
    return img
