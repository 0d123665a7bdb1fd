"""refine_waterline: sub-pixel accuracy on hull edges drawn here (known to 1e-3 px), the fallback
cases, and the accuracy on simulated hulls (truth W and waterline_slope from truth.json), with the
truth boxes and with the classical detector's boxes. Figures are printed (``-s``) and repeated in
assertion messages; ``-m slow`` runs the larger acceptance sets of docs/detector.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from seaeye_calib.vision.detection import FrameScene
from seaeye_calib.vision.detector_classical import ClassicalDetector, match_truth
from seaeye_calib.vision.waterline import Waterline, WaterlineSettings, refine_waterline, refine_waterlines
from test_detector_classical import cached_dataset, frames_of


# ------------------------------------------------------------------------- drawn hull edges

def _hull_frame(y_bottom, slope=0.0, *, w=200, h=120, x0=60.0, x1=140.0, hull_h=9.0, seed=0,
                hull=0.04, sea=0.35, sky=0.8, horizon=30.0, blur=0.8, noise=1.0, gamma=2.2):
    """Linear-light scene: sky above row ``horizon``, sea below, a dark hull (with a brighter
    superstructure on top) whose bottom edge is v = y_bottom + slope·(u − u_mid), area-sampled (8×8
    sub-samples), blurred (σ ``blur`` px) in linear light, then gamma-encoded to 8-bit BGR with noise."""
    import cv2
    rng = np.random.default_rng(seed)
    ss = 8
    o = (np.arange(ss) + 0.5) / ss - 0.5
    uu = (np.arange(w)[:, None] + o[None, :]).ravel()
    vv = (np.arange(h)[:, None] + o[None, :]).ravel()
    U, V = np.meshgrid(uu, vv)
    u_mid = 0.5 * (x0 + x1)
    yb = y_bottom + slope * (U - u_mid)
    img = np.where(V < horizon, sky, sea + 0.05 * np.sin(U / 7.0) * np.exp(-(V - horizon) / 200))
    in_hull = (U >= x0) & (U <= x1) & (V <= yb) & (V > yb - hull_h)
    in_sup = (U >= x0 + 20) & (U <= x0 + 45) & (V <= yb - hull_h) & (V > yb - hull_h - 6)
    img = np.where(in_hull, hull, img)
    img = np.where(in_sup, 0.6, img)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    enc = 255.0 * np.clip(img, 0, 1) ** (1 / gamma) + rng.normal(0, noise, img.shape)
    grey = np.clip(np.round(enc), 0, 255).astype(np.uint8)
    box = (x0, y_bottom - hull_h - 6 - 0.5, x1, y_bottom + 0.5)  # a detector's box, a little loose
    return np.dstack([grey] * 3), box, u_mid


@pytest.mark.parametrize("frac", [0.0, 0.25, 0.5, 0.75])
@pytest.mark.parametrize("slope", [0.0, 0.06])
def test_drawn_edge_sub_pixel(frac, slope):
    y = 70.0 + frac
    img, box, u_mid = _hull_frame(y, slope, seed=int(frac * 4 + 10 * slope))
    wl = refine_waterline(img, box)
    assert isinstance(wl, Waterline)
    assert wl.found and wl.method == "edge", wl
    err = wl.v - (y + slope * (wl.u - u_mid))
    assert abs(err) <= 0.1, f"v {wl.v:.3f} vs {y + slope * (wl.u - u_mid):.3f} (σ {wl.sigma_px:.3f})"
    assert 0 < wl.sigma_px < 0.2
    assert abs(wl.u - u_mid) < 1e-9


def test_linear_light_matters():
    """Fitting the gamma-encoded values instead moves the edge towards the dark (hull) side."""
    errs = {}
    for g in (None, 1.0):
        e = []
        for k, frac in enumerate((0.1, 0.35, 0.6, 0.85)):
            img, box, u_mid = _hull_frame(70.0 + frac, seed=k, blur=1.2)
            wl = refine_waterline(img, box, settings=WaterlineSettings(gamma=g))
            assert wl.found
            e.append(wl.v - (70.0 + frac))
        errs[g] = float(np.mean(e))
    print(f"\nmean v error: linearised {errs[None]:+.3f} px, gamma-encoded {errs[1.0]:+.3f} px")
    assert abs(errs[None]) < 0.06
    assert errs[1.0] < errs[None] - 0.05


def test_tiny_hull_and_low_contrast():
    img, box, u_mid = _hull_frame(70.3, x0=95.0, x1=101.0, hull_h=2.5, seed=3)
    wl = refine_waterline(img, (95.0, 66.0, 101.0, 70.8))
    assert wl.found and abs(wl.v - 70.3) < 0.3, wl
    img, box, _ = _hull_frame(70.4, hull=0.30, sea=0.35, noise=2.0, seed=5)  # 3 % contrast, noisy
    wl = refine_waterline(img, box)
    assert (not wl.found) or abs(wl.v - 70.4) < 0.5, wl


def test_sigma_adds_what_the_fit_cannot_see():
    """sigma_px = √(fit² + model² + (slope · centre σ)² + small-hull²), module settings; the checks
    use the fit's own σ."""
    import math
    img, box, _ = _hull_frame(70.25, 0.06, seed=7)
    st = WaterlineSettings()
    wl = refine_waterline(img, box, settings=st)
    assert wl.found and 0 < wl.fit_sigma_px < 0.1
    h = box[3] - box[1]
    assert h >= st.small_hull_px[1]        # no small-hull term for this box
    centre = st.centre_share * (box[2] - box[0])
    assert wl.u_sigma_px == pytest.approx(centre, rel=1e-12) and centre > 0.5
    want = math.sqrt(wl.fit_sigma_px ** 2 + st.model_sigma_px ** 2 + (0.06 * centre) ** 2)
    assert abs(wl.sigma_px - want) < 0.03 * want, (wl, want)   # (the guide's slope ≈ 0.06)
    # the two shares: the fit's own per frame, the rest kept by the vessel
    assert wl.frame_sigma_px == wl.fit_sigma_px
    assert math.hypot(wl.frame_sigma_px, wl.kept_sigma_px) == pytest.approx(wl.sigma_px, rel=1e-12)
    bare = refine_waterline(img, box, settings=WaterlineSettings(model_sigma_px=0.0, centre_share=0.0))
    assert abs(bare.sigma_px - bare.fit_sigma_px) < 1e-9 and abs(bare.v - wl.v) < 1e-9
    assert bare.kept_sigma_px == 0.0 and bare.u_sigma_px == 0.0
    # a fallback: its whole σ per frame, the centre's σ from its box too
    fb = refine_waterline(img, (0.0, 10.0, 30.0, 14.0), horizon_v=np.full(img.shape[1], 13.8), settings=st)
    assert fb.method == "box-bottom" and fb.frame_sigma_px == fb.sigma_px and fb.kept_sigma_px == 0.0
    assert fb.u_sigma_px == pytest.approx(st.centre_share * 30.0)
    # a box of 4.5 px or less gets all of small_hull_sigma_px, one of 6.25 px half of it
    img, box, _ = _hull_frame(70.3, x0=95.0, x1=101.0, hull_h=2.5, seed=3)
    for top, share in ((66.3, 1.0), (64.55, 0.5)):
        wl = refine_waterline(img, (95.0, top, 101.0, 70.8), settings=st)
        assert wl.found, wl
        want = math.hypot(math.hypot(wl.fit_sigma_px, st.model_sigma_px), share * st.small_hull_sigma_px)
        assert abs(wl.sigma_px - want) < 0.02, (wl, want)


