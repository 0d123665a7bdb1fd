"""Horizon detector on `seaeye_calib.sim` frames (both presets, roll and pitch motion, fog banks).

Acceptance (issue 4): median |Δv| vs the truth horizon ≤ 0.3 px, 95th percentile ≤ 1 px, no
frame with a confident wrong horizon, and the frames inside a fog bank (no visible horizon)
refused. The fast test renders a few frames in memory; the slow ones write whole datasets (JPEG for
thesis-sd, as on disk) and run `seaeye horizon` on them.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

sim = pytest.importorskip("seaeye_calib.sim")

from seaeye_calib.vision import detect_horizon  # noqa: E402


def _score(frames):
    """frames: iterable of (image, truth_v (W,), visible) → stats dict."""
    errs, wrong, refused, fog_found, fog = [], 0, 0, 0, 0
    for img, hv, visible in frames:
        res = detect_horizon(img)
        if not visible:
            fog += 1
            fog_found += res.found
            continue
        if not res.found:
            refused += 1
            continue
        e = res.points[:, 1] - np.interp(res.points[:, 0], np.arange(len(hv)), hv)
        wrong += np.median(np.abs(e)) > 1.5
        errs.append(e)
    e = np.abs(np.concatenate(errs)) if errs else np.array([np.nan])
    return dict(median=float(np.median(e)), p95=float(np.percentile(e, 95)), refused=refused, wrong=int(wrong),
                fog=fog, fog_found=int(fog_found), n=len(errs))


def _in_memory(preset, seed, n, **kw):
    opt = sim.SimOptions.from_kwargs(frames=n, targets=8, seed=seed, **kw)
    fr = sim.FrameRenderer(sim.build_scenario(sim.get_preset(preset), opt))
    for i in range(n):
        rf = fr.render(i)
        yield rf.image_bgr, rf.horizon_v, rf.horizon_visible


def _report(request, label, r):
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\nsim {label}: {r['n']} frames with a horizon: median |dv| {r['median']:.3f} px, p95 {r['p95']:.3f} px, "
              f"{r['refused']} refused, {r['wrong']} wrong; fog-bank frames {r['fog']}, found in {r['fog_found']}")


@pytest.mark.parametrize("preset,seed,n", [("thesis-sd", 0, 5), ("fullhd", 1, 1)])
def test_sim_frames(preset, seed, n, request):
    kw = {"no_horizon_frames": 2} if preset == "thesis-sd" else {}
    r = _score(_in_memory(preset, seed, n, **kw))
    _report(request, f"{preset} seed {seed} (in memory)", r)
    assert r["wrong"] == 0 and r["fog_found"] == 0 and r["refused"] == 0
    assert r["median"] <= 0.3 and r["p95"] <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["thesis-sd", "fullhd"])
def test_sim_datasets_through_the_command(preset, tmp_path, request):
    """Whole datasets on disk (thesis-sd frames are JPEG), three seeds, through `seaeye horizon`."""
    from seaeye_calib.cli import main
    errs, fog, fog_rows, missing, wrong = [], 0, 0, 0, 0
    for seed in (1, 2, 3):
        ds = sim.simulate_dataset(tmp_path / f"{preset}-{seed}", preset, frames=8, targets=6, seed=seed,
                                  no_horizon_frames=2)
        out = tmp_path / f"h{seed}.csv"
        assert main(["horizon", str(ds), "-o", str(out), "--no-progress"]) == 0
        with open(out, newline="") as f:
            rows = list(csv.DictReader(f))
        truth = json.loads((ds / "truth.json").read_text())
        for fr in truth["frames"]:
            pts = np.array([[float(r["u"]), float(r["v"])] for r in rows if r["frame"] == fr["file"]]).reshape(-1, 2)
            if not fr.get("horizon_visible", True):
                fog += 1
                fog_rows += len(pts) > 0
                continue
            if len(pts) == 0:
                missing += 1
                continue
            hz = np.array(fr["horizon"])
            e = pts[:, 1] - np.interp(pts[:, 0], hz[:, 0], hz[:, 1])
            wrong += np.median(np.abs(e)) > 1.5
            errs.append(e)
    e = np.abs(np.concatenate(errs))
    r = dict(median=float(np.median(e)), p95=float(np.percentile(e, 95)), refused=missing, wrong=int(wrong),
             fog=fog, fog_found=fog_rows, n=len(errs))
    _report(request, f"{preset} seeds 1-3 (datasets)", r)
    assert fog > 0 and fog_rows == 0 and wrong == 0 and missing <= 1
    assert r["median"] <= 0.3 and r["p95"] <= 1.0
