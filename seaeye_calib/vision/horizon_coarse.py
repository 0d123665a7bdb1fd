"""Coarse stage: horizon candidates on a downscaled frame.

1. Vertical-gradient edge points (non-maximum suppressed along each column, orientation within the
   roll range), kept per polarity (sky brighter than sea, or darker: thermal images).
2. A weighted Hough transform over lines v = c + tan θ (u − u_c), |θ| ≤ max tilt, one accumulator
   per polarity; votes saturate, so a long weak edge beats a short strong one (a cloud).
3. Each peak is tracked column by column along the edge map and fitted by a robust quadratic (the
   horizon is curved), giving coverage, edge strength and straightness, plus two region cues: the
   texture above the curve against the texture below (sky is smoother than sea) and the brightness
   step between the two bands (a boundary, not a thin line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from seaeye_calib.vision.horizon_curve import TUKEY_C, PolyCurve, masked_median, median


@dataclass
class Candidate:
    polarity: int  # +1: brighter below the horizon (sea brighter than sky), −1: darker below
    curve: PolyCurve  # in coarse-image pixels
    coverage: float  # fraction of the columns the curve crosses that carry its edge
    strength: float  # median edge strength on the track, in units of the image's gradient scale
    rms: float  # RMS of the track about the quadratic (coarse px)
    quiet: float  # texture below / texture above (> 1: smooth sky over textured sea)
    step: float  # brightness step between the bands below and above (grey levels, signed)
    votes: float
    score: float = 0.0
    info: dict = field(default_factory=dict)


def _nms_v(g, t):
    """Mask of local maxima of g along each column (rows), above t."""
    m = np.zeros(g.shape, bool)
    m[1:-1] = (g[1:-1] > g[:-2]) & (g[1:-1] >= g[2:]) & (g[1:-1] > t)
    return m


def gradients(small: np.ndarray):
    g = cv2.GaussianBlur(small, (0, 0), 1.0)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) * 0.125
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) * 0.125
    return g, gx, gy


_HOUGH: dict = {}  # per (width, tilts): the Hough offsets of every column
_HOUGH_BLOCK = 16  # tilts voted at a time


class CoarseImage:
    """The coarse frame and the maps every candidate search on it shares."""

    def __init__(self, small: np.ndarray, max_tilt_deg: float):
        self.small = small
        self.g, gx, self.gy = gradients(small)
        self.scale = 1.4826 * median(np.abs(self.gy)) + 0.02
        self.tex = cv2.blur(np.abs(gx) + np.abs(self.gy), (3, 3))
        self.orient = np.abs(gx) <= np.tan(np.deg2rad(max_tilt_deg + 20.0)) * np.abs(self.gy)
        self.nms = {p: _nms_v(self.gy * p, 0.8 * self.scale) & self.orient for p in (1, -1)}
        # per polarity: the edge map (gradient at the maxima, 0 elsewhere) and the strong points
        # (a product rather than np.where, which is slow on a scattered mask: the maxima are > 0, and
        # + 0.0 turns the −0.0 of the negative gradients left out into 0.0)
        self.emap = {p: (self.gy * p) * self.nms[p] + np.float32(0.0) for p in (1, -1)}
        self.strong = {p: self.nms[p] & (self.gy * p > 1.5 * self.scale) for p in (1, -1)}
        self.emap2 = np.stack([self.emap[1], self.emap[-1]])  # (2, H, W): polarity +1, −1
        self.e2 = np.stack([self.gy, -self.gy])
        self._cum = None
        self._points = {}

    def hough_offsets(self, tans, n_c=None, block=None):
        """round(tanθ_k (uc − u)) (n_θ, W) as intp, for the Hough transform (cached per size); with
        ``n_c`` and ``block``, plus c_off = H (the offset of c = 0) and (k mod block)·n_c (the row
        of θ_k in its block of the accumulator)."""
        h, w = self.g.shape
        key = (w, len(tans), float(tans[0]), float(tans[-1]), h, n_c, block)
        if key not in _HOUGH:
            if len(_HOUGH) >= 16:
                _HOUGH.clear()
            T = np.rint(np.multiply.outer(tans, 0.5 * (w - 1) - np.arange(w))).astype(np.intp)
            if n_c is not None:
                T += h + (np.arange(len(tans)) % block * n_c)[:, None]
            _HOUGH[key] = T
        return _HOUGH[key]

    def points(self, pol):
        """(v, u, weight) of the strong edge points of polarity ``pol``, row by row (cached); the
        weight is the gradient in units of the frame's gradient scale, at most 5."""
        if pol not in self._points:
            vs, us = np.nonzero(self.strong[pol])
            self._points[pol] = (vs, us, np.minimum(self.gy[vs, us] * pol / self.scale, 5.0))
        return self._points[pol]

    def band_means(self, v_top, n_rows: int):
        """Means of g and of tex over rows v_top … v_top + n_rows − 1 (rows clipped to the frame, as
        indexing with clipped rows would) at every other column: v_top (C, ⌈W/2⌉) int → two
        (C, ⌈W/2⌉) arrays. From column-wise cumulative sums (float64)."""
        h = self.g.shape[0]
        if self._cum is None:
            gt = np.stack([self.g[:, ::2], self.tex[:, ::2]]).astype(np.float64)  # (2, H, W/2)
            cum = np.zeros((2, h + 1, gt.shape[2]))
            np.cumsum(gt, axis=1, out=cum[:, 1:])
            self._cum = (cum, gt[:, 0], gt[:, h - 1])
        cum, first, last = self._cum
        lo, hi = v_top, v_top + (n_rows - 1)
        a, b = np.clip(lo, 0, h), np.clip(hi, -1, h - 1)
        cols = np.arange(v_top.shape[1])[None]
        inner = np.where(b >= a, cum[:, np.maximum(b, a - 1) + 1, cols] - cum[:, a, cols], 0.0)
        n0 = np.clip(-lo, 0, n_rows)  # rows above the frame: row 0 again
        n1 = np.clip(hi - (h - 1), 0, n_rows)  # rows below it: the last row again
        tot = inner + n0 * first[:, None] + n1 * last[:, None]
        return tot[0] / n_rows, tot[1] / n_rows

    def has_edges_in(self, band, min_frac: float = 0.1) -> bool:
        """Whether ``band`` = (v_min(u), v_max(u)) holds as many strong edge points as a candidate
        search needs (``find_candidates`` asks for 0.1 W of them)."""
        h, w = self.gy.shape
        inb = _in_band(h, band)
        return any(np.count_nonzero(self.strong[p] & inb) >= min_frac * w for p in (1, -1))


