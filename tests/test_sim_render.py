"""The rendered images against the truth: horizon edge, hull bottom edge, hull-down, fog, determinism.

Edges are measured on the images (sub-pixel, by the area rule of ``test_sim_support``), never taken
from the renderer's internals: the strict tests on noise- and blur-free linear renders, the
realistic ones on the frame files as written (JPEG / PNG, noise, blur, haze).
"""

from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from seaeye_calib.sim import FrameRenderer, SimOptions, build_scenario, get_preset, simulate_dataset
from seaeye_calib.sim.frames import truth_pixels
from seaeye_calib.sim.raster import edge_coverage, polygon_mask, to_samples

from test_sim_support import coverage_edge, dataset, linear_luma, main_sd, read_linear, scratch, step_edge, truth


# --------------------------------------------------------------------------- rasterisation units


def test_edge_coverage_is_the_exact_box_filter_area():
    rng = np.random.default_rng(0)
    g = (np.arange(600) + 0.5) / 600 - 0.5
    X, Y = np.meshgrid(g, g)
    for _ in range(40):
        th, d = rng.uniform(0, 2 * np.pi), rng.uniform(-1.0, 1.0)
        n = np.array([np.cos(th), np.sin(th)])
        brute = float(((X * n[0] + Y * n[1]) >= -d).mean())
        assert float(edge_coverage(np.array(d), np.array(n[0]), np.array(n[1]))) == pytest.approx(brute, abs=2e-3)


@pytest.mark.parametrize("y0", [10.0, 10.3, 10.5, 10.77])
def test_polygon_mask_is_unbiased(y0):
    """A half-plane's supersampled coverage puts its edge within 1/(2S) px (OpenCV's fillPoly: +1/S)."""
    S = 8
    pts = np.array([[5.0, -5.0], [30.0, -5.0], [30.0, y0], [5.0, y0]])
    mask, j0, i0 = polygon_mask(to_samples(pts, 0, 0, S), (40 * S, 40 * S))
    full = np.zeros((40 * S, 40 * S), bool)
    full[j0:j0 + mask.shape[0], i0:i0 + mask.shape[1]] = mask
    cov = full.reshape(40, S, 40, S).mean(axis=(1, 3))
    assert -0.5 + cov[:, 15].sum() == pytest.approx(y0, abs=0.5 / S + 1e-12)
    assert cov[5, :].sum() == pytest.approx(25.0, abs=1e-12)


# --------------------------------------------------------------------------- strict: linear renders


@pytest.fixture(scope="module")
def clean_pair():
    """A blur-, noise- and vignetting-free frame with near targets, with and without its vessels."""
    pre = replace(get_preset("thesis-sd"), blur_sigma_px=0.0, vignetting=0.0)
    scn = build_scenario(pre, SimOptions(frames=1, targets=12, seed=3, sensor_noise=False, target_range_m=(300.0, 1400.0),
                                         visibility_km=1e5, wind_mps=6.0))
    fr = FrameRenderer(scn)
    a = fr.render(0, keep_linear=True)
    b = fr.render(0, vessels=False, keep_linear=True)
    q = truth_pixels(scn, np.array([[v.range_m for v in a.views]]), np.array([[v.rel_bearing_deg for v in a.views]]))[0]
    return scn, a, b, q


def test_hull_bottom_edge_on_linear_render(clean_pair):
    """Coverage of each hull from (I − background)/(hull − background): its bottom edge at the truth
    waterline to 0.1 px (the supersampling bound is 1/16 px)."""
    scn, a, b, q = clean_pair
    fy = float(scn.intrinsics[1])
    errs = []
    for k, v in enumerate(a.views):
        d = a.draws[k]
        if d.box is None or a.occluded[k] or not np.all(np.isfinite(q[k])) or v.wl_slope is None:
            continue
        fpx = fy * scn.fleet[k].vessel.freeboard_m / v.range_m
        if fpx < 4.5 or d.box[2] - d.box[0] < 8:
            continue
        for du in (-2, 0, 2):
            uc = int(round(q[k, 0])) + du
            ve = q[k, 1] + v.wl_slope * (uc - q[k, 0])
            I, Bg = a.image_linear[:, uc, :].astype(float), b.image_linear[:, uc, :].astype(float)
            H = I[int(round(ve)) - 3]  # the hull's colour just above its waterline
            c = int(np.argmax(np.abs(H - Bg[int(round(ve)) + 1])))
            alpha = (I[:, c] - Bg[:, c]) / (H[c] - Bg[:, c])
            errs.append(coverage_edge(alpha, ve, half=2) - ve)
    assert len(errs) >= 6
    assert np.max(np.abs(errs)) < 0.1


