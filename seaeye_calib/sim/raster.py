"""Exact sample rasterisation of polygons, polygon clipping, and analytic edge coverage.

Anti-aliasing of the vessels is by supersampling: each image pixel holds S×S samples, a sample is
inside a polygon when its centre is (even–odd rule, half-open on edges, so that shared edges are
counted once), and a pixel's value is the mean of its samples. Unlike OpenCV's ``fillPoly``, which
fills spans inclusively and so grows every polygon by half a sample, this rule is unbiased: a
straight edge's coverage is right to ±1/(2S) px.

Coordinates: pixel (u, v) has its centre at integers (OpenCV/mrcal). In a supersampled region whose
top-left pixel is (u0, v0), sample (j, i) has its centre at u = u0 − 0.5 + (i + 0.5)/S,
v = v0 − 0.5 + (j + 0.5)/S; ``to_samples`` maps pixel coordinates to sample coordinates in which
sample centres are at (i + 0.5, j + 0.5).
"""

from __future__ import annotations

import numpy as np


def to_samples(q_px: np.ndarray, u0: int, v0: int, S: int) -> np.ndarray:
    """Pixel coordinates → sample coordinates of a region with top-left pixel (u0, v0)."""
    return np.stack([(q_px[..., 0] - u0 + 0.5) * S, (q_px[..., 1] - v0 + 0.5) * S], axis=-1)


def polygon_mask(poly: np.ndarray, shape: tuple[int, int]):
    """Samples of a (hs, ws) grid whose centres lie inside a simple polygon (sample coordinates).

    Returns (mask, j0, i0): a boolean array covering the polygon's bounding rows/columns clipped to
    the grid, and its offset; (None, 0, 0) when no sample is inside.
    """
    hs, ws = shape
    x = np.asarray(poly[:, 0], float)
    y = np.asarray(poly[:, 1], float)
    if len(x) < 3 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return None, 0, 0
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    ymin, ymax = np.minimum(y, y2), np.maximum(y, y2)
    # rows j with ymin <= j + 0.5 < ymax
    ja = np.clip(np.ceil(ymin - 0.5), 0, hs).astype(np.int64)
    jb = np.clip(np.ceil(ymax - 0.5), 0, hs).astype(np.int64)
    cnt = np.where(y2 != y, jb - ja, 0)
    cnt = np.maximum(cnt, 0)
    total = int(cnt.sum())
    if total == 0:
        return None, 0, 0
    j0 = int(ja[cnt > 0].min())
    j1 = int(jb[cnt > 0].max())
    i0 = int(np.clip(np.floor(x.min()), 0, ws))
    i1 = int(np.clip(np.ceil(x.max()) + 1, 0, ws))
    if i1 <= i0:
        return None, 0, 0
    e = np.repeat(np.arange(len(x)), cnt)
    start = np.cumsum(cnt) - cnt
    row = ja[e] + (np.arange(total) - np.repeat(start, cnt))
    yc = row + 0.5
    X = x[e] + (yc - y[e]) * (x2[e] - x[e]) / (y2[e] - y[e])
    idx = np.clip(np.ceil(X - 0.5).astype(np.int64), i0, i1) - i0
    w = i1 - i0 + 1
    diff = np.bincount((row - j0) * w + idx, minlength=(j1 - j0) * w).reshape(j1 - j0, w)
    mask = (np.cumsum(diff, axis=1)[:, : w - 1] & 1).astype(bool)
    if not mask.any():
        return None, 0, 0
    return mask, j0, i0