def _in_band(h, band):
    """(H, W) mask of the rows inside ``band`` = (v_min(u), v_max(u))."""
    vv = np.arange(h, dtype=float)[:, None]
    return (vv >= band[0][None]) & (vv <= band[1][None])


def find_candidates(small, *, max_tilt_deg: float = 22.0, n_peaks: int = 8,
                    band: tuple[np.ndarray, np.ndarray] | None = None) -> list[Candidate]:
    """Candidates (best first by ``score``) in the coarse grey image ``small`` (float32 array, or a
    ``CoarseImage`` to reuse its maps).

    ``band`` = (v_min(u), v_max(u)) per coarse column restricts the search (camera, prior, or the
    region above an edge already found).
    """
    ci_ = small if isinstance(small, CoarseImage) else CoarseImage(small, max_tilt_deg)
    h, w = ci_.small.shape
    uc = 0.5 * (w - 1)
    n_theta = int(np.ceil(2 * np.tan(np.deg2rad(max_tilt_deg)) * w / 4.0)) | 1  # 2 px at the ends
    tans = np.linspace(-np.tan(np.deg2rad(max_tilt_deg)), np.tan(np.deg2rad(max_tilt_deg)), n_theta)
    c_off = h  # offsets c from −h … 2h
    n_c = 3 * h
    # every line through the frame has its offset inside the accumulator unless the frame is very wide
    always_in = np.tan(np.deg2rad(max_tilt_deg)) * (uc + 1.0) < h - 1
    inband = None
    lines, pols, votes_l = [], [], []
    emaps = {}
    for pol in (1, -1):
        vs, us, wt = ci_.points(pol)  # the strong edge points, row by row
        if band is not None:
            sel = (vs >= band[0][us]) & (vs <= band[1][us])
            vs, us, wt = vs[sel], us[sel], wt[sel]
        if vs.size < 0.1 * w:
            continue
        if vs.size > 8 * w:  # the strongest points are enough
            keep = np.argpartition(-wt, 8 * w)[:8 * w]
            vs, us, wt = vs[keep], us[keep], wt[keep]
        # accumulator index k·n_c + c_off + v + round(tanθ_k (uc − u)) of each point on each line
        # (v is an integer: the same as rounding v − tanθ_k (u − uc) but for exact half-way ties)
        if always_in:  # in blocks of θ that stay in the cache
            kb = _HOUGH_BLOCK
            T = ci_.hough_offsets(tans, n_c, kb)  # + c_off + (k mod kb)·n_c
            acc = np.empty(n_theta * n_c)
            wt_b = np.tile(wt, kb)
            for k0 in range(0, n_theta, kb):
                k1 = min(k0 + kb, n_theta)
                cc = T[k0:k1, us]
                cc += vs
                acc[k0 * n_c:k1 * n_c] = np.bincount(cc.ravel(), wt_b[:cc.size], minlength=(k1 - k0) * n_c)
        else:
            cc = ci_.hough_offsets(tans)[:, us]
            cc += (vs + c_off)[None]
            ok = (cc >= 0) & (cc < n_c)
            cc += (np.arange(n_theta) * n_c)[:, None]
            acc = np.bincount(cc[ok], np.broadcast_to(wt, cc.shape)[ok], minlength=n_theta * n_c)
        acc = cv2.GaussianBlur(acc.reshape(n_theta, n_c).astype(np.float32), (3, 3), 0.7)
        emap = ci_.emap[pol]
        if band is not None:
            if inband is None:
                inband = _in_band(h, band)
            emap = emap * inband  # (emap ≥ 0)
        emaps[pol] = emap
        for _ in range(n_peaks):
            k, ci0 = np.unravel_index(int(np.argmax(acc)), acc.shape)
            votes = float(acc[k, ci0])
            if votes < 0.08 * w:
                break
            acc[max(0, k - 2):k + 3, max(0, ci0 - 2):ci0 + 3] = 0.0
            lines.append((ci0 - c_off, tans[k] * uc))  # v = c + tanθ (u − uc), x = (u − uc) / uc
            pols.append(pol)
            votes_l.append(votes)
    if not lines:
        return []
    cands = _track_all(np.array(lines), np.array(pols), np.array(votes_l), emaps, ci_)
    cands = _dedupe(cands, w)
    for c in cands:
        c.score = candidate_score(c)
    cands.sort(key=lambda c: -c.score)
    return cands


