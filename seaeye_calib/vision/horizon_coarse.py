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

from seaeye_calib.vision.horizon_curve import TUKEY_C, PolyCurve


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


class CoarseImage:
    """The coarse frame and the maps every candidate search on it shares."""

    def __init__(self, small: np.ndarray, max_tilt_deg: float):
        self.small = small
        self.g, gx, self.gy = gradients(small)
        self.scale = 1.4826 * float(np.median(np.abs(self.gy))) + 0.02
        self.tex = cv2.blur(np.abs(gx) + np.abs(self.gy), (3, 3))
        self.orient = np.abs(gx) <= np.tan(np.deg2rad(max_tilt_deg + 20.0)) * np.abs(self.gy)
        self.nms = {p: _nms_v(self.gy * p, 0.8 * self.scale) & self.orient for p in (1, -1)}

    def has_edges_in(self, band, min_frac: float = 0.1) -> bool:
        """Whether ``band`` = (v_min(u), v_max(u)) holds as many strong edge points as a candidate
        search needs (``find_candidates`` asks for 0.1 W of them)."""
        h, w = self.gy.shape
        vv = np.arange(h)[:, None]
        inb = (vv >= band[0][None]) & (vv <= band[1][None])
        strong = np.abs(self.gy) > 1.5 * self.scale
        return any(np.count_nonzero(self.nms[p] & strong & inb) >= min_frac * w for p in (1, -1))


def find_candidates(small, *, max_tilt_deg: float = 22.0, n_peaks: int = 8,
                    band: tuple[np.ndarray, np.ndarray] | None = None) -> list[Candidate]:
    """Candidates (best first by ``score``) in the coarse grey image ``small`` (float32 array, or a
    ``CoarseImage`` to reuse its maps).

    ``band`` = (v_min(u), v_max(u)) per coarse column restricts the search (camera, prior, or the
    region above an edge already found).
    """
    ci_ = small if isinstance(small, CoarseImage) else CoarseImage(small, max_tilt_deg)
    h, w = ci_.small.shape
    g, gy, scale, tex, orient = ci_.g, ci_.gy, ci_.scale, ci_.tex, ci_.orient
    uc = 0.5 * (w - 1)
    n_theta = int(np.ceil(2 * np.tan(np.deg2rad(max_tilt_deg)) * w / 4.0)) | 1  # 2 px at the ends
    tans = np.linspace(-np.tan(np.deg2rad(max_tilt_deg)), np.tan(np.deg2rad(max_tilt_deg)), n_theta)
    c_off = h  # offsets c from −h … 2h
    n_c = 3 * h
    inband = None
    if band is not None:
        vv = np.arange(h)[:, None]
        inband = (vv >= band[0][None]) & (vv <= band[1][None])
    lines, pols, votes_l = [], [], []
    emaps = {}
    for pol in (1, -1):
        e = gy * pol
        m = ci_.nms[pol] & (e > 1.5 * scale)
        if inband is not None:
            m &= inband
        vs, us = np.nonzero(m)
        if vs.size < 0.1 * w:
            continue
        wt = np.minimum(e[vs, us] / scale, 5.0)
        if vs.size > 8 * w:  # the strongest points are enough
            keep = np.argpartition(-wt, 8 * w)[:8 * w]
            vs, us, wt = vs[keep], us[keep], wt[keep]
        cc = vs[None, :] - tans[:, None] * (us[None, :] - uc)
        ci = np.round(cc).astype(np.intp) + c_off
        ok = (ci >= 0) & (ci < n_c)
        idx = (np.arange(n_theta)[:, None] * n_c + ci)[ok]
        acc = np.bincount(idx, np.broadcast_to(wt, ci.shape)[ok], minlength=n_theta * n_c).reshape(n_theta, n_c)
        acc = cv2.GaussianBlur(acc.astype(np.float32), (3, 3), 0.7)
        emap = np.where(ci_.nms[pol], e, 0.0).astype(np.float32)
        if inband is not None:
            emap[~inband] = 0.0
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
    cands = _track_all(np.array(lines), np.array(pols), np.array(votes_l), emaps, gy, g, tex, scale)
    cands = _dedupe(cands, w)
    for c in cands:
        c.score = candidate_score(c)
    cands.sort(key=lambda c: -c.score)
    return cands


