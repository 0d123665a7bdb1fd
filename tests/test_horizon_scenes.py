"""Horizon detector on scenes from the tests' own renderer (vision/horizon_scenes.py).

That renderer is deliberately unlike ``seaeye_calib.sim`` (spectral plane-wave textures, clouds on
a plane at altitude, cloud banks, boats, masts, a bow, sun glitter, a thermal look, fog, land and a
deck view), so that the detector is not tuned to one renderer. Per style: median and 95th
percentile of |Δv| of the points against the exact horizon, refusals, and wrong horizons (a found
frame whose median |Δv| exceeds 2 px, or any found frame of a style without a sea horizon).
The table is printed in the test output.
"""

from __future__ import annotations

import numpy as np
import pytest

from seaeye_calib.vision import detect_horizon
from seaeye_calib.vision.horizon_scenes import NO_HORIZON_STYLES, STYLES, render_scene

SEEDS = (0, 1, 2)
HORIZON_STYLES = tuple(s for s in STYLES if s not in NO_HORIZON_STYLES)
# accuracy goals per style (px): the 0.3 / 1 px everywhere but in the low-contrast styles,
# where the edge is a few grey levels over noise
MEDIAN_GOAL = {"haze": 0.5, "ir": 0.5}
P95_GOAL = {"ir": 1.5}


def _run(style, seeds, size=(704, 576)):
    errs, wrong, refused, confs, reasons = [], 0, 0, [], []
    for seed in seeds:
        sc = render_scene(style, seed=seed, size=size)
        res = detect_horizon(sc.image)
        if not res.found:
            refused += 1
            reasons.append(res.reason)
            continue
        confs.append(res.confidence)
        if not sc.has_horizon:
            wrong += 1
            continue
        e = res.points[:, 1] - np.interp(res.points[:, 0], np.arange(size[0]), sc.horizon_v)
        if np.median(np.abs(e)) > 2.0:
            wrong += 1
        errs.append(e)
    e = np.abs(np.concatenate(errs)) if errs else np.array([np.nan])
    return dict(style=style, frames=len(seeds), refused=refused, wrong=wrong, median=float(np.median(e)),
                p95=float(np.percentile(e, 95)), reasons=reasons)


@pytest.fixture(scope="module")
def table(request):
    rows = {}
    yield rows
    lines = [f"{'style':10s} {'frames':>6s} {'refused':>7s} {'wrong':>5s} {'median|dv|':>10s} {'p95|dv|':>8s}"]
    for r in rows.values():
        lines.append(f"{r['style']:10s} {r['frames']:6d} {r['refused']:7d} {r['wrong']:5d} "
                     f"{r['median']:10.3f} {r['p95']:8.3f}")
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print("\nhorizon on the tests' own renderer (px, 704×576 unless noted):\n" + "\n".join(lines))


@pytest.mark.parametrize("style", HORIZON_STYLES)
def test_sea_styles_are_found_sub_pixel(style, table):
    r = _run(style, SEEDS)
    table[style] = r
    assert r["wrong"] == 0, r
    assert r["refused"] <= 1, r
    assert r["median"] <= MEDIAN_GOAL.get(style, 0.3), r
    assert r["p95"] <= P95_GOAL.get(style, 1.0), r


@pytest.mark.parametrize("style", NO_HORIZON_STYLES)
def test_frames_without_a_sea_horizon_are_refused(style, table):
    r = _run(style, SEEDS[:2])
    table[style] = r
    assert r["refused"] == r["frames"], r
    assert all(r["reasons"]), r


@pytest.mark.slow
def test_full_hd_scene(table):
    r = _run("clouds", (5,), size=(1920, 1080))
    table["clouds 1080p"] = dict(r, style="clouds1080")
    assert r["wrong"] == 0 and r["refused"] == 0 and r["median"] <= 0.3 and r["p95"] <= 1.0, r


# Known failures on 20 more seeds per style (goal: none; docs/horizon.md "known failures"): a smooth
# cloud-bank base above or a long foam band below the horizon taken for it (clouds, boats, occluded:
# 1 of 20 each; ir: 2), and a land shoreline smooth enough to pass for a horizon (land: 4 of 20).
KNOWN_WRONG_OF_20 = {"clouds": 1, "boats": 1, "occluded": 1, "ir": 2, "land": 4}


@pytest.mark.slow
@pytest.mark.parametrize("style", STYLES)
def test_many_seeds(style, table):
    r = _run(style, range(10, 30))
    table[style + " x20"] = dict(r, style=style[:6] + "x20")
    assert r["wrong"] <= KNOWN_WRONG_OF_20.get(style, 0), r
    if style in NO_HORIZON_STYLES:
        assert r["refused"] + r["wrong"] == r["frames"], r
    else:
        assert r["refused"] <= 4, r
        assert r["median"] <= MEDIAN_GOAL.get(style, 0.3), r
