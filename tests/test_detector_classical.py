"""ClassicalDetector: recall and false detections on simulated frames, frames without vessels, a
scene drawn here with a different sea (not the simulator's), and the API's edge cases.

The default run uses small datasets (thesis-sd, 8 frames; fullhd, 3 frames) made once per session;
``-m slow`` runs the acceptance figures of docs/detector.md on larger ones: 8 sets the detector
was tuned on (both presets, four seeds each, 14 targets on four of them) and 28 fresh ones it was
not (seeds 14–28, both presets, 14 targets), those where the goal is not met held as xfail.
Numbers are printed (``-s``, pooled after the last set) and repeated in assertion messages.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
import pytest

from seaeye_calib.vision.detection import Detection, FrameScene
from seaeye_calib.vision.detector_classical import ClassicalDetector, ClassicalSettings, box_iou, match_truth


# ----------------------------------------------------------------------------- shared datasets

@functools.lru_cache(maxsize=None)
def cached_dataset(base: str, preset: str, frames: int, seed: int, **options) -> Path:
    """A simulated dataset under ``base`` (made once per process; the waterline tests reuse it)."""
    from seaeye_calib.sim import simulate_dataset
    out = Path(base) / f"{preset}_{frames}_{seed}"
    if not (out / "truth.json").exists():
        simulate_dataset(out, preset, frames=frames, seed=seed, **options)
    return out


def frames_of(ds: Path):
    """(image, FrameScene, truth frame) for each frame of a dataset, the scene from the true camera
    at the frame's true attitude (what the runner builds from the calibrated camera)."""
    import cv2

    from seaeye_calib.camera_file import camera_from_dict
    from seaeye_calib.estimate.scene import frame_scene
    truth = json.loads((ds / "truth.json").read_text())
    cam = camera_from_dict(truth["camera"]).camera
    for f in truth["frames"]:
        img = cv2.imread(str(ds / f["file"]), cv2.IMREAD_COLOR)
        scene = frame_scene(cam, np.radians(f["pitch_deg"]), np.radians(f["roll_deg"]))
        yield img, scene, f


def score_dataset(ds: Path, detector=None) -> dict:
    """Recall (all visible targets below 5 km; and those with a box ≥ 2 px tall and wide) and false
    detections of ``detector`` on a dataset (rule: ``match_truth``)."""
    det = detector or ClassicalDetector()
    tot = dict(n_eval=0, tp=0, n_eval2=0, tp2=0, fp=0, n_det=0, frames=0)
    for img, scene, f in frames_of(ds):
        boxes = [d.box for d in det.detect(img, scene)]
        m = match_truth(boxes, f["targets"])
        m2 = match_truth(boxes, f["targets"], min_box_px=2.0)
        tot["n_eval"] += m["n_eval"]
        tot["tp"] += m["tp"]
        tot["n_eval2"] += m2["n_eval"]
        tot["tp2"] += m2["tp"]
        tot["fp"] += m["fp"]
        tot["n_det"] += m["n_det"]
        tot["frames"] += 1
    tot["recall"] = tot["tp"] / max(tot["n_eval"], 1)
    tot["recall_2px"] = tot["tp2"] / max(tot["n_eval2"], 1)
    tot["fp_rate"] = tot["fp"] / max(tot["n_det"], 1)
    return tot


def _fmt(name, r):
    return (f"{name}: {r['frames']} frames, recall {r['recall']:.1%} ({r['tp']}/{r['n_eval']}), "
            f"recall of boxes ≥ 2 px {r['recall_2px']:.1%} ({r['tp2']}/{r['n_eval2']}), "
            f"false detections {r['fp_rate']:.1%} ({r['fp']}/{r['n_det']})")


@pytest.fixture(scope="session")
def sim_base(tmp_path_factory):
    return str(tmp_path_factory.getbasetemp() / "sim_detector")


@pytest.fixture(scope="session")
def sd_small(sim_base):
    return cached_dataset(sim_base, "thesis-sd", 8, 11)


@pytest.fixture(scope="session")
def hd_small(sim_base):
    return cached_dataset(sim_base, "fullhd", 3, 12)


# ------------------------------------------------------------------------------ simulated frames

@pytest.mark.parametrize("dataset, name", [("sd_small", "thesis-sd seed 11"), ("hd_small", "fullhd seed 12")])
def test_recall_and_false_detections(dataset, name, request):
    r = score_dataset(request.getfixturevalue(dataset))
    msg = _fmt(name, r)
    print("\n" + msg)
    assert r["recall_2px"] >= 0.85, msg
    assert r["fp_rate"] <= 0.08, msg


def test_frames_without_vessels_have_no_detection():
    """The same sky, sea and sensor noise as a simulated frame, without its vessels."""
    from seaeye_calib import sim
    from seaeye_calib.estimate.scene import frame_scene
    det = ClassicalDetector()
    scn = sim.build_scenario(sim.get_preset("thesis-sd"), sim.SimOptions.from_kwargs(frames=40, seed=21))
    fr = sim.FrameRenderer(scn)
    n = 0
    for i in (0, 13, 27):
        rf = fr.render(i, vessels=False)
        scene = frame_scene(scn.camera, np.radians(rf.state.pitch_deg), np.radians(rf.state.roll_deg))
        d = det.detect(rf.image_bgr, scene)
        n += len(d)
        assert d == [], f"frame {i}: {[x.box for x in d]}"
    print(f"\nvessel-free simulated frames: {n} detections in 3 frames")


# ---------------------------------------------------------------- a scene drawn here (not the sim)

def _flat_sea_scene(w, h, horizon_row, tilt, cam_height_m=25.0, focal_px=None):
    """FrameScene of a flat sea seen by a pinhole camera: horizon v_h(u) = row + tilt·(u − w/2);
    an upright object of A m at waterline row v is A·(v − v_h)/H px tall (similar triangles)."""
    f = focal_px or 0.8 * w
    hv = horizon_row + tilt * (np.arange(w) - w / 2)

    def ppm(u, v):
        dv = np.asarray(v, float) - np.interp(np.asarray(u, float), np.arange(w), hv)
        return np.where(dv > 0, dv / cam_height_m, np.nan)

    def rng(u, v):
        dv = np.asarray(v, float) - np.interp(np.asarray(u, float), np.arange(w), hv)
        return np.where(dv > 0, f * cam_height_m / np.maximum(dv, 1e-9), np.nan)

    return FrameScene(horizon_v=hv, px_per_m=ppm, range_m=rng)