def _irls_quadratic(x, v, w0, n_iter=6, min_scale=0.3):
    """Batched robust quadratic fits: x (W,), v and prior weights w0 (C, W) → coeffs (C, 3), residuals."""
    A = np.stack([x * x, x, np.ones_like(x)], -1)  # (W, 3)
    P = np.stack([x ** 4, x ** 3, x * x, x, np.ones_like(x)], -1)  # (W, 5): the normal matrix is Hankel
    mask = w0 > 0
    # the scale is the median of |r| over the points with a prior weight (the same points each time)
    n_m = np.count_nonzero(mask, 1)
    rows = np.arange(len(v))
    lo, hi = np.maximum((n_m - 1) // 2, 0), np.maximum(n_m // 2, 0)
    none = n_m == 0
    out = np.where(mask, 0.0, np.inf)  # added to |r|: the points left out sort last
    w = w0
    c = sc = None
    for it in range(n_iter):
        N = (w @ P)[:, _HANKEL3] + _REG3  # Σ w Aᵀ A + 1e-9 I from the moments Σ w x⁴ … Σ w
        c = np.linalg.solve(N, ((w * v) @ A)[..., None])[..., 0]
        r = v - c @ A.T
        b = np.abs(r)
        b += out
        b.sort(axis=1)
        med = 0.5 * (b[rows, lo] + b[rows, hi])
        med[none] = 1e3
        sc = np.maximum(1.4826 * med, min_scale)
        t = r / (TUKEY_C * sc[:, None])
        t *= t
        np.subtract(1.0, t, out=t)
        np.maximum(t, 0.0, out=t)
        t *= t
        w = w0 * t
    return c, v - c @ A.T, sc


_HANKEL3 = np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4]])
_REG3 = 1e-9 * np.eye(3)