def masked_median(a, mask):
    """Median along the last axis of the entries where ``mask``; NaN for a row with none."""
    b = np.sort(np.where(mask, a, np.inf), axis=-1)
    n = mask.sum(-1)
    lo = np.take_along_axis(b, np.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(b, np.maximum(n // 2, 0)[..., None], -1)[..., 0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def _irls_quadratic(x, v, w0, n_iter=6, min_scale=0.3):
    """Batched robust quadratic fits: x (W,), v and prior weights w0 (C, W) → coeffs (C, 3), residuals."""
    A = np.stack([x * x, x, np.ones_like(x)], -1)  # (W, 3)
    w = w0.copy()
    c = None
    for it in range(n_iter):
        M = (A[None] * w[..., None]).transpose(0, 2, 1)  # (C, 3, W)
        c = np.linalg.solve(M @ A[None] + 1e-9 * np.eye(3)[None], (M @ v[..., None]))[..., 0]
        r = v - c @ A.T
        sc = np.maximum(1.4826 * np.nan_to_num(masked_median(np.abs(r), w0 > 0), nan=1e3), min_scale)
        t = r / (TUKEY_C * sc[:, None])
        w = w0 * np.clip(1 - t * t, 0, None) ** 2
    return c, v - c @ A.T, sc


def _track_all(lines, pols, votes, emaps, gy, g, tex, scale, tols=(3, 2)):
    """Track every Hough line along its edge map and fit robust quadratics, all at once."""
    h, w = gy.shape
    C = len(lines)
    u = np.arange(w, dtype=float)
    uc = 0.5 * (w - 1)
    x = (u - uc) / uc
    coef = np.stack([np.zeros(C), lines[:, 1], lines[:, 0]], -1).astype(float)  # (C, 3): x², x, 1
    emap = np.stack([emaps.get(1, np.zeros_like(gy)), emaps.get(-1, np.zeros_like(gy))])  # (2, H, W)
    e = np.stack([gy, -gy])
    ci = (pols < 0).astype(np.intp)[:, None]
    cols = np.arange(w)[None]
    for tol in tols:
        vc = coef @ np.stack([x * x, x, np.ones_like(x)])
        inside = (vc >= 1) & (vc <= h - 2)
        rows = np.clip(np.round(vc)[:, None, :] + np.arange(-tol, tol + 1)[None, :, None], 1, h - 2).astype(np.intp)
        vals = emap[ci[:, :, None], rows, cols[:, None, :]]  # (C, 2tol+1, W)
        j = np.argmax(vals, axis=1)
        s = np.take_along_axis(vals, j[:, None], 1)[:, 0]
        r0 = np.take_along_axis(rows, j[:, None], 1)[:, 0]
        em, e0, ep = e[ci, r0 - 1, cols], e[ci, r0, cols], e[ci, r0 + 1, cols]
        den = em - 2 * e0 + ep
        off = np.where(den < 0, 0.5 * (em - ep) / np.where(den < 0, den, -1), 0.0)
        vt = r0 + np.clip(off, -0.5, 0.5)
        good = inside & (s > 0)
        w0 = np.where(good, np.minimum(s / scale, 5.0), 0.0)
        w0[good.sum(1) < 8] = 0.0
        coef, res, sc = _irls_quadratic(x, vt, w0)
    vc = coef @ np.stack([x * x, x, np.ones_like(x)])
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
    ra = np.clip(va[:, None] - 2 - np.arange(B)[None, :, None], 0, h - 1)
    rb = np.clip(va[:, None] + 2 + np.arange(B)[None, :, None], 0, h - 1)
    ga, gb = g[ra, cs[None, None]].mean(1), g[rb, cs[None, None]].mean(1)
    ta, tb = tex[ra, cs[None, None]].mean(1), tex[rb, cs[None, None]].mean(1)
    ins = inside[:, cs]
    steps, tam, tbm = masked_median(gb - ga, ins), masked_median(ta, ins), masked_median(tb, ins)
    out = []
    for k in range(C):
        if good[k].sum() < 8 or not np.any(ins[k]) or np.count_nonzero(inside[k]) < 0.25 * w:
            continue
        step = float(steps[k])
        quiet = float((tbm[k] + 0.2 * scale) / (tam[k] + 0.2 * scale))
        out.append(Candidate(polarity=int(pols[k]), curve=PolyCurve(coef[k], uc, uc), coverage=float(cov[k]),
                             strength=float(np.nan_to_num(strength[k])), rms=float(np.nan_to_num(rms[k], nan=9.9)),
                             quiet=quiet, step=step, votes=float(votes[k]), info={"inliers": inl[k]}))
    return out


def _dedupe(cands, w):
    """Drop candidates that follow the same curve as a better-covered one (same polarity)."""
    u = np.linspace(0, w - 1, 32)
    out: list[Candidate] = []
    for c in sorted(cands, key=lambda c: -c.coverage * min(c.strength, 6)):
        if any(o.polarity == c.polarity and np.median(np.abs(o.curve(u) - c.curve(u))) < 1.5 for o in out):
            continue
        out.append(c)
    return out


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
    ta = float(np.median(T[vc[None] - GAP - np.arange(B)[:, None], cols[None]].mean(0)))
    tb = float(np.median(T[vc[None] + GAP + np.arange(B)[:, None], cols[None]].mean(0)))
    floor = max(float(np.percentile(T.mean(1), 10)), 1e-3)
    return (ta - floor) / max(tb - floor, 1e-3), (tb - floor) / floor
