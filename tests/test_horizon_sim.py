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


@pytest.mark.parametrize("preset,seed,n", [("thesis-sd", 3, 6), ("fullhd", 3, 4)])
def test_tracking_agrees_with_full_detection(preset, seed, n, request):
    """``track_horizon`` (the runner's fast path: the previous frame's horizon as the guide, the
    fine stage only) against ``detect_horizon`` on consecutive simulated frames with ship motion:
    the same points to a few hundredths of a pixel, at least as accurate against the truth, and a
    jump beyond the tracking band (a prior far from this frame's horizon) is refused, not followed."""
    from seaeye_calib.vision.horizon import track_horizon
    frames = list(_in_memory(preset, seed, n))
    full = [detect_horizon(img) for img, _, _ in frames]
    assert all(r.found for r in full)
    d_pts, e_track, e_full, n_tracked = [], [], [], 0
    for i in range(1, n):
        img, hv, _ = frames[i]
        t = track_horizon(img, full[i - 1])
        if t is None:
            continue
        n_tracked += 1
        assert t.found and t.features["tracked"]
        f = full[i]
        common, it, jf = np.intersect1d(t.points[:, 0], f.points[:, 0], return_indices=True)
        assert len(common) >= 0.8 * len(f.points)
        d_pts.append(np.abs(t.points[it, 1] - f.points[jf, 1]))
        truth = lambda u: np.interp(u, np.arange(len(hv)), hv)
        e_track.append(np.abs(t.points[:, 1] - truth(t.points[:, 0])))
        e_full.append(np.abs(f.points[:, 1] - truth(f.points[:, 0])))
        # tracking again from its own result (as the runner does) stays on the same edge
        t2 = track_horizon(img, t)
        uu = np.linspace(0, len(hv) - 1, 64)
        assert t2 is not None and np.median(np.abs(t2.curve(uu) - t.curve(uu))) < 0.05
    assert n_tracked >= n - 2
    d = np.concatenate(d_pts)
    med_t, med_f = float(np.median(np.concatenate(e_track))), float(np.median(np.concatenate(e_full)))
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\ntracking vs full ({preset}): {n_tracked}/{n - 1} tracked, median |Δv| {np.median(d):.4f} px, "
              f"p95 {np.percentile(d, 95):.4f} px; vs truth: tracked {med_t:.3f} px, full {med_f:.3f} px")
    assert np.median(d) < 0.02 and np.percentile(d, 95) < 0.1
    assert med_t <= med_f + 0.01
    # a prior 40–80 px off (a cut, lost frames): the horizon is outside the tracking band and the
    # edges inside it (waves, hulls, sky) are refused, not followed
    img, _, _ = frames[-1]
    p = full[-1]
    c = p.curve
    for off in (-60.0, -40.0, 40.0, 60.0, 80.0):
        shifted = type(c)(np.r_[c.coeffs[:-1], c.coeffs[-1] + off], c.u0, c.half_width)
        far = type(p)(True, "", p.confidence, p.points, p.weights, p.sigma_px, shifted, p.polarity, dict(p.features))
        assert track_horizon(img, far) is None, off