def polygon_labels(polys: list[np.ndarray], shape: tuple[int, int], max_cells: int = 1_000_000) -> np.ndarray:
    """Painter's-order label of every sample: k + 1 for the last polygon k covering it, 0 for none.

    Same inside rule as ``polygon_mask``; all polygons are scanned in one vectorised pass when
    len(polys) × hs × ws is below ``max_cells`` (small regions: far vessels), else one by one.
    """
    hs, ws = shape
    F = len(polys)
    label = np.zeros((hs, ws), np.int16)
    if F == 0:
        return label
    if F * hs * (ws + 1) > max_cells:
        for k, poly in enumerate(polys):
            mask, j0, i0 = polygon_mask(poly, shape)
            if mask is not None:
                label[j0:j0 + mask.shape[0], i0:i0 + mask.shape[1]][mask] = k + 1
        return label
    x = np.concatenate([np.asarray(p[:, 0], float) for p in polys])
    y = np.concatenate([np.asarray(p[:, 1], float) for p in polys])
    face = np.repeat(np.arange(F), [len(p) for p in polys])
    nxt = np.arange(len(x)) + 1
    ends = np.cumsum([len(p) for p in polys]) - 1
    nxt[ends] = ends - np.array([len(p) for p in polys]) + 1
    x2, y2 = x[nxt], y[nxt]
    ymin, ymax = np.minimum(y, y2), np.maximum(y, y2)
    ja = np.clip(np.ceil(ymin - 0.5), 0, hs).astype(np.int64)
    jb = np.clip(np.ceil(ymax - 0.5), 0, hs).astype(np.int64)
    cnt = np.maximum(np.where(y2 != y, jb - ja, 0), 0)
    total = int(cnt.sum())
    if total == 0:
        return label
    e = np.repeat(np.arange(len(x)), cnt)
    row = ja[e] + (np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    X = x[e] + (row + 0.5 - y[e]) * (x2[e] - x[e]) / (y2[e] - y[e])
    idx = np.clip(np.ceil(X - 0.5).astype(np.int64), 0, ws)
    flat = (face[e] * hs + row) * (ws + 1) + idx
    diff = np.bincount(flat, minlength=F * hs * (ws + 1)).astype(np.int8).reshape(F, hs, ws + 1)
    inside = (np.cumsum(diff, axis=2, dtype=np.int8)[:, :, :ws] & 1).astype(bool)
    return (inside * np.arange(1, F + 1, dtype=np.int16)[:, None, None]).max(axis=0)


def clip_polygon_rect(poly: np.ndarray, xmin: float, xmax: float, ymin: float, ymax: float) -> np.ndarray:
    """Sutherland–Hodgman clipping of a polygon (n, 2) to an axis-aligned rectangle."""
    out = np.asarray(poly, float)
    for axis, bound, keep_less in ((0, xmax, True), (0, xmin, False), (1, ymax, True), (1, ymin, False)):
        if len(out) == 0:
            break
        a = out
        b = np.roll(out, -1, axis=0)
        ina = a[:, axis] <= bound if keep_less else a[:, axis] >= bound
        inb = b[:, axis] <= bound if keep_less else b[:, axis] >= bound
        res = []
        for k in range(len(a)):
            if ina[k]:
                res.append(a[k])
            if ina[k] != inb[k]:
                t = (bound - a[k, axis]) / (b[k, axis] - a[k, axis])
                res.append(a[k] + t * (b[k] - a[k]))
        out = np.asarray(res, float).reshape(-1, 2)
    return out


def densify(poly: np.ndarray, max_step: np.ndarray | float) -> np.ndarray:
    """Closed polygon with each edge split into pieces no longer than ``max_step`` (same units)."""
    a = np.asarray(poly, float)
    b = np.roll(a, -1, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / max_step).astype(int))
    t = np.concatenate([np.arange(k) / k for k in n])
    e = np.repeat(np.arange(len(a)), n)
    return a[e] + t[:, None] * (b[e] - a[e])


def edge_coverage(d_px: np.ndarray, n_u: np.ndarray, n_v: np.ndarray) -> np.ndarray:
    """Area of a unit pixel on the positive side of a straight edge (exact box filter).

    ``d_px`` is the signed distance (px) from the pixel centre to the edge, positive when the centre
    is on the covered side; (n_u, n_v) is the edge's unit normal. With a = min(|n_u|, |n_v|),
    b = max(...), p = (a + b)/2, q = (b − a)/2 the area is 0 for d ≤ −p, (d + p)²/(2ab) up to −q,
    ½ + d/b up to q, 1 − (p − d)²/(2ab) up to p, and 1 beyond.
    """
    au, av = np.abs(n_u), np.abs(n_v)
    a = np.minimum(au, av)
    b = np.maximum(np.maximum(au, av), 1e-12)
    p, q = 0.5 * (a + b), 0.5 * (b - a)
    d = d_px
    lin = 0.5 + d / b
    a_safe = np.maximum(a, 1e-9)
    lo = (d + p) ** 2 / (2.0 * a_safe * b)
    hi = 1.0 - (p - d) ** 2 / (2.0 * a_safe * b)
    out = np.where(d <= -q, lo, np.where(d >= q, hi, lin))
    out = np.where(d <= -p, 0.0, np.where(d >= p, 1.0, out))
    return np.where(a < 1e-6, np.clip(lin, 0.0, 1.0), out)
