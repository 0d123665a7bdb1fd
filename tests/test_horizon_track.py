"""The tracked horizon's jitted arithmetic (vision/horizon_track.py) against numpy references:
``horizon_curve.fit_poly`` and ``masked_median``, ``horizon_fine.initial_offsets``, the fine stage
``detect_horizon`` runs (``vision.horizon._fine_stage``), and a plain numpy statement of the
"topmost edge" rule (below) with ``fit_poly`` for the line. Agreement is to float rounding."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

import seaeye_calib  # noqa: F401  (float64 JAX)
from seaeye_calib import sim
from seaeye_calib.vision import horizon as H
from seaeye_calib.vision import horizon_track as HT
from seaeye_calib.vision.horizon_curve import PolyCurve, fit_poly, masked_median
from seaeye_calib.vision.horizon_fine import initial_offsets, sample_strips, strip_blocks


def _topmost_np(d, I, valid, R, polarity, smooth, share):
    """The topmost gradient peak of ``polarity`` at least ``share`` × the column's strongest, in
    each column's profile of 1-px bins (empty bins: the column mean) smoothed by σ ``smooth``
    bins; a parabola through the peak and its neighbours gives the fraction of a bin."""
    n, nb = d.shape[0], 2 * R + 1
    off, found = np.zeros(n), np.zeros(n, bool)
    for i in range(n):
        b = np.clip(np.round(d[i][valid[i]]).astype(int) + R, 0, nb - 1)
        sums = np.bincount(b, I[i][valid[i]], minlength=nb)
        cnts = np.bincount(b, minlength=nb)
        prof = np.where(cnts > 0, sums / np.maximum(cnts, 1), sums.sum() / max(cnts.sum(), 1))
        ps = gaussian_filter1d(prof, smooth, mode="nearest")
        g = np.zeros(nb)
        g[1:-1] = 0.5 * (ps[2:] - ps[:-2])
        g = np.where(cnts > 0, g * polarity, 0.0)
        peaks = [j for j in range(1, nb - 1) if g[j] > g[j - 1] and g[j] >= g[j + 1] and g[j] > 0]
        if not peaks:
            continue
        top = max(g[j] for j in peaks)
        j = min(j for j in peaks if g[j] >= share * top)
        den = g[j - 1] - 2 * g[j] + g[j + 1]
        sub = 0.5 * (g[j - 1] - g[j + 1]) / den if den < 0 else 0.0
        off[i], found[i] = j - R + np.clip(sub, -0.5, 0.5), True
    return off, found


def _frames(preset, n, seed=3):
    opt = sim.SimOptions.from_kwargs(frames=n, targets=8, seed=seed)
    fr = sim.FrameRenderer(sim.build_scenario(sim.get_preset(preset), opt))
    return [fr.render(i).image_bgr for i in range(n)]


@pytest.fixture(scope="module")
def fullhd():
    frames = _frames("fullhd", 3)
    return frames, [H.detect_horizon(f) for f in frames]


def test_masked_median_and_robust_poly_match_numpy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(40, 17))
    m = rng.random((40, 17)) < 0.6
    m[3] = False
    assert np.allclose(np.asarray(HT.masked_median(a, m)), masked_median(a, m), equal_nan=True, rtol=0, atol=0)
    for degree in (1, 2, 4):
        for trial in range(4):
            u = np.sort(rng.uniform(0, 1919, 64))
            v = 300 + 0.01 * u + 1e-5 * (u - 960) ** 2 + rng.normal(0, 0.2, 64)
            v[rng.random(64) < 0.15] += rng.normal(0, 8, 64)[:1]  # outliers (a hull, a wave)
            sig = rng.uniform(0.05, 0.5, 64)
            mask = rng.random(64) < 0.9
            ref = fit_poly(u[mask], v[mask], sig[mask], degree=degree, half_width=959.5, u0=959.5,
                           n_iter=12 if trial % 2 else 8, min_scale=0.05 if trial % 2 else 0.3)
            c, r, inl, scale, rms = (np.asarray(x) for x in HT.robust_poly(
                (u - 959.5) / 959.5, v, sig, mask, degree, 12 if trial % 2 else 8, 0.05 if trial % 2 else 0.3))
            assert np.allclose(c, ref.curve.coeffs, rtol=1e-9, atol=1e-9), (degree, trial)
            assert np.array_equal(inl[mask], ref.inliers) and not inl[~mask].any()
            assert np.isclose(scale, ref.scale, rtol=1e-9) and np.isclose(rms, ref.rms, rtol=1e-9)


def test_strongest_matches_initial_offsets(fullhd):
    frames, res = fullhd
    u = np.linspace(10, 1900, 64).round().astype(int)
    for img, r in zip(frames, res):
        lin = H._Linear(img, None, 2.2, img.shape[:2])
        for search in (2.5, 3.05, 5.0):
            d, I, valid, _ = sample_strips(lin, r.curve, u, search, 3)
            R = int(np.ceil(search))
            ref, _ = initial_offsets(d, I, valid, search, r.polarity, smooth=0.8)
            got = np.asarray(HT.strongest(d, I, valid, R, np.full(len(u), float(r.polarity)), 0.8))
            assert np.array_equal(got, ref)


def test_locate_matches_numpy(fullhd):
    """Stage 1 of tracking from a prior moved by 0–12 px and tilted: the edge count, the line's
    inliers and coefficients as the numpy rule and ``fit_poly`` give them."""
    frames, res = fullhd
    s = H.HorizonSettings()
    u_cols, K = H._columns(1920, 24, s)
    uf = u_cols.astype(float)
    R = int(np.ceil(s.prior_band_px))
    for img, r in zip(frames, res):
        lin = H._Linear(img, None, 2.2, img.shape[:2])
        for shift, tilt in ((0.0, 0.0), (6.5, 0.0), (-12.0, 3.0)):
            c = r.curve
            coeffs = np.array(c.coeffs, float)
            coeffs[-2:] += (tilt, shift)
            prior = PolyCurve(coeffs, c.u0, c.half_width)
            x = (uf - c.u0) / c.half_width
            inside = np.ones(len(u_cols), bool)
            inside[:2] = False  # columns left out (the prior beyond the image there)
            d, I, valid, _ = sample_strips(lin, prior, u_cols, s.prior_band_px, K)
            valid &= inside[:, None]
            off, found = _topmost_np(d, I, valid, R, r.polarity, 0.8, 0.5)
            line = fit_poly(uf[found], off[found], degree=1, n_iter=8, min_scale=0.3, half_width=c.half_width, u0=c.u0)
            I_b, r0, _, vg, v_c, col_ok = strip_blocks(lin, prior, u_cols, R, K)
            assert col_ok.all()   # (no block at the frame's side)
            n_found, n_line, *lc = np.asarray(HT.locate(I_b, r0, vg, v_c, col_ok, inside, x,
                                                        r.polarity, s.prior_band_px, R=R))
            assert n_found == found.sum() and n_line == line.inliers.sum(), (shift, tilt)
            assert np.allclose(lc, line.curve.coeffs, rtol=0, atol=1e-9), (shift, tilt)
            # and the offsets' line is where the prior was moved from
            assert abs(lc[1] + shift) < 0.3 and abs(lc[0] + tilt) < 0.3


@pytest.mark.parametrize("crop", [None, "top"])
def test_measure_matches_the_fine_stage(fullhd, crop):
    """``_tracked_fine`` (the jitted fine stage) against ``_fine_stage`` (numpy, as
    ``detect_horizon`` runs it) on the same guide: the same points, σ, inliers, curve and
    features. "top": the horizon 6 px below the top of a cropped frame (blocks moved inside)."""
    frames, res = fullhd
    s = H.HorizonSettings()
    for img, r in zip(frames, res):
        c = r.curve
        guide = r.curve
        if crop == "top":
            top = int(np.floor(np.min(c(np.arange(1920.0))))) - 6
            img = img[top:]
            guide = PolyCurve(np.r_[c.coeffs[:-1], c.coeffs[-1] - top], c.u0, c.half_width)
        h, w = img.shape[:2]
        lin = H._Linear(img, None, 2.2, (h, w))
        blur = r.features["blur_px"]
        ref = H._fine_stage(lin, guide, r.polarity, 1.0, s, blur=blur, degree=c.degree)
        got = H._tracked_fine(lin, guide, r.polarity, s, blur, c.degree)
        assert ref is not None and got is not None
        assert np.array_equal(got.u, ref.u) and np.array_equal(got.inl, ref.inl)
        ok = np.isfinite(ref.v)
        assert np.allclose(got.v[ok], ref.v[ok], rtol=0, atol=1e-9) and np.allclose(got.sig[ok], ref.sig[ok], rtol=1e-7)
        uu = np.linspace(0, w - 1, 50)
        assert np.max(np.abs(got.curve(uu) - ref.curve(uu))) < 1e-9
        for k, v in ref.feats.items():
            assert np.isclose(got.feats[k], v, rtol=1e-9, atol=1e-12, equal_nan=True), (k, got.feats[k], v)


def test_track_horizon_is_the_numpy_pipeline(fullhd):
    """The whole ``track_horizon`` on consecutive frames gives the points of the same steps done
    in numpy: the topmost edges, ``fit_poly``'s line, ``_fine_stage`` from that guide."""
    frames, res = fullhd
    s = H.HorizonSettings()
    u_cols, K = H._columns(1920, 24, s)
    uf = u_cols.astype(float)
    for k in range(1, len(frames)):
        prior = res[k - 1]
        c = prior.curve
        lin = H._Linear(frames[k], None, 2.2, (1080, 1920))
        d, I, valid, _ = sample_strips(lin, c, u_cols, s.prior_band_px, K)
        off, found = _topmost_np(d, I, valid, int(np.ceil(s.prior_band_px)), prior.polarity, 0.8, 0.5)
        line = fit_poly(uf[found], off[found], degree=1, n_iter=8, min_scale=0.3, half_width=c.half_width, u0=c.u0)
        guide = PolyCurve(np.r_[c.coeffs[:-2], c.coeffs[-2:] + line.curve.coeffs], c.u0, c.half_width)
        ref = H._fine_stage(lin, guide, prior.polarity, 1.0, s, blur=prior.features["blur_px"], degree=c.degree)
        t = H.track_horizon(frames[k], prior)
        assert t is not None and t.features["tracked"]
        assert np.array_equal(t.points[:, 0], ref.u[ref.inl])
        assert np.allclose(t.points[:, 1], ref.v[ref.inl], rtol=0, atol=1e-9)
        assert H.track_horizon(frames[k], t) is not None  # its own result tracks again