def test_horizon_edge_on_linear_render(clean_pair):
    """Without haze the sea's brightness is flat at the horizon: the measured edge lies on the truth
    curve to 0.1 px (median) in every column away from vessels."""
    scn, a, b, q = clean_pair
    img = b.image_linear.mean(axis=-1)
    hv = a.horizon_v
    errs = []
    for u in range(4, scn.camera.imagersize[0] - 4, 8):
        v = hv[u]
        e = step_edge(img[:, u], (v - 8.5, v - 3.5), (v + 3.5, v + 8.5))
        if np.isfinite(e):
            errs.append(e - v)
    errs = np.array(errs)
    assert len(errs) > 60
    assert abs(np.median(errs)) < 0.05 and np.percentile(np.abs(errs), 95) < 0.25


def test_hull_down_vessel_is_clipped_by_the_horizon():
    """A ship beyond the horizon leaves every pixel below the horizon untouched and shows above it."""
    pre = replace(get_preset("thesis-sd"), blur_sigma_px=0.0)
    scn = build_scenario(pre, SimOptions(frames=1, targets=3, seed=2, sensor_noise=False, out_of_view=0,
                                         target_range_m=(1.08 * 21000, 1.15 * 21000)))
    fr = FrameRenderer(scn)
    a = fr.render(0, keep_linear=True)
    b = fr.render(0, vessels=False, keep_linear=True)
    n_seen = 0
    for k, v in enumerate(a.views):
        assert v.hull_down
        d = a.draws[k]
        if d.box is None:
            continue
        x0, y0, x1, y1 = d.box
        cols = np.arange(int(np.ceil(x0)), int(np.floor(x1)) + 1)
        for u in cols:
            below = np.arange(int(np.ceil(a.horizon_v[u] + 1.0)), int(np.ceil(a.horizon_v[u] + 6)))
            np.testing.assert_array_equal(a.image_linear[below, u], b.image_linear[below, u])
        diff = np.abs(a.image_linear - b.image_linear).max(axis=-1)
        n_seen += int((diff[int(y0):int(np.ceil(y1)) + 1, cols] > 1e-3).sum() > 0)
    assert n_seen >= 1


# --------------------------------------------------------------------------- realistic: the files


@pytest.fixture(scope="module")
def sd():
    return dataset("thesis-sd", frames=3, targets=8, seed=3, target_range_m=(250.0, 900.0))


def test_horizon_edge_in_frame_files(sd):
    """JPEG frames with noise, blur and haze: per frame the median column error is within 0.35 px
    (haze brightens the sea in the last pixel below the horizon, which biases a step-edge estimate
    by ~0.2 px down) and most columns are within 0.5 px."""
    t = truth(sd)
    for fr in t["frames"]:
        img = read_linear(sd, fr)
        boxes = [tg["box"] for tg in fr["targets"] if tg["box"] is not None]
        errs = []
        for u, v in fr["horizon"]:
            if any(b[0] - 4 <= u <= b[2] + 4 and b[1] - 8 <= v <= b[3] + 8 for b in boxes):
                continue
            e = step_edge(img[:, int(u)], (v - 8.5, v - 3.5), (v + 3.5, v + 8.5))
            if np.isfinite(e):
                errs.append(e - v)
        errs = np.array(errs)
        assert len(errs) > 40
        assert abs(np.median(errs)) < 0.35
        assert np.mean(np.abs(errs) < 0.5) > 0.7


def test_hull_bottom_edge_in_frame_files(sd):
    """Each written frame against the same frame rendered without vessels (same sky, sea, noise
    stream), both linearised: the hull's bottom edge within 0.5 px of the truth waterline."""
    t = truth(sd)
    pre = get_preset("thesis-sd")
    scn = build_scenario(pre, SimOptions(frames=3, targets=8, seed=3, target_range_m=(250.0, 900.0)))
    fr_ = FrameRenderer(scn)
    gamma = t["simulation"]["sensor"]["gamma"]
    fy = t["camera"]["intrinsics"][1]
    ves = {v["vessel_id"]: v for v in t["vessels"]}
    errs = []
    for i, frm in enumerate(t["frames"]):
        I = read_linear(sd, frm)
        bg = fr_.render(i, vessels=False).image_bgr
        ok, buf = cv2.imencode(".jpg", bg, [cv2.IMWRITE_JPEG_QUALITY, pre.jpeg_quality])
        Bg = linear_luma(cv2.imdecode(buf, cv2.IMREAD_COLOR), gamma)
        for tg in frm["targets"]:
            if not tg["visible"] or tg["waterline_slope"] is None:
                continue
            fpx = fy * ves[tg["vessel_id"]]["freeboard_m"] / tg["range_m"]
            if fpx < 7 or tg["box"][2] - tg["box"][0] < 8:
                continue
            for du in (-1, 0, 1):
                uc = int(round(tg["u"])) + du
                ve = tg["v"] + tg["waterline_slope"] * (uc - tg["u"])
                H = np.median(I[int(round(ve)) - int(fpx) + 2:int(round(ve)) - 2, uc])
                alpha = (I[:, uc] - Bg[:, uc]) / (H - Bg[:, uc])
                errs.append(coverage_edge(alpha, ve, half=3) - ve)
    assert len(errs) >= 6
    assert np.median(np.abs(errs)) < 0.25 and np.max(np.abs(errs)) < 0.5