def _drawn_frame(seed=0, w=704, h=576, boats=(), rough=1.0):
    """A synthetic frame unlike the simulator's: sky gradient with soft cloud bands, a sea whose
    brightness falls with depression, a random plane-wave texture growing towards the camera,
    Gaussian noise, a tilted horizon, and dark or bright rectangles (boats: (u0, v_bottom, width,
    height, level, superstructure(width, height) or None)), area-sampled, 8-bit BGR. ``rough``
    scales the texture's growth towards the camera (3: a rough, glittering near sea)."""
    import cv2
    rng = np.random.default_rng(seed)
    tilt = 0.03
    horizon = 150.0
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    hv = horizon + tilt * (uu - w / 2)
    d = vv - hv
    sky = 205 - 40 * np.clip(-d / 150, 0, 1) + 6 * np.sin(uu / 37.0 + 0.3 * vv / 11.0) * np.clip(-d / 60, 0, 1)
    depth = np.clip(d, 0, None)
    sea = 150 - 60 * (1 - np.exp(-depth / 120))
    tex = np.zeros_like(sea)
    for _ in range(12):
        k = rng.uniform(0.05, 0.5)
        th = rng.uniform(-0.5, 0.5)
        tex += np.sin(k * (uu * np.sin(th) + vv * 3 * np.cos(th)) + rng.uniform(0, 6.3))
    sea = sea + tex * (0.6 + 6 * rough * (1 - np.exp(-depth / 80)))
    cover = np.clip(d + 0.5, 0, 1)  # area-sampled horizon
    img = (1 - cover) * sky + cover * sea
    truth = []
    for (u0, vb, bw, bh, level, sup) in boats:
        for (x0, y1, ww, hh) in ([(u0, vb, bw, bh)] + ([(u0 + 0.3 * bw, vb - bh, sup[0], sup[1])] if sup else [])):
            xa = np.clip(np.minimum(uu + 0.5, x0 + ww) - np.maximum(uu - 0.5, x0), 0, 1)
            ya = np.clip(np.minimum(vv + 0.5, y1) - np.maximum(vv - 0.5, y1 - hh), 0, 1)
            a = xa * ya
            img = (1 - a) * img + a * level
        top = vb - bh - (sup[1] if sup else 0)
        truth.append((u0, top, u0 + bw, vb))
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    img = img + rng.normal(0, 1.5, img.shape)
    grey = np.clip(np.round(img), 0, 255).astype(np.uint8)
    bgr = np.dstack([np.clip(grey.astype(int) + 12, 0, 255), grey, np.clip(grey.astype(int) - 10, 0, 255)]).astype(np.uint8)
    return bgr, _flat_sea_scene(w, h, horizon, tilt), truth


@pytest.mark.parametrize("hfov_deg, height_m", [(30.0, 10.0), (50.0, 10.0), (30.0, 25.0)])
def test_real_surf_frames_with_a_nominal_camera(hfov_deg, height_m):
    """39 real infrared frames of a vessel-free sea with breaking waves (shared/data/ir_horizon,
    written by nobody on this project), their hand-labelled horizons, and a pinhole camera of the
    given field of view and height (the set has no calibration) for the range and size rules:
    every detection is false. Without a camera the detector finds ~11 per frame there — the dark
    sea between the foam lines, 3–4 % darker than its rows — and the rules a camera enables (a
    blob nearer than 1.5 km needs a 15 % contrast; sizes in metres) are what remove them."""
    from conftest import shared
    from seaeye_calib.geometry import earth
    d = shared("ir_horizon")
    import cv2
    det = ClassicalDetector()
    w = 384
    f = 0.5 * w / np.tan(np.radians(0.5 * hfov_deg))
    r_eff = float(earth.effective_radius_m())
    dip = float(earth.dip_rad(height_m, r_eff))
    n_det = n_frames = 0
    for line in (d / "labels.jsonl").read_text().splitlines():
        lab = json.loads(line)
        img = cv2.imread(str(d / "images" / Path(lab["raw_file"]).name), cv2.IMREAD_COLOR)
        assert img is not None and img.shape[1] == w
        hv = np.interp(np.arange(w), lab["x_coordinate"], lab["y_coordinate"]).astype(float)

        def range_m(u, v, hv=hv):
            dv = np.asarray(v, float) - np.interp(np.asarray(u, float), np.arange(w), hv)
            s = np.asarray(earth.range_of_depression(dip + np.maximum(dv, 0.0) / f, height_m, r_eff))
            return np.where(dv > 0, s, np.nan)

        scene = FrameScene(horizon_v=hv, px_per_m=lambda u, v, r=range_m: f / r(u, v), range_m=range_m)
        n_det += len(det.detect(img, scene))
        n_frames += 1
    print(f"\nreal surf frames, hfov {hfov_deg}°, height {height_m} m: {n_det} detections in {n_frames} frames")
    assert n_frames == 39
    assert n_det <= 0.5 * n_frames   # measured 2026-12-21: 9, 4, 12


def test_drawn_scene_boats_found_once_each():
    """Far small boats near the horizon, a near hull with a superstructure (one box), two boats side
    by side with sea between them (two boxes), a bright boat; nothing else."""
    boats = [
        (100.0, 158.3, 14.0, 4.0, 40.0, None),        # far, small
        (300.0, 170.6, 40.0, 9.0, 30.0, (12.0, 10.0)),  # hull + superstructure
        (480.0, 195.2, 30.0, 12.0, 35.0, None),       # two boats side by side …
        (520.0, 195.8, 28.0, 12.0, 35.0, None),       # … 10 px apart
        (200.0, 230.4, 30.0, 14.0, 250.0, None),      # bright
    ]
    img, scene, truth = _drawn_frame(seed=4, boats=boats)
    dets = ClassicalDetector().detect(img, scene)
    boxes = [d.box for d in dets]
    matched = [max((box_iou(t, b) for b in boxes), default=0.0) for t in truth]
    msg = f"truth {np.round(truth, 1).tolist()}\ndetections {np.round(boxes, 1).tolist()}\nbest IoU {np.round(matched, 2)}"
    print("\ndrawn scene: " + msg.replace("\n", "; "))
    assert all(m >= 0.5 for m in matched), msg
    assert len(dets) == len(truth), msg
    assert all(0.0 <= d.score <= 1.0 for d in dets)


def _rough_sea_counts(seeds, *settings):
    """Detections in the drawn rough near sea without a vessel, per seed, for each settings dict."""
    out = []
    for seed in seeds:
        img, scene, _ = _drawn_frame(seed=seed, boats=(), rough=4.0)
        out.append([len(ClassicalDetector(ClassicalSettings(**kw)).detect(img, scene)) for kw in settings])
    return out


def _rule_finds_the_hull(hull, off: dict) -> bool:
    """The drawn hull (rough near sea, seed 3) is found (IoU ≥ 0.5) by default and missed (< 0.3)
    with the settings ``off``."""
    img, scene, truth = _drawn_frame(seed=3, boats=hull, rough=4.0)
    iou = lambda dets: max((box_iou(d.box, truth[0]) for d in dets), default=0.0)
    return (iou(ClassicalDetector().detect(img, scene)) >= 0.5
            and iou(ClassicalDetector(ClassicalSettings(**off)).detect(img, scene)) < 0.3)


