"""Horizon detector: the pieces (edge model, robust curve, conversions) and the API contract."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from seaeye_calib.vision import HorizonResult, HorizonSettings, PolyCurve, detect_horizon, to_grey
from seaeye_calib.vision.horizon import _to_coarse, _to_full
from seaeye_calib.vision.horizon_curve import fit_poly_auto
from seaeye_calib.vision.horizon_fine import fit_edges, sample_strips
from seaeye_calib.vision.horizon_scenes import render_scene


def _edge_image(h, w, v_edge, *, top=200.0, bottom=60.0, blur=0.8, gamma=1.0, noise=0.0, rng=None):
    """Area-sampled, Gaussian-blurred step along the curve v_edge(u), blended in linear light and
    encoded with ``gamma``."""
    vv = np.arange(h, dtype=float)[:, None]
    d = vv - v_edge(np.arange(w, dtype=float))[None]  # pixel centre below the edge (px)
    s = np.sqrt(blur ** 2 + 1.0 / 12.0)  # blur ∘ box of one pixel
    lin = lambda x: (x / 255.0) ** gamma
    a = ndtr(d / s)
    img = lin(top) * (1 - a) + lin(bottom) * a
    img = 255.0 * np.clip(img, 0, None) ** (1 / gamma)
    if noise:
        img = img + rng.normal(0, noise, img.shape)
    return img


@pytest.mark.parametrize("tilt", [0.0, 0.13, -0.27])
@pytest.mark.parametrize("frac", [0.0, 0.25, 0.5, 0.83])
def test_fit_edges_is_subpixel_on_a_blurred_step(tilt, frac):
    h, w = 60, 40
    v_edge = lambda u: 30.0 + frac + tilt * (u - 20)
    img = _edge_image(h, w, v_edge)
    guide = PolyCurve(np.array([tilt * 20.0, 30.0]), 20.0, 20.0)  # the curve through v = 30 at u = 20
    d, I, valid, vg = sample_strips(img, guide, np.array([20]), 6.0, 3)
    delta, sig, blur, step, kink, noise, ok = fit_edges(d, I, valid, np.zeros(1), window=6.0)
    assert ok[0]
    assert abs(vg[0] + delta[0] - v_edge(20.0)) < 0.02
    assert step[0] < 0 and 0.5 < blur[0] < 1.3


def test_fit_edges_prior_on_the_start_weighs_as_a_measurement():
    """``prior_sigma``: the start δ0 ± σ is one more term of the cost. Loose on a clean edge it changes
    nothing measurable; tight it holds δ at δ0; on a noisy edge it pulls δ towards δ0 and its σ
    shrinks (the fit now has two measurements)."""
    img = _edge_image(60, 40, lambda u: 30.4 + 0 * u)
    guide = PolyCurve(np.array([0.0, 30.0]), 20.0, 20.0)
    d, I, valid, vg = sample_strips(img, guide, np.array([20]), 6.0, 3)
    free = fit_edges(d, I, valid, np.zeros(1), window=6.0)
    loose = fit_edges(d, I, valid, np.zeros(1), window=6.0, prior_sigma=1.0)
    tight = fit_edges(d, I, valid, np.zeros(1), window=6.0, prior_sigma=1e-4)
    # (0.005 px of the 0.4 px from δ0: the start's step misfit sets the weight, not the noise)
    assert abs(vg[0] + free[0][0] - 30.4) < 0.02 and abs(loose[0][0] - free[0][0]) < 0.01
    assert abs(tight[0][0]) < 1e-3

    rng = np.random.default_rng(4)
    img = _edge_image(50, 400, lambda u: 25.6 + 0 * u, top=120.0, bottom=100.0, noise=6.0, rng=rng)
    guide = PolyCurve(np.array([0.0, 25.0]), 200.0, 200.0)
    cols = np.arange(5, 395, 8)
    d, I, valid, vg = sample_strips(img, guide, cols, 6.0, 3)
    free = fit_edges(d, I, valid, np.zeros(len(cols)), window=6.0)
    prior = fit_edges(d, I, valid, np.zeros(len(cols)), window=6.0, prior_sigma=0.3)
    ok = free[6] & prior[6]
    assert ok.sum() > 20
    assert np.mean(np.abs(prior[0][ok])) < np.mean(np.abs(free[0][ok]))  # towards δ0 = 0
    assert np.median(prior[1][ok]) < 0.9 * np.median(free[1][ok])


def test_fit_edges_locates_a_pure_change_of_slope():
    """Thermal horizons: a bright haze ramp that ends at the horizon (no step)."""
    h, w = 60, 20
    vv = np.arange(h, dtype=float)[:, None] * np.ones((1, w))
    img = np.where(vv < 30.4, 100 + 2.0 * (vv - 30.4), 100.0)
    guide = PolyCurve(np.array([0.0, 30.0]), 10.0, 10.0)
    d, I, valid, vg = sample_strips(img, guide, np.array([10]), 6.0, 2)
    delta, *_ , ok = fit_edges(d, I, valid, np.zeros(1), window=6.0)
    assert abs(vg[0] + delta[0] - 30.4) < 0.35


def test_fit_edges_sigma_matches_the_scatter_under_noise():
    rng = np.random.default_rng(1)
    h, w = 50, 400
    img = _edge_image(h, w, lambda u: 25.3 + 0 * u, noise=6.0, rng=rng)
    guide = PolyCurve(np.array([0.0, 25.0]), 200.0, 200.0)
    cols = np.arange(5, 395, 8)
    d, I, valid, vg = sample_strips(img, guide, cols, 6.0, 3)
    delta, sig, *_ , ok = fit_edges(d, I, valid, np.zeros(len(cols)), window=6.0)
    err = vg + delta - 25.3
    assert np.all(ok)
    assert abs(np.mean(err)) < 0.05
    assert 0.5 < np.std(err) / np.median(sig) < 2.0


def test_robust_poly_rejects_outliers_and_keeps_curvature():
    rng = np.random.default_rng(2)
    u = np.linspace(0, 700, 64)
    x = (u - 350) / 350
    v_true = 150 + 12 * x - 9 * x ** 2 + 2 * x ** 4
    v = v_true + rng.normal(0, 0.1, u.size)
    bad = rng.choice(u.size, 12, replace=False)  # boats, masts, glitter
    v[bad] -= rng.uniform(3, 30, bad.size)
    fr = fit_poly_auto(u, v, np.full(u.size, 0.1), max_degree=6)
    assert not np.any(fr.inliers[bad])
    assert np.count_nonzero(fr.inliers) >= 50
    assert np.max(np.abs(fr.curve(u) - v_true)) < 0.15
    assert fr.curve.degree >= 4  # the quartic term is there: never a straight line


def test_curve_scaling_round_trip():
    c = PolyCurve(np.array([0.5, -2.0, 3.0, 100.0]), 160.0, 159.5)
    f = _to_full(c, 6.0, 6.0)
    back = _to_coarse(f, 6.0, 6.0)
    u = np.linspace(0, 319, 11)
    np.testing.assert_allclose(back(u), c(u), atol=1e-9)
    # pixel centres: coarse pixel (u, v) covers full pixels around (u + 0.5) s − 0.5
    np.testing.assert_allclose(f((u + 0.5) * 6 - 0.5), (c(u) + 0.5) * 6 - 0.5, atol=1e-9)
    np.testing.assert_allclose(c.scaled(6.0)(u * 6 + 2.5), f(u * 6 + 2.5), atol=1e-9)


@pytest.mark.parametrize("dtype,shape", [(np.uint8, (20, 30)), (np.uint8, (20, 30, 3)), (np.uint8, (20, 30, 4)),
                                         (np.uint16, (20, 30)), (np.float32, (20, 30, 3)), (np.float64, (20, 30, 1))])
def test_to_grey_accepts_common_frames(dtype, shape):
    hi = {np.uint8: 255, np.uint16: 65535}.get(dtype, 1.0)
    a = (np.ones(shape) * hi).astype(dtype)
    g = to_grey(a)
    assert g.shape == (20, 30) and g.dtype == np.float32
    np.testing.assert_allclose(g, 255.0, rtol=1e-3)


def test_to_grey_rejects_other_shapes():
    with pytest.raises(ValueError, match="expected an"):
        to_grey(np.zeros((4, 5, 2), np.uint8))


@pytest.mark.parametrize("image", [np.zeros((100, 200), np.uint8), np.full((120, 160, 3), 128, np.uint8),
                                   np.zeros((8, 8), np.uint8)])
def test_blank_frames_are_refused_with_a_reason(image):
    res = detect_horizon(image)
    assert not res.found and res.reason and res.points.shape == (0, 2) and res.weights.shape == (0,)


def test_noise_is_refused():
    rng = np.random.default_rng(3)
    res = detect_horizon(rng.integers(0, 255, (288, 384), dtype=np.uint8))
    assert not res.found


@pytest.fixture(scope="module")
def clear_scene():
    return render_scene("clear", seed=11, roll_deg=9.0)


def test_result_contract(clear_scene):
    res = detect_horizon(clear_scene.image)
    assert isinstance(res, HorizonResult) and res.found and res.reason == ""
    n = len(res.points)
    assert res.points.shape == (n, 2) and res.points.dtype == np.float64 and n >= 40
    assert res.weights.shape == (n,) and np.all((res.weights > 0) & (res.weights <= 1))
    assert res.sigma_px.shape == (n,) and np.all(res.sigma_px > 0)
    assert 0.5 <= res.confidence <= 1.0
    assert np.all(np.diff(res.points[:, 0]) > 0)
    np.testing.assert_allclose(res.curve(res.points[:, 0]), res.points[:, 1], atol=1.0)
    # with roll > 0 the right end of the horizon is higher (DESIGN §3)
    assert res.v_at(700.0) < res.v_at(3.0)
    err = res.points[:, 1] - np.interp(res.points[:, 0], np.arange(704), clear_scene.horizon_v)
    assert np.median(np.abs(err)) < 0.2


def test_camera_band_and_prior(clear_scene):
    free = detect_horizon(clear_scene.image)
    with_cam = detect_horizon(clear_scene.image, camera=clear_scene.camera)
    assert with_cam.found
    np.testing.assert_allclose(with_cam.points, free.points, atol=0.05)
    with_prior = detect_horizon(clear_scene.image, prior=free)
    assert with_prior.found and np.median(np.abs(with_prior.v_at(free.points[:, 0]) - free.points[:, 1])) < 0.1
    # a camera whose horizon cannot be in the frame: refused, not guessed
    import equinox as eqx
    down = eqx.tree_at(lambda c: c.pitch_rad, clear_scene.camera, np.deg2rad(-75.0))
    res = detect_horizon(clear_scene.image, camera=down)
    assert not res.found and "cannot be in this frame" in res.reason
    with pytest.raises(ValueError, match="frames"):
        detect_horizon(clear_scene.image[:500], camera=clear_scene.camera)


def test_gamma_is_undone_before_the_subpixel_fit():
    """Optics blur in linear light and cameras encode gamma after: fitting the encoded values
    moves the edge towards the dark side by a fraction of the blur."""
    h, w = 200, 400
    v_edge = lambda u: 90.3 + 0.05 * (u - 200)
    img = _edge_image(h, w, v_edge, top=230, bottom=40, blur=1.2, gamma=2.2)
    sea = np.random.default_rng(4).normal(0, 4, (h, w))  # a little texture so that it looks like sea
    img = np.clip(img + (np.arange(h)[:, None] > 95) * sea, 0, 255)
    # a colour frame (same edge in every channel, different levels): gamma 2.2 by default
    img = np.round(np.stack([img, img, 0.9 * img], axis=-1)).astype(np.uint8)
    lin = detect_horizon(img)
    raw = detect_horizon(img, settings=HorizonSettings(gamma=1.0))
    assert lin.found and raw.found
    # a grey frame stored as RGB is treated as grey (gamma 1: thermal cameras are linear)
    grey_rgb = np.repeat(img[..., :1], 3, axis=2)
    np.testing.assert_allclose(detect_horizon(grey_rgb).points,
                               detect_horizon(grey_rgb, settings=HorizonSettings(gamma=1.0)).points)
    e_lin = np.median(lin.points[:, 1] - v_edge(lin.points[:, 0]))
    e_raw = np.median(raw.points[:, 1] - v_edge(raw.points[:, 0]))
    assert abs(e_lin) < 0.05 < abs(e_raw)


def test_one_edge_measured_twice_is_taken_at_its_best_measurement():
    """A clean blurred step at row 300.25 (noise σ 2): two candidates measure the same edge, a rough
    one 0.5 px higher (quality 0.39, RMS 0.85 px) and a clean one (quality 1, RMS 0.03 px). Taking
    "the topmost" literally chose the rough copy and the frame was refused for low confidence (0.24);
    candidates within 3 px of the topmost are one edge, and the best of them is taken."""
    from scipy.stats import norm
    from seaeye_calib.vision import detect_horizon
    h, w, v0 = 576, 704, 300.25
    rng = np.random.default_rng(2)
    vv = np.mgrid[0:h, 0:w][0].astype(float)
    img = np.clip(np.round(180 - 100 * norm.cdf((vv - v0) / 1.0) + rng.normal(0, 2, (h, w))), 0, 255).astype(np.uint8)
    r = detect_horizon(img)
    assert r.found, (r.reason, r.confidence)
    assert abs(float(np.median(r.points[:, 1])) - v0) < 0.05 and r.confidence > 0.9
