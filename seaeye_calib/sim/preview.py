"""Contact sheet of a simulated dataset: a few frames with their truth drawn over them.

Yellow: the true horizon (sampled points joined). Green box: a target whose waterline point is
visible; orange: drawn but not visible (hull-down, occluded, or its waterline outside the image).
Red cross: the truth waterline pixel, labelled with vessel id and range.
"""

from __future__ import annotations

import cv2
import numpy as np

_SHIFT = 4  # sub-pixel bits for OpenCV drawing


def _pt(u, v, s):
    return (int(round(u * s * (1 << _SHIFT))), int(round(v * s * (1 << _SHIFT))))


def annotate(img_bgr: np.ndarray, frame_truth: dict, scale: float) -> np.ndarray:
    """A scaled copy of a frame with its truth (one entry of truth.json ``frames``) drawn on it."""
    h, w = img_bgr.shape[:2]
    out = cv2.resize(img_bgr, (int(round(w * scale)), int(round(h * scale))), interpolation=cv2.INTER_AREA)
    hz = frame_truth["horizon"]
    # pixel centres move under scaling: u' = (u + 0.5)·s − 0.5
    m = lambda x: (x + 0.5) * scale - 0.5
    if len(hz) >= 2:
        pts = np.array([_pt(m(u), m(v), 1.0) for u, v in hz], np.int32)
        cv2.polylines(out, [pts], False, (0, 230, 255), 1, cv2.LINE_AA, _SHIFT)
    for t in frame_truth["targets"]:
        if t["box"] is not None:
            x0, y0, x1, y1 = t["box"]
            col = (60, 220, 60) if t["visible"] else (0, 150, 255)
            cv2.rectangle(out, _pt(m(x0), m(y0), 1.0), _pt(m(x1), m(y1), 1.0), col, 1, cv2.LINE_AA, _SHIFT)
        if t["u"] is not None and t["visible"]:
            u, v = m(t["u"]), m(t["v"])
            for du, dv in ((3, 0), (0, 3)):
                cv2.line(out, _pt(u - du, v - dv, 1.0), _pt(u + du, v + dv, 1.0), (40, 40, 255), 1, cv2.LINE_AA, _SHIFT)
            cv2.putText(out, f"{t['vessel_id']}:{t['range_m'] / 1000:.1f}km", (int(u) + 4, int(v) + 12),
                        cv2.FONT_HERSHEY_PLAIN, 0.8, (40, 40, 255), 1, cv2.LINE_AA)
    label = f"{frame_truth['file']}  {frame_truth['time_utc']}  pitch {frame_truth['pitch_deg']:+.2f}  " \
            f"roll {frame_truth['roll_deg']:+.2f}{'' if frame_truth.get('horizon_visible', True) else '  (no horizon)'}"
    cv2.rectangle(out, (0, 0), (out.shape[1], 16), (0, 0, 0), -1)
    cv2.putText(out, label, (4, 12), cv2.FONT_HERSHEY_PLAIN, 0.9, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def contact_sheet(images: list[np.ndarray], frames_truth: list[dict], *, columns: int = 2,
                  tile_width: int = 704) -> np.ndarray:
    """Tiles of annotated frames, ``columns`` wide."""
    h, w = images[0].shape[:2]
    scale = min(1.0, tile_width / w)
    tiles = [annotate(im, ft, scale) for im, ft in zip(images, frames_truth)]
    th, tw = tiles[0].shape[:2]
    rows = (len(tiles) + columns - 1) // columns
    sheet = np.full((rows * (th + 4) + 4, columns * (tw + 4) + 4, 3), 32, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[4 + r * (th + 4):4 + r * (th + 4) + th, 4 + c * (tw + 4):4 + c * (tw + 4) + tw] = t
    return sheet


def preview_indices(n_frames: int, n: int = 6) -> list[int]:
    """Evenly spread frame indices for the contact sheet."""
    return sorted(set(np.linspace(0, n_frames - 1, min(n, n_frames)).round().astype(int).tolist()))