# --------------------------------------------------------------------------- flags, options, files


def test_fog_hides_the_horizon():
    scn = build_scenario(get_preset("thesis-sd"), SimOptions(frames=1, targets=2, seed=5, fog="dense"))
    rf = FrameRenderer(scn).render(0)
    assert not rf.horizon_visible and rf.horizon_contrast < 0.005
    scn = build_scenario(get_preset("thesis-sd"), SimOptions(frames=2, targets=2, seed=5, no_horizon_frames=1))
    fr = FrameRenderer(scn)
    a, b = fr.render(0), fr.render(1)
    assert sorted(scn.fog_frames) == [0]
    assert not a.horizon_visible and b.horizon_visible and b.horizon_contrast > 0.05
    # the geometric horizon is still known (truth.json states it), for the horizon finder's refusal tests
    assert np.isfinite(a.horizon_v).sum() > 600


def test_same_seed_identical_bytes_other_seed_differs():
    kw = dict(frames=1, targets=3, seed=11)
    a = simulate_dataset(scratch("a"), "thesis-sd", **kw)
    b = simulate_dataset(scratch("b"), "thesis-sd", **kw)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) >= 8
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    c = main_sd()  # another seed
    assert (a / "frames/frame_0000.jpg").read_bytes() != (c / "frames/frame_0000.jpg").read_bytes()
    assert (a / "nmea.log").read_bytes() != (c / "nmea.log").read_bytes()


@pytest.mark.slow
def test_worker_processes_give_identical_bytes():
    kw = dict(frames=4, targets=4, seed=13)
    a = simulate_dataset(scratch("w1"), "thesis-sd", **kw, workers=1)
    b = simulate_dataset(scratch("w2"), "thesis-sd", **kw, workers=2)
    for f in sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file()):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_preview_contact_sheet():
    ds = main_sd()
    img = cv2.imread(str(ds / "preview.png"))
    assert img is not None and img.shape[0] > 500 and img.shape[1] > 1000
    assert img.std() > 20  # a picture, not a blank


def test_dataset_layout_and_frames_csv():
    ds = main_sd()
    for name in ("frames.csv", "nmea.log", "camera_init.json", "truth.json", "truth_tracks.csv",
                 "truth_own_ship.csv", "truth_ais.csv"):
        assert (ds / name).is_file(), name
    lines = (ds / "frames.csv").read_text().splitlines()
    assert lines[0] == "file,time_utc" and len(lines) == 4
    t = truth(ds)
    for line, fr in zip(lines[1:], t["frames"]):
        f, time_utc = line.split(",")
        assert f == fr["file"] and time_utc == fr["time_utc"] and (ds / f).is_file()
        assert cv2.imread(str(ds / f)).shape == (576, 704, 3)
    # frames every ~2 s, never on a whole second
    tu = [fr["time_unix"] for fr in t["frames"]]
    assert np.allclose(np.diff(tu), 2.0, atol=0.1)
    json.dumps(t, allow_nan=False)  # strict JSON: no NaN anywhere


@pytest.mark.slow
def test_hundred_sd_frames_in_under_a_minute():
    """Issue 3: ``--frames 100`` thesis-sd in < 60 s on the project machine (start-up included)."""
    import time
    t = time.perf_counter()
    simulate_dataset(scratch("hundred"), "thesis-sd", frames=100, targets=12, seed=0)
    assert time.perf_counter() - t < 60.0


def test_unhidden_share_composes_the_nearer_coverages():
    """``_occlusion``'s unhidden share in closed form: a far vessel's 10 × 4 silhouette, its right
    five columns behind a near opaque one and one column behind a half-transparent edge of a second
    near one: (16 + 4·0.5) / 40 kept; the near ones keep all; the far one's waterline pixel is hidden
    exactly when it lies under the opaque one."""
    from types import SimpleNamespace as NS

    from seaeye_calib.sim.frames import _occlusion
    from seaeye_calib.sim.render import VesselDraw
    far = VesselDraw([0, 0, 10, 4], np.ones((4, 10)), (100, 50))
    near = VesselDraw([0, 0, 8, 6], np.ones((6, 8)), (105, 48))
    edge = VesselDraw([0, 0, 1, 4], np.full((4, 1), 0.5), (104, 50))
    for wu, hidden in ((102.0, False), (107.0, True)):
        views = [NS(w_px=np.array([wu, 53.0]), centre_range_m=3000.0), NS(w_px=np.array([109.0, 53.0]), centre_range_m=800.0),
                 NS(w_px=np.array([104.0, 53.0]), centre_range_m=900.0)]
        occ, share = _occlusion(views, [far, near, edge])
        assert occ == [hidden, False, False]
        assert share == pytest.approx([(16 + 4 * 0.5) / 40, 1.0, 1.0])
    occ, share = _occlusion([NS(w_px=None, centre_range_m=1.0)], [VesselDraw(None, None, (0, 0))])
    assert occ == [False] and share == [None]