def _track_all(lines, pols, votes, emaps, ci_: CoarseImage, tols=(3, 2)):
    """Track every Hough line along its edge map and fit robust quadratics, all at once."""
    gy, scale = ci_.gy, ci_.scale
    h, w = gy.shape
    C = len(lines)
    u = np.arange(w, dtype=float)
    uc = 0.5 * (w - 1)
    x = (u - uc) / uc
    coef = np.stack([np.zeros(C), lines[:, 1], lines[:, 0]], -1).astype(float)  # (C, 3): x², x, 1
    if all(emaps.get(p) is ci_.emap[p] for p in (1, -1)):
        emap = ci_.emap2
    else:
        emap = np.stack([emaps.get(1, np.zeros_like(gy)), emaps.get(-1, np.zeros_like(gy))])  # (2, H, W)
    e_flat, emap_flat = ci_.e2.reshape(-1), emap.reshape(-1)
    ci = (pols < 0).astype(np.intp)[:, None]
    col0 = ci * (h * w) + np.arange(w)[None]  # (C, W) flat index of row 0 in each candidate's map
    basis = np.stack([x * x, x, np.ones_like(x)])
    for tol in tols:
        vc = coef @ basis
        inside = (vc >= 1) & (vc <= h - 2)
        base = np.round(vc).astype(np.intp)
        rows = base[:, None, :] + np.arange(-tol, tol + 1)[None, :, None]
        np.clip(rows, 1, h - 2, out=rows)
        vals = emap_flat.take(rows * w + col0[:, None, :])  # (C, 2tol+1, W)
        j = np.argmax(vals, axis=1)
        s = vals.max(axis=1)
        r0 = np.clip(base + (j - tol), 1, h - 2)
        i0 = r0 * w + col0
        em, e0, ep = e_flat.take(i0 - w), e_flat.take(i0), e_flat.take(i0 + w)
        den = em - 2 * e0 + ep
        off = np.where(den < 0, 0.5 * (em - ep) / np.where(den < 0, den, -1), 0.0)
        vt = r0 + np.clip(off, -0.5, 0.5)
        good = inside & (s > 0)
        w0 = np.where(good, np.minimum(s / scale, 5.0), 0.0)
        w0[good.sum(1) < 8] = 0.0
        coef, res, sc = _irls_quadratic(x, vt, w0)
    vc = coef @ basis
    inside = (vc >= 1) & (vc <= h - 2)
    inl = good & (np.abs(res) < np.maximum(1.5, 0.0)) & (np.abs(res) <= 3 * sc[:, None])
    n_in = np.maximum(inside.sum(1), 1)
    cov = (inl & inside).sum(1) / n_in
    strength = masked_median(s, inl) / scale
    rms = np.sqrt(np.sum(np.where(inl, res * res, 0.0), 1) / np.maximum(inl.sum(1), 1))
    rms[inl.sum(1) == 0] = np.nan
    # region cues in bands above and below each curve (every other column the curve crosses)
    B = max(4, int(0.06 * h))
    cs = np.arange(0, w, 2)
    va = np.round(vc[:, cs]).astype(int)
    ga, ta = ci_.band_means(va - 1 - B, B)  # rows va − 2 − (B − 1) … va − 2
    gb, tb = ci_.band_means(va + 2, B)  # rows va + 2 … va + 1 + B
    ins = inside[:, cs]
    steps, tam, tbm = masked_median(gb - ga, ins), masked_median(ta, ins), masked_median(tb, ins)
    usable = (good.sum(1) >= 8) & ins.any(1) & (np.count_nonzero(inside, 1) >= 0.25 * w)
    quiet = (tbm + 0.2 * scale) / (tam + 0.2 * scale)
    strength, rms = np.nan_to_num(strength), np.nan_to_num(rms, nan=9.9)
    return [Candidate(polarity=int(pols[k]), curve=PolyCurve(coef[k], uc, uc), coverage=float(cov[k]),
                      strength=float(strength[k]), rms=float(rms[k]), quiet=float(quiet[k]), step=float(steps[k]),
                      votes=float(votes[k]), info={"inliers": inl[k]}) for k in np.flatnonzero(usable)]