def test_a_big_dark_hull_in_rough_sea_is_strong_by_its_mean():
    """A 60 × 30 px dark hull in a rough near sea (σ ≈ 11 grey levels there, its darkest pixel
    z ≈ −13: below the roughness-scaled seed threshold) is found by its mean |z| (``k_mean_dark``)
    and missed without that rule; the same rough sea without the hull gets no detection from it
    (its troughs are as dark, but bands: ``aspect_mean_dark``)."""
    assert _rule_finds_the_hull([(300.0, 225.0, 60.0, 30.0, 40.0, None)], {"k_mean_dark": 0.0})
    for seed, n in enumerate(_rough_sea_counts(range(6), {}, {"k_mean_dark": 0.0})):
        assert n[0] == n[1], (seed, n)


@pytest.mark.parametrize("height_px", [8.0, 12.0])
def test_a_long_low_hull_in_rough_sea_is_strong_by_its_flat_dark_tone(height_px):
    """An 84 px long, 8–12 px high dark hull (7–10 × as wide as high) in a rough near sea is found
    by its Weber contrast and flat tone (``weber_band_dark``, ``plateau_band_dark``; fullhd seed 32's
    fishing boat at 340 m, missed in 8 of 16 frames) and missed without that rule — it is too wide
    for ``aspect_mean_dark`` and its darkest pixel under the roughness-scaled seed threshold. The
    rough sea alone gets no detection from it: its troughs reach that contrast (Weber 0.44 over
    103 × 14 px on seed 2) but peak in their middle."""
    assert _rule_finds_the_hull([(280.0, 240.0, 84.0, height_px, 40.0, None)], {"weber_band_dark": 0.0})
    counts = _rough_sea_counts(range(8), {}, {"weber_band_dark": 0.0}, {"plateau_band_dark": 0.0})
    for seed, n in enumerate(counts):
        assert n[0] == n[1], (seed, n)
    assert counts[2][2] > counts[2][0], "the trough that the flat-tone test is there for is gone from the drawn sea"


def test_a_near_small_boat_with_a_dark_hull_and_a_bright_cabin_is_not_faint():
    """A boat at ~1 km, a 24 × 3 px hull 18 grey levels darker than the sea and a 5 × 2 px cabin 45
    brighter: Weber contrast 0.07 as a whole, below the near rule's 0.15, and no pixel past its
    peak threshold, but a dark and a bright part each past 6σ (``near_bipolar_z``): kept, and
    rejected as "faint near" without that exemption."""
    vb, u0 = 163.0, 300.0
    boats = [(u0, vb, 24.0, 3.0, 126.0, None), (u0 + 6, vb - 3.0, 5.0, 2.0, 189.0, None)]
    img, scene, _ = _drawn_frame(seed=2, boats=boats)
    boat = (u0, vb - 5.0, u0 + 24.0, vb)
    assert 900 < float(scene.range_m(u0 + 12, vb)) < 1100
    found = lambda s: max((box_iou(d.box, boat) for d in ClassicalDetector(s).detect(img, scene)), default=0.0)
    assert found(ClassicalSettings()) >= 0.5
    assert found(ClassicalSettings(near_bipolar_z=0.0)) < 0.3


def test_detect_drops_what_inside_another_marks(monkeypatch):
    """The wiring of step 8's inside-box rule: with a rule that marks every kept box but the first
    as a part, the drawn scene's five boats come out as one detection, and the debug record
    gives the reason."""
    import seaeye_calib.vision.detector_classical as dc
    boats = [(100.0, 158.3, 14.0, 4.0, 40.0, None), (300.0, 170.6, 40.0, 9.0, 30.0, (12.0, 10.0)),
             (480.0, 195.2, 30.0, 12.0, 35.0, None), (200.0, 230.4, 30.0, 14.0, 250.0, None)]
    img, scene, _ = _drawn_frame(seed=4, boats=boats)
    det = ClassicalDetector()
    assert len(det.detect(img, scene)) == 4
    calls = []

    def all_but_first(x0, y0, x1, y1, f=1.0, **rules):
        calls.append((f, rules))
        out = np.ones(len(x0), bool)
        out[0] = False
        return out

    monkeypatch.setattr(dc, "_inside_another", all_but_first)
    assert len(det.detect(img, scene, debug=True)) == 1
    assert calls == [(1.0, {"mast_share": 0.25, "mast_tall": 1.5})]
    assert sum(c["reason"] == "inside another" for c in det.last_debug["candidates"]) == 3


def test_a_light_on_a_dark_hull_is_no_crash():
    """A 2×2 px bright spot on a dark hull (a lit window, a life-ring) is a bright component of its
    own that the dark hull's closing covers; the combined label image then lacks its label (the
    highest one), which made the candidates' statistics index past their end (IndexError)."""
    boats = [(300.0, 190.6, 60.0, 12.0, 90.0, None)]
    img, scene, (hull,) = _drawn_frame(seed=0, boats=boats)
    img[184:186, 330:332] = 255
    dets = ClassicalDetector().detect(img, scene)
    assert max(box_iou(d.box, hull) for d in dets) >= 0.5, [d.box for d in dets]


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("side", ["left", "right"])
def test_a_hull_cut_by_the_frame_side_is_found_whole(seed, side):
    """A dark hull 60 px long at ~345 m, half of it beyond the frame's side, with a superstructure:
    found as one box on its visible part. With the replicated wide window alone (edge_sharpness 0)
    the hull is its own background at the side and only fragments come out."""
    u0 = -30.0 if side == "left" else 704.0 - 30.0
    img, scene, (hull,) = _drawn_frame(seed=seed, boats=[(u0, 180.6, 60.0, 10.0, 70.0, (20.0, 8.0))])
    hull = (max(hull[0], -0.5), hull[1], min(hull[2], 703.5), hull[3])
    best = lambda **kw: max((box_iou(d.box, hull) for d in ClassicalDetector(**kw).detect(img, scene)), default=0.0)
    assert best() >= 0.8
    assert best(edge_sharpness=0.0) < 0.5


def test_sea_darkening_towards_the_side_is_no_vessel():
    """The sea 25 % darker at the frame's left side, fading over ~60 px (its sky reflection): the
    mirrored wide window calls it dark, and the inner-end sharpness gate (edge_sharpness) keeps it
    out: the darkening fades along the row, it has no sharp end."""
    img, scene, _ = _drawn_frame(seed=0)
    gain = 1.0 - 0.25 * np.exp(-np.arange(img.shape[1]) / 60.0)
    sea = (np.arange(img.shape[0]) > 152)[:, None, None]
    img = np.where(sea, img * gain[None, :, None], img).clip(0, 255).astype(np.uint8)
    assert ClassicalDetector().detect(img, scene) == []
    assert len(ClassicalDetector(edge_sharpness=1e-6).detect(img, scene)) >= 1