def test_fallbacks():
    flat = np.full((100, 100, 3), 120, np.uint8)
    wl = refine_waterline(flat, (40.0, 40.0, 60.0, 50.0))
    assert (wl.found, wl.method, wl.u, wl.v) == (False, "box-bottom", 50.0, 50.0) and wl.reason
    # hull-down: the box bottom lies on the horizon
    img, box, _ = _hull_frame(70.2)
    hv = np.full(img.shape[1], box[3] - 0.5)
    wl = refine_waterline(img, box, horizon_v=hv)
    assert not wl.found and wl.reason == "hull-down"
    wl = refine_waterline(img, box, scene=FrameScene(horizon_v=hv))
    assert not wl.found
    # boxes at or beyond the image's edges never raise
    for b in [(-30.0, 100.0, -5.0, 130.0), (190.0, 60.0, 230.0, 71.0), (60.0, 110.0, 140.0, 125.0), (5, 5, 5, 9)]:
        assert isinstance(refine_waterline(img, b), Waterline)
    with pytest.raises(ValueError):
        refine_waterline(np.zeros((3, 3, 3, 3)), (0, 0, 1, 1))


def test_wide_boxes_views_and_odd_boxes_in_one_batch():
    """A box wider than ``max_columns`` (its columns spread evenly) is measured like a narrower one;
    a strided view of a frame gives the same numbers as the frame (the pixels are read another
    way); boxes with an infinite or NaN side are refused as outside the image, without warnings."""
    import warnings
    img, box, u_mid = _hull_frame(70.3, 0.02, w=360, x0=30.0, x1=330.0, seed=4)
    st = WaterlineSettings()
    assert 0.5 * (box[2] - box[0]) > 2 * st.max_columns
    wl = refine_waterline(img, box, settings=st)
    assert wl.found and abs(wl.v - (70.3 + 0.02 * (wl.u - u_mid))) <= 0.1, wl
    big = np.zeros((img.shape[0] + 3, img.shape[1] + 7, 3), np.uint8)
    big[:img.shape[0], :img.shape[1]] = img
    view = big[:img.shape[0], :img.shape[1]]
    assert not view.flags.c_contiguous
    odd = [(0.0, 10.0, np.inf, 20.0), (-np.inf, 60.0, 100.0, 71.0), (40.0, 60.0, 50.0, np.nan), (5, 5, 5, 9)]
    boxes = [box, (200.0, 62.0, 260.0, 70.8), (100.0, 66.0, 104.0, 70.6)] + odd
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ours = refine_waterlines(img, boxes, settings=st)
        theirs = refine_waterlines(view, boxes, settings=st)
    assert theirs[:3] == ours[:3] and ours[0] == wl   # (the odd boxes' NaN fields are never equal)
    assert [w.reason for w in ours[3:6]] == [w.reason for w in theirs[3:6]] == ["outside the image"] * 3