def _dedupe(cands, w):
    """Drop candidates that follow the same curve as a better-covered one (same polarity)."""
    if len(cands) < 2:
        return list(cands)
    u = np.linspace(0, w - 1, 32)
    order = sorted(range(len(cands)), key=lambda i: -cands[i].coverage * min(cands[i].strength, 6))
    V = np.array([cands[i].curve(u) for i in order])  # (C, 32)
    pol = np.array([cands[i].polarity for i in order])
    same = (np.median(np.abs(V[:, None] - V[None]), axis=2) < 1.5) & (pol[:, None] == pol[None])
    kept: list[int] = []
    for j in range(len(order)):
        if not any(same[k, j] for k in kept):
            kept.append(j)
    return [cands[order[j]] for j in kept]


def candidate_score(c: Candidate) -> float:
    """Coarse plausibility of a candidate as the sea horizon (larger is better)."""
    straight = 1.0 / (1.0 + (c.rms / 0.6) ** 2)
    quiet = float(np.clip(c.quiet, 0.5, 3.0)) ** 0.7
    boundary = 1.0 if c.step * c.polarity > 0 else 0.5
    return c.coverage ** 2 * min(c.strength, 6.0) * straight * quiet * boundary



def sea_texture_above(ci: CoarseImage, curve: PolyCurve, band_frac: float = 0.05):
    """How much of the sea's fine texture continues just above ``curve`` (coarse pixels).

    Returns (ratio, contrast): ratio = (T_above − T_floor) / (T_below − T_floor), medians over the
    columns, with T = |I − blur(I)| averaged along rows and T_floor its value in the quietest rows
    of the frame (sensor noise); contrast = (T_below − T_floor) / T_floor says whether the sea below
    carries texture at all (the ratio means little when it does not). About 0 for the sea horizon
    (smooth sky over textured sea), about 1 for an edge inside the sea (a foam or surf line).
    """
    if not hasattr(ci, "_hp"):
        ci._hp = cv2.blur(np.abs(ci.small - cv2.GaussianBlur(ci.small, (0, 0), 1.2)), (9, 3))
    T = ci._hp
    h, w = T.shape
    B = max(3, int(round(band_frac * h)))
    GAP = 5  # rows left out beside the curve: the edge itself is not texture
    cols = np.arange(0, w, 2)
    vc = np.round(curve(cols.astype(float))).astype(int)
    inside = (vc - GAP - B >= 0) & (vc + GAP + B <= h - 1)
    if np.count_nonzero(inside) < 0.2 * len(cols):
        return np.nan, 0.0
    cols, vc = cols[inside], vc[inside]
    ta = float(median(T[vc[None] - GAP - np.arange(B)[:, None], cols[None]].mean(0)))
    tb = float(median(T[vc[None] + GAP + np.arange(B)[:, None], cols[None]].mean(0)))
    floor = max(float(np.percentile(T.mean(1), 10)), 1e-3)
    return (ta - floor) / max(tb - floor, 1e-3), (tb - floor) / floor