def _plain_hd_frame(seed, boats, w=1920, h=1080, horizon=300.0):
    """A 1080p frame: sky, a sea darkening with depression, a wave texture growing towards the
    camera, blur 0.7 px and noise σ 1.5; boats (u0, v_bottom, width, height, Δ grey level) added
    area-sampled; the scene of a flat sea (horizon straight at ``horizon``, 10 rows below it 3.8 km)."""
    import cv2
    rng = np.random.default_rng(seed)
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = vv - horizon
    img = np.where(d < -0.5, 195 - 30 * np.clip(-d / 200, 0, 1), 150 - 50 * (1 - np.exp(-np.clip(d, 0, None) / 150)))
    img = img + np.clip(d, 0, None) / 20 * np.sin(0.3 * uu + 2.1 * vv + rng.uniform(0, 6))
    for (u0, vb, bw, bh, dl) in boats:
        xa = np.clip(np.minimum(uu + 0.5, u0 + bw) - np.maximum(uu - 0.5, u0), 0, 1)
        ya = np.clip(np.minimum(vv + 0.5, vb) - np.maximum(vv - 0.5, vb - bh), 0, 1)
        img = img + xa * ya * dl
    img = cv2.GaussianBlur(img, (0, 0), 0.7) + rng.normal(0, 1.5, img.shape)
    g = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return np.dstack([g, g, g]), _flat_sea_scene(w, h, horizon, 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_small_far_boat_in_a_downscaled_band_is_found_by_the_fine_strip(seed):
    """1080p: the band is searched at ×2, where a 3 × 2 px boat 15 grey levels dark at 3.9 km is a
    1.5 × 1 px blob under the seed threshold; the far strip at full resolution (``fine_strip_m``)
    finds it, its box within 1.5 px (the blur spreads it). A 4 px boat beside it both passes find, and it is boxed
    once; a frame without boats stays empty."""
    boats = [(600.3, 310.4, 3.0, 2.0, -15.0), (1250.6, 309.2, 4.0, 2.0, -15.0)]
    img, scene = _plain_hd_frame(seed, boats)
    coarse = ClassicalDetector(fine_strip_m=0.0).detect(img, scene)
    both = ClassicalDetector().detect(img, scene)
    near = lambda dets, u: [d.box for d in dets if abs(0.5 * (d.box[0] + d.box[2]) - u) < 6]
    assert near(coarse, 601.8) == [] and len(near(coarse, 1252.6)) == 1
    (small,) = near(both, 601.8)
    assert np.allclose(small, (600.3, 308.4, 603.3, 310.4), atol=1.5), small   # (the blur spreads it)
    assert near(both, 1252.6) == near(coarse, 1252.6)
    assert len(both) == 2
    img, scene = _plain_hd_frame(seed, [])
    assert ClassicalDetector().detect(img, scene) == []


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drawn_scene_without_boats(seed):
    img, scene, _ = _drawn_frame(seed=seed)
    dets = ClassicalDetector().detect(img, scene)
    assert dets == [], [d.box for d in dets]


# ------------------------------------------------------------------------------------ the API

def test_interface_and_inputs():
    img, scene, truth = _drawn_frame(seed=5, boats=[(300.0, 175.3, 40.0, 8.0, 30.0, None)])
    det = ClassicalDetector()
    assert det.name == "classical"
    d_bgr = det.detect(img, scene)
    assert len(d_bgr) == 1 and isinstance(d_bgr[0], Detection) and d_bgr[0].label == "boat"
    x0, y0, x1, y1 = d_bgr[0].box
    assert x0 < x1 and y0 < y1
    # grey and 16-bit input give the same answer (within a pixel)
    import cv2
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    d_grey = det.detect(grey, scene)
    d_16 = det.detect(img.astype(np.uint16) * 257, scene)
    for d in (d_grey, d_16):
        assert len(d) == 1 and box_iou(d[0].box, d_bgr[0].box) > 0.8
    # no scene at all: the whole frame is searched, pixel filters only; no crash
    assert isinstance(det.detect(img, FrameScene()), list)
    assert isinstance(det.detect(img, None), list)
    # no answer carried between frames
    assert det.detect(img, scene) == d_bgr
    # tiny and odd inputs
    assert det.detect(np.zeros((8, 8), np.uint8), FrameScene()) == []
    with pytest.raises(ValueError):
        det.detect(np.zeros((4, 4, 4, 4), np.uint8), scene)
    # settings by object or keyword
    assert ClassicalDetector(ClassicalSettings(k_high=7.0)).settings.k_high == 7.0
    assert ClassicalDetector(k_high=7.0).settings.k_high == 7.0


def test_horizon_rows_partly_missing():
    """Horizon NaN in some columns (out of the image there): filled, no failure."""
    img, scene, truth = _drawn_frame(seed=6, boats=[(300.0, 175.3, 40.0, 8.0, 30.0, None)])
    hv = scene.horizon_v.copy()
    hv[:100] = np.nan
    d = ClassicalDetector().detect(img, FrameScene(horizon_v=hv, px_per_m=scene.px_per_m, range_m=scene.range_m))
    assert len(d) == 1 and box_iou(d[0].box, truth[0]) > 0.5


def test_bottom_steps_cut_two_waterlines_not_a_slanted_hull():
    """A far vessel behind a near one: its bottom outline steps, blurred over up to three columns
    between level stretches (seen: 13, 12, 11, 9 on thesis-sd); a slanted hull's changes as much
    everywhere and is not cut."""
    from seaeye_calib.vision.detector_classical import _bottom_steps
    blurred = np.array([13.0] * 8 + [12.0, 11.0] + [9.0] * 8)
    assert _bottom_steps(blurred, 2.0) == [10]                 # after the steepest column (11 → 9)
    # two neighbouring jumps above the threshold are one step, cut at the steeper
    assert _bottom_steps(np.array([13.0] * 8 + [10.0] + [6.0] * 8), 2.0) == [9]
    assert _bottom_steps(np.array([5.0] * 6 + [9.0] * 6), 2.0) == [6]
    assert _bottom_steps(np.round(0.7 * np.arange(20.0)), 2.0) == []
    assert _bottom_steps(blurred, 4.5) == []                    # a 4-row step below the threshold
    # level on one side only: a hull's bow rising to its stem is not two vessels
    assert _bottom_steps(np.array([9.0, 10.0, 11.0, 12.0, 13.0, 12.0, 11.0, 9.0] + [9.0] * 6), 2.0) == []
    # a notch (one column of the bottom row missing where a hull's dark and bright parts meet,
    # seen on thesis-sd seed 19: 8 … 8, 7, 4, 6, 7 … 7) is no step: the level is the same beyond it
    assert _bottom_steps(np.array([8.0] * 6 + [7.0, 4.0, 6.0] + [7.0] * 8), 2.0) == []
    assert _bottom_steps(np.array([8.0] * 8 + [4.0] + [8.0] * 8), 2.0) == []
    # … but a step blurred over the columns next to the cut is seen by the level 3 columns out
    # (next to the cut the medians differ by 3, 3 columns out by 4)
    assert _bottom_steps(blurred, 3.5) == [10]


def test_a_boat_in_front_of_a_long_ship_is_cut_out_with_its_own_parts():
    """A boat (rows 14–25, columns 20–34) in front of a long ship (rows 10–20, columns 0–59), one
    group: the bottom outline steps down and up at the boat's ends. The boat's box is its own
    part, not the ship's hull above it, and the ship is one box over all its columns (not a piece
    each side of the boat); when boat and ship are one part, the columns decide."""
    from seaeye_calib.vision.detector_classical import _Blob, _split_by_bottom
    lab = np.zeros((30, 60), np.int64)
    lab[10:21, 0:60] = 1
    lab[14:26, 20:35] = 2
    group = (lab > 0).astype(np.int64)
    blob = _Blob(10, 25, 0, 59, [1, 2])
    _, out = _split_by_bottom(group, [blob], 0.15, lab=lab)
    boxes = sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    assert boxes == [(10, 20, 0, 59), (14, 25, 20, 34)], boxes
    # one part: the boat's columns are its piece, ship rows above it included; the ship's two
    # ends, on one waterline, are one box
    _, out = _split_by_bottom(group, [blob], 0.15, lab=group)
    boxes = sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    assert boxes == [(10, 20, 0, 59), (10, 25, 20, 34)], boxes
    # the boat at 15 of 60 columns is a quarter of its piece, not of the group: cut (the rule
    # that judged each cut against the whole group's width kept it merged)
    lab2 = np.zeros((30, 60), np.int64)
    lab2[10:21, 0:60] = 1
    lab2[14:26, 45:57] = 2   # 12 columns near the right end: 12 < ¼ · 60, ≥ ¼ of its piece (45…59)
    group2 = (lab2 > 0).astype(np.int64)
    _, out = _split_by_bottom(group2, [_Blob(10, 25, 0, 59, [1, 2])], 0.15, lab=lab2)
    assert sorted((b.d0, b.d1, b.u0, b.u1) for b in out) == [(10, 20, 0, 59), (14, 25, 45, 56)]
    # a boat 8 columns from the ship's end, one part with it (fullhd seed 17, a fishing boat's
    # mast on a ferry's hull): the cut at its far side fits only once the near side's cut has
    # narrowed the piece; the ship's end then joins the ship
    group3 = np.zeros((30, 63), np.int64)
    group3[10:21, :] = 1
    group3[14:26, 47:55] = 1
    _, out = _split_by_bottom(group3, [_Blob(10, 25, 0, 62, [1])], 0.15, lab=group3)
    assert sorted((b.d0, b.d1, b.u0, b.u1) for b in out) == [(10, 20, 0, 62), (10, 25, 47, 54)]
    # the biggest step first: an 8-row step at column 45 and a 3-row one at 30 both fit that way;
    # taken left to right, the piece from 30 on is too wide for the cut at 45 (15 < ¼ · 70)
    group4 = np.zeros((30, 100), np.int64)
    group4[10:21, 0:30] = 1
    group4[10:24, 30:45] = 1
    group4[10:16, 45:100] = 1
    _, out = _split_by_bottom(group4, [_Blob(10, 23, 0, 99, [1])], 0.15)
    assert sorted((b.u0, b.u1) for b in out) == [(0, 29), (30, 44), (45, 99)]


def test_a_narrow_boat_in_front_of_a_ship_is_cut_out_as_a_tooth_of_the_bottom_outline():
    """A boat 8 columns wide (rows 14–25, columns 26–33) in front of a 60-column ship (rows 10–20),
    one part with it: the boat is narrower than the split's minimum share of the piece its far
    cut lies in, so without ``_teeth`` it stays with the ship's right end; the outline's lower
    stretch between two steps, with the ship's level on both sides, is cut out, its rows above
    the ship's bottom row going to the ship (session 9, fullhd seed 17: the boat's box reached up
    to the ship's top and missed the boat). A hull whose bottom is lower than its short ends (bow
    and stern rising) is not cut."""
    from seaeye_calib.vision.detector_classical import _Blob, _split_by_bottom
    group = np.zeros((30, 60), np.int64)
    group[10:21, :] = 1
    group[14:26, 26:34] = 1
    blob = _Blob(10, 25, 0, 59, [1])
    boxes = lambda out: sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    st = ClassicalSettings()
    _, out = _split_by_bottom(group, [blob], st.split_step, lab=group, tooth=st.tooth_outer)
    assert boxes(out) == [(10, 20, 0, 59), (20, 25, 26, 33)], boxes(out)
    _, out = _split_by_bottom(group, [blob], st.split_step, lab=group, tooth=0.0)
    assert all(b[2:] != (26, 33) for b in boxes(out)), boxes(out)
    # a hull (columns 4–55, bottom row 20) whose ends (4 columns each) rise to row 15: one vessel
    hull = np.zeros((30, 60), np.int64)
    hull[10:16, :] = 1
    hull[10:21, 4:56] = 1
    _, out = _split_by_bottom(hull, [_Blob(10, 20, 0, 59, [1])], st.split_step, lab=hull, tooth=st.tooth_outer)
    assert boxes(out) == [(10, 20, 0, 59)], boxes(out)
    # … which the tooth rule would cut without its share of the sides
    _, out = _split_by_bottom(hull, [_Blob(10, 20, 0, 59, [1])], st.split_step, lab=hull, tooth=0.01)
    assert len(out) > 1, boxes(out)


def test_a_step_between_whole_parts_cuts_a_narrow_piece():
    """A far vessel's end (its own part, 8 columns, bottom 6 rows higher) sticking out beyond a
    nearer ship's (columns 0–49) and touching it: the step is at a column no part crosses, so it
    cuts although the piece is narrower than a quarter of the group (``split_whole_px``; session
    9: thesis-sd seed 19, fullhd seed 18); without that rule, or with both in one part (a ship's
    raised bow, say), the group stays whole."""
    from seaeye_calib.vision.detector_classical import _Blob, _split_by_bottom
    lab = np.zeros((30, 60), np.int64)
    lab[10:21, 0:50] = 1
    lab[8:15, 50:58] = 2
    group = (lab > 0).astype(np.int64)
    blob = lambda: _Blob(8, 20, 0, 57, [1, 2])
    boxes = lambda out: sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    st = ClassicalSettings()
    _, out = _split_by_bottom(group, [blob()], st.split_step, lab=lab, whole_px=st.split_whole_px)
    assert boxes(out) == [(8, 14, 50, 57), (10, 20, 0, 49)], boxes(out)
    _, out = _split_by_bottom(group, [blob()], st.split_step, lab=lab, whole_px=0)
    assert boxes(out) == [(8, 20, 0, 57)], boxes(out)
    _, out = _split_by_bottom(group, [blob()], st.split_step, lab=group, whole_px=st.split_whole_px)
    assert boxes(out) == [(8, 20, 0, 57)], boxes(out)


def test_pieces_on_one_waterline_are_one_hull():
    """A far cargo ship, 18 columns and 7 rows in the work image (fullhd seed 26 at 3.1 km, frame
    0): its dark hull (columns 0–8) and, after two empty columns, its bridge (columns 11–17),
    whose sunlit left face reaches down only to rows 1–2 — a notch of the bottom outline 4 columns
    wide, so the notch test of ``_bottom_steps`` (the level 3 columns out) does not see it and the
    split cuts there: two boxes, the bridge's a false detection. Both pieces end on rows 5–6:
    one waterline, one hull (``rejoin_level``). A far vessel's end on a higher waterline (the
    whole-part cut's case) is still cut."""
    from seaeye_calib.vision.detector_classical import _Blob, _split_by_bottom
    top = [4, 3, 3, 1, 2, 2, 2, 2, 4, -1, -1, 1, 0, 0, 0, 0, 0, 1]
    bot = [5, 5, 5, 6, 5, 5, 5, 5, 5, -1, -1, 1, 2, 5, 5, 5, 5, 4]
    lab = np.zeros((12, 18), np.int64)
    for c, (t, b) in enumerate(zip(top, bot)):
        if t >= 0:
            lab[2 + t:3 + b, c] = 1 if c < 9 else 2
    group = (lab > 0).astype(np.int64)
    blob = lambda: _Blob(2, 8, 0, 17, [1, 2])
    boxes = lambda out: sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    st = ClassicalSettings()
    kw = dict(lab=lab, tooth=st.tooth_outer, whole_px=st.split_whole_px)
    _, out = _split_by_bottom(group, [blob()], st.split_step, rejoin=0.0, **kw)
    assert boxes(out) == [(2, 7, 11, 17), (3, 8, 0, 8)], boxes(out)
    _, out = _split_by_bottom(group, [blob()], st.split_step, rejoin=st.rejoin_level, **kw)
    assert boxes(out) == [(2, 8, 0, 17)], boxes(out)
    # a far vessel's end, its bottom 6 rows higher than the near ship's: two waterlines, cut
    lab2 = np.zeros((30, 60), np.int64)
    lab2[10:21, 0:50] = 1
    lab2[8:15, 50:58] = 2
    _, out = _split_by_bottom((lab2 > 0).astype(np.int64), [_Blob(8, 20, 0, 57, [1, 2])], st.split_step, lab=lab2,
                              whole_px=st.split_whole_px, rejoin=st.rejoin_level)
    assert boxes(out) == [(8, 14, 50, 57), (10, 20, 0, 49)], boxes(out)


def test_a_box_inside_another_ending_above_it_is_a_part():
    from seaeye_calib.vision.detector_classical import _inside_another
    # a ship, a mast on it (inside, ending on its deck), a boat in front (ends below the ship), a part
    # on the ship's waterline (inside, same bottom: kept — it is not "above"), a separate vessel
    boxes = np.array([[100, 50, 200, 80], [150, 52, 152, 60], [120, 70, 140, 90], [110, 60, 130, 80],
                      [300, 50, 320, 60]], float)
    got = _inside_another(*boxes.T, f=1.0)
    assert got.tolist() == [False, True, False, False, False]
    # the mast's top 1 px above the ship's box: still inside (work-pixel rounding); 3 px: not
    boxes[1, 1] = 49.0
    assert _inside_another(*boxes.T, f=1.0)[1]
    boxes[1, 1] = 47.0
    assert not _inside_another(*boxes.T, f=1.0)[1]


def test_a_crane_sticking_up_out_of_a_hull_is_a_part_a_vessel_over_its_deck_is_not():
    """Session 8 (thesis-sd seed 26: a pale cargo ship's red cranes, each its own box, 11 % false
    detections): a narrow tall box standing within another's columns, sticking up out of its top
    and ending inside it above its bottom is a part (``mast_share``, ``mast_tall``); a far vessel
    seen over the deck, as wide as tall, and a tall box ending at the other's bottom row (a boat
    in front) are not; with ``mast_share`` 0 the rule is off."""
    from seaeye_calib.vision.detector_classical import _inside_another
    ship = [100, 50, 200, 80]
    crane = [150, 40, 153, 60]        # 3 wide, 20 tall, top 10 px over the ship's, foot on its deck
    far_vessel = [160, 44, 170, 54]   # 10 × 10 over the deck
    wide_crane = [120, 40, 150, 60]   # tall enough? no: 30 wide (30 % of the ship, and not tall)
    post = [180, 40, 183, 79.5]       # a tall thin box ending at the ship's bottom row
    boxes = np.array([ship, crane, far_vessel, wide_crane, post], float)
    got = _inside_another(*boxes.T, f=1.0, mast_share=0.25, mast_tall=1.5)
    assert got.tolist() == [False, True, False, False, False]
    assert not _inside_another(*boxes.T, f=1.0).any()   # mast_share 0: only boxes wholly inside


def test_parts_link_through_their_group_on_one_waterline():
    """A faint hull beside its bridge and a small sunlit face: the face's bottom is not the
    hull's, so the parts do not link pairwise, but the bridge and the face together lie beside
    the hull on its waterline (thesis-sd seed 15, a tanker at 3.6 km: one box, not two)."""
    from seaeye_calib.vision.detector_classical import ClassicalSettings, _Blob, _merge
    st = ClassicalSettings()
    hull, face, bridge = _Blob(42, 45, 500, 509, [1]), _Blob(42, 43, 512, 513, [2], dark=False), _Blob(39, 44, 514, 517, [3])
    out = _merge([hull, face, bridge], st.merge_gap_px, st.side_bottom)
    assert [(b.d0, b.d1, b.u0, b.u1) for b in out] == [(39, 45, 500, 517)]
    assert sorted(out[0].labels) == [1, 2, 3] and out[0].dark
    # two vessels side by side at different ranges (bottoms 3 rows apart) stay two
    near, far = _Blob(40, 48, 500, 509, [1]), _Blob(41, 45, 512, 520, [2])
    assert len(_merge([near, far], st.merge_gap_px, st.side_bottom)) == 2


def test_a_far_vessel_over_a_near_ones_deck_is_not_its_superstructure():
    """Session 18 (thesis-sd seed 38: a cargo ship at 2.9 km, 13 × 7 px, over a coaster at 425 m,
    28 px tall, 9 rows of sea between them: missed in 23 of 24 frames). Stacked parts link across
    at most 1 px (``stack_gap`` 0): the 0.35 × the taller's height of the first detector linked
    the two, as if the far ship were the coaster's superstructure. A superstructure standing on its
    hull, or 1 px over it, still links."""
    from seaeye_calib.vision.detector_classical import _Blob, _merge
    st = ClassicalSettings()
    boxes = lambda out: sorted((b.d0, b.d1, b.u0, b.u1) for b in out)
    hull, mast = _Blob(70, 97, 12, 74, [1]), _Blob(56, 69, 12, 17, [2], dark=False)   # the coaster
    far = _Blob(46, 52, 13, 25, [3])                                                  # the cargo ship
    got = _merge([hull, mast, far], st.merge_gap_px, st.side_bottom, st.stack_gap)
    assert boxes(got) == [(46, 52, 13, 25), (56, 97, 12, 74)], boxes(got)
    assert len(_merge([hull, mast, far], st.merge_gap_px, st.side_bottom, 0.35)) == 1
    bridge = _Blob(60, 68, 40, 50, [4])   # 1 row over the deck
    assert len(_merge([hull, bridge], st.merge_gap_px, st.side_bottom, st.stack_gap)) == 1


def _paint(img, poly, level, ss=8):
    """``img`` with the polygon ``poly`` ((x, y) in pixel-centre coordinates) of grey ``level``,
    area-sampled (drawn at ×``ss`` and averaged down)."""
    import cv2
    h, w = img.shape[:2]
    m = np.zeros((h * ss, w * ss), np.uint8)
    cv2.fillPoly(m, [np.round((np.asarray(poly, float) + 0.5) * ss).astype(np.int32)], 255)
    a = cv2.resize(m.astype(np.float32) / 255, (w, h), interpolation=cv2.INTER_AREA)[..., None]
    return (1 - a) * img + a * level


@pytest.mark.parametrize("seed", range(4))
def test_a_rolled_far_hull_over_a_near_deck_with_sea_between_is_its_own_vessel(seed):
    """Session 20 (fullhd seed 35: a tanker at 1.3 km over a coaster at 500 m, both rolled, 4 px
    of sea between them in every column; one box over both in 6 frames): the tanker's lowest row
    and the coaster's forecastle, beside it, put their boxes on adjacent rows, and the boxes
    stacked. Parts link only when their pixels come within 2 px; the old box rule boxed both
    as one here in 2 of 6 seeds' frames (measured)."""
    img, scene, _ = _drawn_frame(seed=seed)
    far = [(300, 178), (340, 182), (340, 177), (300, 173)]               # 40 × 5 px, rolled
    near = [(280, 206), (380, 206), (380, 187), (300, 187), (300, 183), (280, 183)]  # its forecastle left of it
    img = np.clip(np.round(_paint(_paint(img.astype(float), far, 60), near, 50)), 0, 255).astype(np.uint8)
    boxes = sorted(tuple(d.box) for d in ClassicalDetector().detect(img, scene))
    assert len(boxes) == 2, boxes
    (fx0, fy0, fx1, fy1), (nx0, ny0, nx1, ny1) = sorted(boxes, key=lambda b: b[1])
    assert abs(fx0 - 299.5) <= 1 and abs(fx1 - 340.5) <= 1 and abs(fy1 - 182.5) <= 1
    assert abs(nx0 - 279.5) <= 1 and abs(nx1 - 380.5) <= 1 and abs(ny0 - 182.5) <= 1


@pytest.mark.parametrize("name,value", [("link_reach", 1.5), ("gap_reach", float("inf")), ("split_whole_px", 2.5)])
def test_pixel_count_settings_are_whole_numbers(name, value):
    with pytest.raises(ValueError, match=name):
        ClassicalSettings(**{name: value})
    assert getattr(ClassicalSettings(**{name: 0}), name) == 0   # 0: off (link_reach) or the least


def test_parts_apart_link_only_through_what_is_not_sea():
    """``_merge`` with ``_Nearness``: boxes that touch link only if their pixels come within
    ``link_reach`` px, or if what lies near both is mostly not sea in the wide residual (|z| ≥ 3
    over ≥ 30 %: a pale superstructure the residual did not keep, between a funnel and its hull,
    fullhd seed 14's ferry). Without it the boxes decide, as before."""
    from seaeye_calib.vision.detector_classical import _Blob, _merge, _Nearness
    st = ClassicalSettings()
    lab = np.zeros((40, 80), np.int64)
    lab[5:8, 20:40] = 1            # a strip, rows 5-7
    lab[14:30, 0:60] = 2           # the hull, rows 14-29 …
    lab[8:30, 60:70] = 2           # … with a raised stern whose top (row 8) touches the strip's box
    blobs = lambda top=7: [_Blob(5, top, 20, 39, [1]), _Blob(8, 29, 0, 69, [2])]
    zw = np.zeros(lab.shape)
    near = lambda: _Nearness(lab, zw, st)
    n = lambda top=7, **kw: len(_merge(blobs(top), st.merge_gap_px, st.side_bottom, st.stack_gap, **kw))
    assert n() == 1                                  # boxes touching: one vessel by the box rule
    assert n(near=near()) == 2                       # 6 rows of sea between the pixels: two
    zw[8:14, 15:45] = 40.0                           # the rows between are a pale superstructure
    assert n(near=near()) == 1
    zw[8:14, 15:45] = 0.0
    lab[8:14, 30] = 1                                # the strip's own pixels reach down to the hull
    assert n(13, near=near()) == 1
    # a part with no pixel left in the label image (a light inside a hull's closing): the box decides
    assert near()(_Blob(5, 7, 20, 39, [1]), _Blob(8, 29, 0, 69, [3]))


def test_match_truth_rules():
    tg = [dict(box=[100, 50, 140, 60], u=120, v=60, visible=True, range_m=2000.0, transmittance=0.9),
          dict(box=[300, 50, 301.5, 51], u=300.7, v=51, visible=True, range_m=4000.0, transmittance=0.9),
          dict(box=[500, 50, 520, 55], u=510, v=55, visible=True, range_m=9000.0, transmittance=0.5)]
    # one good box, a second box on the same vessel, a tiny far one (W rule), one on a far target
    m = match_truth([(101, 49, 139, 61), (130, 50, 140, 60), (299, 49, 303, 52), (500, 50, 520, 55)], tg)
    assert (m["n_eval"], m["tp"], m["fp"], m["neutral"]) == (2, 2, 1, 1)
    m2 = match_truth([(101, 49, 139, 61)], tg, min_box_px=2.0)
    assert (m2["n_eval"], m2["tp"]) == (1, 1)
    # the simulator's d′: below the bar a target is not evaluated, a box on it neutral; no d′ counts as seen
    tg[0]["contrast_snr"], tg[1]["contrast_snr"] = 3.0, None
    m3 = match_truth([(101, 49, 139, 61), (299, 49, 303, 52)], tg, min_contrast_snr=5.0)
    assert (m3["n_eval"], m3["tp"], m3["fp"], m3["neutral"]) == (1, 1, 0, 1)
    assert box_iou((0, 0, 2, 2), (1, 1, 3, 3)) == pytest.approx(1 / 7)


# ------------------------------------------------------------------------------ acceptance (slow)

_FRESH = pytest.mark.xfail(strict=False, reason=(
    "not met on seeds the detector was not tuned on (docs/detector.md): vessels merged with another "
    "one they touch in the image (most misses), 2 px tugs, near multi-tone ships in fragments"))
_MERGED_CARGO = pytest.mark.xfail(strict=False, reason=(
    "known limit (docs/detector.md): a cargo ship at 4 km merges with a nearer vessel"))


# never used in tuning (docs/detector.md); fresh thesis-sd seed 21 would share the tuning set's camera,
# sea and weather (a scenario's all but its fleet come from the seed), so thesis-sd takes 26 for it;
# thesis-sd 27, 28 and fullhd 26, 27 were drawn after session 8's rules
_FRESH_SEEDS = (14, 15, 16, 17, *range(18, 29))


def _seeds(text: str) -> tuple[int, ...]:
    """"35-40,47" → (35, …, 40, 47)."""
    out = []
    for part in filter(None, (x.strip() for x in text.split(","))):
        a, _, b = part.partition("-")
        out += range(int(a), int(b or a) + 1)
    return tuple(out)


# more fresh seeds, both presets, for a measurement (the sets drawn after session 19: 35–40, 41–46
# and 47–52): SEAEYE_DETECTOR_SEEDS=41-52 pytest -m slow … -k "acceptance and extra"
_EXTRA_SEEDS = _seeds(os.environ.get("SEAEYE_DETECTOR_SEEDS", ""))
_POOLED: dict = {}   # (preset, frames, seed) → (score_dataset's result, fresh?), over the sets run so far
# fresh sets that meet the goal (measured 2026-12-22, session 9: thesis-sd 24 met it, 90.3 % / 0.9 %;
# thesis-sd 26 no longer does, 95.2 % / 5.3 %, one false detection more; session 11's mirrored
# window at the frame's sides: thesis-sd 16 97.4 % / 3.1 %, 23 93.1 % / 4.7 %; session 13's fine far
# strip: fullhd 19 81.7 → 92.1 % / 2.6 %; session 20's links by pixels: thesis-sd 17 89.1 → 90.0 % /
# 1.7 %): the others are xfail
_FRESH_MET = {("fullhd", 16), ("fullhd", 19), ("fullhd", 20), ("fullhd", 21), ("fullhd", 24), ("fullhd", 25), ("fullhd", 26),
              ("thesis-sd", 16), ("thesis-sd", 17), ("thesis-sd", 23), ("thesis-sd", 24), ("thesis-sd", 25),
              ("thesis-sd", 26), ("thesis-sd", 28)}


# the pooled figures printed after each set (docs/detector.md quotes the last ones)
_POOLS = (("all sets", lambda p, s, fresh: True), ("fresh sets", lambda p, s, fresh: fresh),
          ("tuning sets", lambda p, s, fresh: not fresh),
          ("fresh sets held out in session 8 (seeds 22-25)", lambda p, s, fresh: fresh and 22 <= s <= 25),
          ("fresh sets drawn after session 8's rules", lambda p, s, fresh: fresh and (
              (p, s) in {("fullhd", 26), ("thesis-sd", 27), ("fullhd", 27), ("thesis-sd", 28)})),
          ("sets of SEAEYE_DETECTOR_SEEDS", lambda p, s, fresh: s in _EXTRA_SEEDS))


def _fresh(preset, seed, kind="fresh"):
    frames = 24 if preset == "thesis-sd" else 16
    marks = () if (preset, seed) in _FRESH_MET else (_FRESH,)
    return pytest.param(preset, frames, seed, 14, marks=marks, id=f"{preset}-{seed}-{kind}")


@pytest.mark.slow
@pytest.mark.parametrize("preset,frames,seed,targets", [
    ("thesis-sd", 40, 11, None), ("thesis-sd", 30, 21, None), ("fullhd", 20, 12, None),
    ("fullhd", 12, 3, None),
    # seeds the detector was tuned on in session 6 and later, 14 targets
    ("thesis-sd", 24, 12, 14), ("thesis-sd", 24, 13, 14),
    pytest.param("fullhd", 16, 11, 14, marks=_MERGED_CARGO), ("fullhd", 16, 13, 14),
    # seeds never used in tuning, 14 targets: 14, 15 measured after session 6's change, 16, 17
    # drawn in session 7, 18–25 in session 8 (18–21 looked at for its changes, 22–25 held out)
    *(_fresh(p, s) for s in _FRESH_SEEDS for p in ("thesis-sd", "fullhd")
      if (p, s) not in {("thesis-sd", 21), ("fullhd", 28)}),
    *(_fresh(p, s, "extra") for s in _EXTRA_SEEDS if s not in _FRESH_SEEDS for p in ("thesis-sd", "fullhd"))])
def test_acceptance_recall_and_false_detections(sim_base, preset, frames, seed, targets):
    ds = cached_dataset(sim_base, preset, frames, seed, **({} if targets is None else {"targets": targets}))
    r = score_dataset(ds)
    fresh = targets == 14 and (seed in _FRESH_SEEDS or seed in _EXTRA_SEEDS)
    msg = _fmt(f"{preset} seed {seed} ({frames} frames{', fresh' if fresh else ''})", r)
    print("\n" + msg)
    # the pooled figures docs/detector.md quotes: printed after each set, over the sets run so far
    # (all of them, the fresh and the tuning ones apart, after the last)
    # (thesis-sd seed 21 is a tuning set with 30 frames and 12 targets and a fresh one with 24 and 14)
    _POOLED[(preset, frames, seed)] = (r, fresh)
    for name, keep in _POOLS:
        rs = [v for (p, fr, sd), (v, fresh) in _POOLED.items() if keep(p, sd, fresh)]
        if rs:
            tp, n, fp, nd = (sum(v[x] for v in rs) for x in ("tp2", "n_eval2", "fp", "n_det"))
            good = sum(v["recall_2px"] >= 0.90 and v["fp_rate"] <= 0.05 for v in rs)
            print(f"pooled over {len(rs)} {name}: recall of boxes ≥ 2 px {tp / max(n, 1):.1%}, false detections "
                  f"{fp / max(nd, 1):.1%}; {good} meet ≥ 90 % / ≤ 5 %")
    assert r["recall_2px"] >= 0.90, msg
    assert r["fp_rate"] <= 0.05, msg