def test_batch_median_and_lines_match_their_references():
    """``horizon_curve.masked_median`` (with or without the counts) is np.median of each row's
    entries where masked, NaN for an empty row, also for broadcast and 3-D inputs;
    ``_robust_lines`` (which stops once a fit keeps the same points) is ``_robust_line`` row by row."""
    from seaeye_calib.vision.horizon_curve import masked_median
    from seaeye_calib.vision.waterline import _robust_line, _robust_lines
    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 64):
        a = rng.normal(size=(6, n))
        m = rng.random((6, n)) < 0.6
        m[0] = False
        m[1] = True
        want = np.array([np.median(r[k]) if k.any() else np.nan for r, k in zip(a, m)])
        np.testing.assert_array_equal(masked_median(a, m), want)
        np.testing.assert_array_equal(masked_median(a, m, m.sum(1)), want)
        np.testing.assert_array_equal(masked_median(a[0], m[1]), np.median(a[0]))
        np.testing.assert_array_equal(masked_median(np.broadcast_to(a[1], (3, 6, n)), np.stack([m] * 3)),
                                      np.stack([[np.median(a[1][k]) if k.any() else np.nan for k in m]] * 3))
    x = np.tile(np.arange(-10.0, 10.0), (5, 1))
    y = 50.0 + 0.1 * x + rng.normal(0, 0.2, x.shape)
    y[:, ::6] += rng.choice([-3.0, 4.0], size=y[:, ::6].shape)   # outliers
    y[1] = 50.0 + 0.05 * x[1]                                       # a clean row: kept as is
    mask = np.ones(x.shape, bool)
    b, a = _robust_lines(x, y, mask, np.median(y, axis=1))
    for r in range(len(x)):
        want = _robust_line(x[r], y[r])
        assert (b[r], a[r]) == pytest.approx(want, abs=1e-9), (r, b[r], a[r], want)


def test_grey_input_is_taken_as_linear():
    import cv2
    img, box, u_mid = _hull_frame(70.5, gamma=1.0)  # a linear (e.g. thermal) camera
    wl = refine_waterline(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), box)
    assert wl.found and abs(wl.v - 70.5) < 0.1, wl


# ---------------------------------------------------------------------------- simulated hulls

def waterline_errors(ds, boxes_from="truth", detector=None, max_range_m=5000.0):
    """v − v_true at our u (truth slope applied) for visible targets below ``max_range_m`` with a
    box ≥ 2 px tall; boxes from the truth or from the detector (matched as in ``match_truth``).
    Returns (errors of the found cases, number of cases, number of fallbacks, the found cases'
    v − v_true(W) over their ``sigma_px``)."""
    det = detector or ClassicalDetector()
    errs, n, n_fb, z = [], 0, 0, []
    for img, scene, f in frames_of(ds):
        tg = f["targets"]
        if boxes_from == "truth":
            pairs = [(t, t["box"]) for t in tg]
        else:
            m = match_truth([d.box for d in det.detect(img, scene)], tg, max_range_m=max_range_m)
            pairs = [(tg[j], b) for j, b in m["matches"].items()]
        for t, b in pairs:
            if not (t["visible"] and t["box"] and t["u"] is not None and t["range_m"] < max_range_m):
                continue
            if t["box"][3] - t["box"][1] < 2.0:
                continue
            wl = refine_waterline(img, b, horizon_v=scene.horizon_v)
            n += 1
            if not wl.found:
                n_fb += 1
                continue
            errs.append(wl.v - (t["v"] + (t["waterline_slope"] or 0.0) * (wl.u - t["u"])))
            z.append((wl.v - t["v"]) / wl.sigma_px)   # σ is of the hull centre's point W (slant included)
    return np.asarray(errs), n, n_fb, np.asarray(z)


