"""The simulator's detectability d′ (truth.json ``contrast_snr``): closed forms on drawn inputs, the
vessel's signature against the frames the renderer writes, and the horizon's slide."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.special import erf

from seaeye_calib.sim import FrameRenderer, SimOptions, build_scenario, get_preset
from seaeye_calib.sim.frames import _grey, _signature, detectability

W, H = 400, 80


def _square(c=-10.0, n=4, pad=2):
    """A uniform n×n square of ``c`` grey levels inside a signature region ``pad`` px wider."""
    d = np.zeros((n + 2 * pad, n + 2 * pad), np.float32)
    d[pad:pad + n, pad:pad + n] = c
    return d


def test_uniform_square_in_white_noise_is_the_closed_form():
    """A uniform square of contrast c over n px on a flat background in white noise σ: the ideal
    matched filter's d′ = |c|·√n / σ, less the share the high-pass takes (a 17 × 17 window's mean:
    ‖hp Δ‖ = 0.95 ‖Δ‖ here, computed below in closed form) — the median over 40 noise draws
    within 5 %."""
    c, n, sigma = -10.0, 4, 2.0
    d = _square(c, n)
    hv = np.full(W, 10.0)
    bg = np.full((H, W), 120.0, np.float32)
    # the high-pass by the 17 × 17 mean (region 8 × 8, window 2·8+1): the template is c(1 − 16/289)
    # on the square and −16c/289 on the rest of the region; d′ = ‖t‖ / σ
    m = c * n * n / 17 ** 2
    want = math.sqrt(n * n * (c - m) ** 2 + (d.size - n * n) * m ** 2) / sigma
    rng = np.random.default_rng(0)
    got = [detectability([(d, 40, 180)], bg, bg + rng.normal(0, sigma, bg.shape).astype(np.float32), hv)[0]
           for _ in range(40)]
    assert want == pytest.approx(abs(c) * n / sigma * 0.95, rel=0.01)
    assert np.median(got) == pytest.approx(want, rel=0.05)


def test_a_tilted_horizon_is_no_noise():
    """The same square just below a sharp horizon step (200 → 100 grey levels, blurred by 1 px) that
    tilts 4 px over the frame: slid along the horizon the step is common to every position, so d′
    stays the noise-only one (within 15 %); slid along the rows it would swamp it."""
    c, n, sigma = -10.0, 3, 0.5
    d = _square(c, n)
    u = np.arange(W, dtype=float)
    hv = 30.0 + 0.01 * u
    v = np.arange(H, dtype=float)[:, None]
    bg = (150.0 - 50.0 * erf((v - hv[None, :]) / math.sqrt(2.0))).astype(np.float32)
    rng = np.random.default_rng(1)
    noise = rng.normal(0, sigma, bg.shape).astype(np.float32)
    r0 = int(hv[200]) - 1
    flat = np.full_like(bg, 100.0)
    tilted = [detectability([(d, r0, 198)], bg, bg + noise, hv)[0]]
    level = [detectability([(d, r0, 198)], flat, flat + noise, hv)[0]]
    rows_only = detectability([(d, r0, 198)], bg, bg + noise, np.full(W, hv[200]))[0]
    assert tilted[0] == pytest.approx(level[0], rel=0.15)
    assert rows_only < 0.3 * level[0]


def test_sea_texture_lowers_it():
    """Waves along the row at the square's scale (a sinusoid of 8 px period, amplitude 5 grey levels)
    are noise for the observer: d′ falls well below the sensor-only figure."""
    d = _square(-10.0, 4)
    hv = np.full(W, 10.0)
    u = np.arange(W)
    bg = np.broadcast_to(120.0 + 5.0 * np.sin(2 * np.pi * u / 8.0 + 0.3 * np.arange(H)[:, None]), (H, W)).astype(np.float32)
    rng = np.random.default_rng(2)
    noise = rng.normal(0, 1.0, bg.shape).astype(np.float32)
    calm = np.full_like(bg, 120.0)
    assert detectability([(d, 40, 180)], bg, bg + noise, hv)[0] < 0.5 * detectability([(d, 40, 180)], calm, calm + noise, hv)[0]


def test_nothing_drawn_and_nothing_left():
    hv = np.full(W, 10.0)
    bg = np.full((H, W), 120.0, np.float32)
    assert detectability([None, (np.zeros((6, 6), np.float32), 40, 100)], bg, bg, hv) == [None, 0.0]


@pytest.fixture(scope="module")
def rendered():
    """A noise-free frame with near and far vessels, with and without them (vignetting and blur on)."""
    pre = get_preset("thesis-sd")
    scn = build_scenario(pre, SimOptions(frames=1, targets=10, seed=5, sensor_noise=False, detectability=True))
    fr = FrameRenderer(scn)
    return scn, fr, fr.render(0, keep_linear=True), fr.render(0, vessels=False)


def test_signature_is_what_the_written_frame_loses(rendered):
    """Each drawn vessel's signature equals the 8-bit frame with vessels less the one without, where
    no other vessel's region reaches (to the frames' rounding: each frame's grey level is off by at
    most half a level, so their difference by at most one)."""
    scn, fr, a, b = rendered
    diff = _grey(a.image_bgr) - _grey(b.image_bgr)
    regions = [(d.origin, d.delta.shape[:2]) for d in a.draws if d.delta is not None]
    checked = 0
    for k, d in enumerate(a.draws):
        if d.delta is None:
            continue
        sig, r0, c0 = _signature(fr.renderer, a.image_linear, d, scn.preset)
        r1, c1 = r0 + sig.shape[0], c0 + sig.shape[1]
        others = [(o, s) for o, s in regions if o != d.origin]
        if any(not (o[0] >= c1 or o[0] + s[1] <= c0 or o[1] >= r1 or o[1] + s[0] <= r0) for o, s in others):
            continue
        np.testing.assert_allclose(sig, diff[r0:r1, c0:c1], atol=1.0)
        assert np.abs(sig).max() > 1.0
        checked += 1
    assert checked >= 3


def test_truth_has_it_for_every_drawn_vessel(rendered):
    """In a frame with sensor noise: a value for every drawn vessel, none for the others; near big
    hulls are seen (d′ ≥ 5, Rose; the measure is low for big ones: see detectability). Without the
    option, none at all, and the frame is the same."""
    scn, fr, _, _ = rendered
    scn2 = build_scenario(scn.preset, replace(scn.options, sensor_noise=True))
    rf = FrameRenderer(scn2).render(0)
    off = FrameRenderer(build_scenario(scn.preset, replace(scn2.options, detectability=False))).render(0)
    assert off.contrast_snr is None
    np.testing.assert_array_equal(off.image_bgr, rf.image_bgr)
    for v, d, s in zip(rf.views, rf.draws, rf.contrast_snr):
        assert (s is None) == (d.box is None)
        if d.box is not None and v.range_m < 1500 and d.box[3] - d.box[1] >= 10 and not v.hull_down:
            assert s >= 5, (v.range_m, d.box, s)