def _summary(name, errs, n, n_fb, z):
    a = np.abs(errs)
    return (f"{name}: {n} hulls, fallback {n_fb / max(n, 1):.1%}, edge found {len(errs)}: median |dv| "
            f"{np.median(a):.3f} px, p90 {np.percentile(a, 90):.3f} px, median dv {np.median(errs):+.3f} px; "
            f"median |v − v_W|/σ {np.median(np.abs(z)):.2f} (0.67 if σ is right)")


@pytest.fixture(scope="session")
def sim_base(tmp_path_factory):
    return str(tmp_path_factory.getbasetemp() / "sim_detector")


@pytest.mark.parametrize("boxes_from", ["truth", "detector"])
def test_simulated_hulls_thesis_sd(sim_base, boxes_from):
    ds = cached_dataset(sim_base, "thesis-sd", 8, 11)
    errs, n, n_fb, z = waterline_errors(ds, boxes_from)
    msg = _summary(f"thesis-sd seed 11, {boxes_from} boxes", errs, n, n_fb, z)
    print("\n" + msg)
    assert len(errs) >= 20, msg
    assert np.median(np.abs(errs)) <= 0.3, msg
    assert n_fb / n <= 0.5, msg
    # σ says how far v is off: the fit's σ alone gave a median |dv|/σ of 1.2–2 (6 beyond 5 km)
    assert 0.4 <= np.median(np.abs(z)) <= 1.1, msg


@pytest.mark.slow
@pytest.mark.parametrize("preset,frames,seed", [("thesis-sd", 40, 11), ("thesis-sd", 30, 21),
                                                ("fullhd", 20, 12), ("fullhd", 12, 3)])
@pytest.mark.parametrize("boxes_from", ["truth", "detector"])
def test_acceptance_simulated_hulls(sim_base, preset, frames, seed, boxes_from):
    ds = cached_dataset(sim_base, preset, frames, seed)
    errs, n, n_fb, z = waterline_errors(ds, boxes_from)
    msg = _summary(f"{preset} seed {seed}, {boxes_from} boxes", errs, n, n_fb, z)
    print("\n" + msg)
    assert np.median(np.abs(errs)) <= 0.3, msg


def test_batch_equals_one_by_one(sim_base):
    """``refine_waterlines`` (all boxes of a frame at once, as the runner calls it) against
    ``refine_waterline`` box by box on simulated frames with the classical detector's boxes and the
    truth boxes: the same method for (nearly) every box and the same v to float32 rounding of the
    edge fits (a marginal fit may flip between an edge and the fallback)."""
    from seaeye_calib.vision.waterline import refine_waterlines
    ds = cached_dataset(sim_base, "thesis-sd", 8, 11)
    det = ClassicalDetector()
    same, n, dv = 0, 0, []
    for img, scene, f in frames_of(ds):
        boxes = [d.box for d in det.detect(img, scene)] + [t["box"] for t in f["targets"] if t["box"]]
        boxes += [(-30.0, 100.0, -5.0, 130.0), (5, 5, 5, 9)]  # fallbacks mixed in
        batch = refine_waterlines(img, boxes, horizon_v=scene.horizon_v)
        for b, wb in zip(boxes, batch):
            w1 = refine_waterline(img, b, horizon_v=scene.horizon_v)
            n += 1
            same += w1.method == wb.method
            if w1.found and wb.found:
                dv.append(abs(w1.v - wb.v))
            elif not w1.found and not wb.found:
                assert (w1.u, w1.v) == (wb.u, wb.v)
    assert n >= 20 and same >= 0.95 * n, (same, n)
    print(f"batch vs one by one: {same} of {n} the same method, |dv| median {np.median(dv):.1e} px, max {np.max(dv):.1e} px")
    assert np.median(dv) < 1e-4 and np.max(dv) < 0.01, (np.median(dv), np.max(dv))
    assert refine_waterlines(img, []) == []
