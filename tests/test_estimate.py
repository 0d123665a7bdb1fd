"""estimate: per-frame attitude, ranging, and the runner's plumbing, against known truth.

The detector and the waterline finder are replaced here by oracles reading truth.json, so that these
tests check the runner's own arithmetic: with the true boxes, waterline pixels and horizon, the
ranges and bearings it writes must be the simulator's truth to float precision. The real detector
and waterline are tested in test_detector_classical.py / test_waterline.py, and the whole command
in test_estimate_cli.py.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from seaeye_calib.camera_file import camera_from_dict
from seaeye_calib.estimate.attitude import attitude_from_horizon
from seaeye_calib.estimate.ranging import range_points
from seaeye_calib.estimate.scene import frame_scene, range_and_scale
from seaeye_calib.geometry import camera as camgeom
from seaeye_calib.vision.detection import Detection


def _horizon_points(cam, pitch, roll, n=40):
    w, _ = cam.imagersize
    u = np.linspace(5, w - 6, n)
    v = np.asarray(camgeom.horizon_v_at_u(cam, jnp.asarray(u), pitch, roll))
    return np.stack([u, v], -1)


@pytest.mark.parametrize("cam_name", ["thesis_camera", "fullhd_camera"])
def test_attitude_from_exact_horizon(cam_name, request):
    cam = request.getfixturevalue(cam_name)
    rng = np.random.default_rng(3)
    for _ in range(5):
        pitch, roll = np.deg2rad(rng.uniform(-2, 2)), np.deg2rad(rng.uniform(-8, 8))
        q = _horizon_points(cam, pitch, roll)
        p, r, cov, rms = attitude_from_horizon(cam, q, np.full(len(q), 0.1))
        assert abs(p - pitch) < 1e-9 and abs(r - roll) < 1e-9, (p - pitch, r - roll)
        assert rms < 1e-6
        # σ of a noise-free fit: the points' own 0.1 px mapped through the geometry (χ²/dof floored at 1)
        assert 0 < cov[0, 0] and 0 < cov[1, 1]


def test_attitude_refuses_points_at_one_pixel(thesis_camera):
    """Horizon points all at one pixel cannot separate pitch from roll (JᵀWJ has rank one): NaN,
    which the runner refuses, not a finite answer with a negative covariance."""
    cam = thesis_camera
    q = _horizon_points(cam, 0.002, -0.01)
    one = np.repeat(q[len(q) // 2][None], 5, axis=0)
    p, r, cov, _ = attitude_from_horizon(cam, one, np.full(5, 0.3))
    assert math.isnan(p) and math.isnan(r), (p, r, cov)
    # a good spread of the same frame is fine
    p, r, cov, _ = attitude_from_horizon(cam, q, np.full(len(q), 0.3))
    assert abs(p - 0.002) < 1e-9 and abs(r + 0.01) < 1e-9 and cov[0, 0] > 0 and cov[1, 1] > 0


def test_attitude_sigma_is_honest(thesis_camera):
    """Over noisy horizons, the stated σ of pitch and roll matches the scatter (within 25%)."""
    cam = thesis_camera
    rng = np.random.default_rng(0)
    pe, re, ps, rs = [], [], [], []
    for _ in range(200):
        q = _horizon_points(cam, 0.01, -0.03)
        q[:, 1] += rng.normal(0, 0.3, len(q))
        p, r, cov, _ = attitude_from_horizon(cam, q, np.full(len(q), 0.3))
        pe.append(p - 0.01), re.append(r + 0.03), ps.append(math.sqrt(cov[0, 0])), rs.append(math.sqrt(cov[1, 1]))
    for err, sig in ((pe, ps), (re, rs)):
        ratio = np.std(err) / np.median(sig)
        assert 0.75 < ratio < 1.25, ratio


def test_range_points_interval_and_sigma(thesis_camera):
    cam = thesis_camera
    u = np.array([352.0, 120.0, 600.0, 352.0])
    v = np.array([420.0, 300.0, 500.0, 5.0])  # the last is in the sky
    r = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=0.5, pitch_rad=0.004, roll_rad=-0.01)
    s, b = camgeom.uv_to_range_bearing(cam, jnp.asarray(u), jnp.asarray(v), 0.004, -0.01)
    np.testing.assert_allclose(r.range_m[:3], np.asarray(s)[:3], rtol=1e-12)
    np.testing.assert_allclose(r.rel_bearing_deg, np.rad2deg(np.asarray(b)), atol=1e-12)
    assert np.isnan(r.range_m[3]) and np.isnan(r.range_sigma_m[3]) and np.isfinite(r.rel_bearing_deg[3])
    assert np.all(r.range_near_m[:3] < r.range_m[:3]) and np.all(r.range_m[:3] < r.range_far_m[:3])
    # σ from a 0.5 px row σ alone ≈ half the one-row footprint (the range is smooth over one row)
    np.testing.assert_allclose(r.range_sigma_m[:3], 0.5 * (r.range_far_m - r.range_near_m)[:3], rtol=0.02)


def test_range_points_attitude_sigma(thesis_camera):
    """Attitude σ enters as ∂s/∂θ: compare with a central difference."""
    cam = thesis_camera
    u, v = np.array([300.0]), np.array([350.0])
    sp = 1e-3
    r = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=0.0, attitude_cov=np.diag([sp**2, 0.0]))
    h = 1e-6
    s1, _ = camgeom.uv_to_range_bearing(cam, u, v, h, 0.0)
    s0, _ = camgeom.uv_to_range_bearing(cam, u, v, -h, 0.0)
    np.testing.assert_allclose(r.range_sigma_m, np.abs(np.asarray(s1 - s0)) / (2 * h) * sp, rtol=1e-5)


def test_range_points_sigma_parts(thesis_camera):
    """σ's per-frame and kept parts: the calibration's alone with no pixel or attitude σ, the
    per-frame alone without a covariance, σ² their sum; a kept share of σ_v joins the kept part."""
    cam = thesis_camera
    u, v = np.array([300.0, 500.0]), np.array([350.0, 420.0])
    cov = {"parameters": ["height", "pitch"], "matrix": [[0.04, 0.0], [0.0, 1e-4]]}
    cal = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=0.0, covariance=cov)
    frame = range_points(cam, u, v, sigma_u_px=0.5, sigma_v_px=0.3)
    both = range_points(cam, u, v, sigma_u_px=0.5, sigma_v_px=0.3, covariance=cov)
    np.testing.assert_allclose(both.range_sigma_kept_m, cal.range_sigma_m, rtol=1e-12)
    np.testing.assert_allclose(both.range_sigma_frame_m, frame.range_sigma_frame_m, rtol=1e-12)
    # (σ's v share is the half-width of the v interval, ≈ the slope's to 1e-6 here; the parts are linear)
    np.testing.assert_allclose(both.range_sigma_m, np.hypot(cal.range_sigma_m, frame.range_sigma_m), rtol=1e-4)
    np.testing.assert_allclose(both.bearing_sigma_deg, np.hypot(cal.bearing_sigma_deg, frame.bearing_sigma_deg),
                               rtol=1e-12)
    assert np.all(frame.range_sigma_kept_m == 0) and np.all(cal.range_sigma_frame_m == 0)
    # a kept share of σ_v: in σ and in the kept part, not in the per-frame one
    kept = range_points(cam, u, v, sigma_u_px=0.5, sigma_v_px=0.3, sigma_v_kept_px=0.4, covariance=cov)
    np.testing.assert_allclose(kept.range_sigma_frame_m, frame.range_sigma_frame_m, rtol=1e-12)
    v_only = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=0.4)
    np.testing.assert_allclose(kept.range_sigma_kept_m, np.hypot(cal.range_sigma_m, v_only.range_sigma_frame_m),
                               rtol=1e-12)
    np.testing.assert_allclose(kept.range_sigma_m, np.hypot(both.range_sigma_m, v_only.range_sigma_m), rtol=1e-4)
    # and of σ_u (the box centre's offset from the hull centre): the bearing's kept part
    kept_u = range_points(cam, u, v, sigma_u_px=0.5, sigma_v_px=0.3, sigma_u_kept_px=np.array([1.0, 2.0]))
    u_only = range_points(cam, u, v, sigma_u_px=np.array([1.0, 2.0]), sigma_v_px=0.0)
    np.testing.assert_allclose(kept_u.bearing_sigma_kept_deg, u_only.bearing_sigma_deg, rtol=1e-12)
    np.testing.assert_allclose(kept_u.bearing_sigma_frame_deg, frame.bearing_sigma_deg, rtol=1e-12)
    np.testing.assert_allclose(kept_u.bearing_sigma_deg, np.hypot(frame.bearing_sigma_deg, u_only.bearing_sigma_deg),
                               rtol=1e-12)
    assert np.all(u_only.bearing_sigma_deg > 0.1)   # ~2 px at f ≈ 400 px: 0.1–0.3°


def test_range_sigma_near_the_horizon_is_the_half_width_of_the_v_interval(thesis_camera):
    """Near the horizon s grows as 1/depth, and the slope's σ understated it (demo, 10+ km: the
    errors 1.7–5.9 σ, the truth mostly farther): the v share of σ is the half-width of
    [s(v + σ_v), s(v − σ_v)], its far end the horizon's distance when v − σ_v is at or above the
    horizon (where the slope's σ exceeded the horizon's distance). Far from it the slope's σ
    stays (the footprint test above)."""
    cam = thesis_camera
    u = np.full(3, 352.0)
    s_true = np.array([1500.0, 8000.0, 17000.0])
    v = np.asarray(camgeom.range_bearing_to_pixel(cam, s_true, np.zeros(3)))[:, 1]
    sv = 0.8
    r = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=sv)
    lo, _ = camgeom.uv_to_range_bearing(cam, jnp.asarray(u), jnp.asarray(v + sv))
    hi, _ = camgeom.uv_to_range_bearing(cam, jnp.asarray(u), jnp.asarray(v - sv))
    s_h = float(camgeom.horizon_distance_m(cam))
    hi = np.where(np.isfinite(np.asarray(hi)) & (np.asarray(hi) < s_h), np.asarray(hi), s_h)
    half = 0.5 * (hi - np.asarray(lo))
    np.testing.assert_allclose(r.range_sigma_m, half, rtol=1e-6)
    assert hi[2] == s_h   # 17 km lies 0.23 px below the horizon: v − σ_v is above it
    slope = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=1e-4).range_sigma_m * sv / 1e-4
    assert r.range_sigma_m[0] == pytest.approx(slope[0], rel=0.01)   # 1.5 km: nearly linear (0.6 %)
    assert r.range_sigma_m[1] > 1.1 * slope[1]          # 8 km: the far side reaches farther
    assert r.range_sigma_m[2] < 0.5 * slope[2]          # 17 km: the slope's σ was 44 km, twice the horizon's distance
    # the parts stay the slope's: the tracks turn them back into the pixel's angle (depression)
    np.testing.assert_allclose(r.range_sigma_frame_m, slope, rtol=1e-3)
    kept = range_points(cam, u, v, sigma_u_px=0.0, sigma_v_px=0.3, sigma_v_kept_px=5.0)
    np.testing.assert_allclose(kept.range_sigma_frame_m, slope * 0.3 / sv, rtol=1e-3)   # not grown by the kept share


def test_px_per_m_matches_projection(fullhd_camera):
    """An upright 10 m segment on the sea: its projected height vs 10 · px_per_m at its foot."""
    cam = fullhd_camera
    from seaeye_calib.geometry import lens
    for s_m, b in ((400.0, 0.1), (2000.0, -0.2), (6000.0, 0.3)):
        q0 = np.asarray(camgeom.range_bearing_to_pixel(cam, s_m, b))
        # the sea point in the camera's level frame (x bow, y starboard, z down), the sphere's drop
        # included; the top of the segment 10 m above it (local vertical ≈ level z at these ranges)
        drop = float(cam.height_m) + s_m**2 / (2 * float(cam.r_eff_m))
        p_sea = np.array([s_m * math.cos(b), s_m * math.sin(b), drop])
        p_top = p_sea - np.array([0, 0, 10.0])
        R = np.asarray(camgeom.R_level_cam(cam))
        q1 = np.asarray(lens.project(jnp.asarray(R.T @ p_top), cam.lensmodel, cam.intrinsics))
        _, ppm = range_and_scale(cam, q0[0], q0[1])
        assert abs((q0[1] - q1[1]) / (10 * ppm) - 1) < 0.03, (s_m, q0[1] - q1[1], 10 * ppm)


def test_frame_scene_horizon_rows(thesis_camera):
    sc = frame_scene(thesis_camera, 0.002, 0.01)
    u = np.arange(0, 704, 50).astype(float)
    # independent of how the rows were found: the ray through each is at the dip (elevation residual 0)
    q = np.stack([u, sc.horizon_v[u.astype(int)]], -1)
    e = np.asarray(camgeom.horizon_elevation_residual_rad(thesis_camera, jnp.asarray(q), 0.002, 0.01))
    assert np.all(np.abs(e) * 500 < 1e-6)  # < 1e-6 px at f ≈ 500
    assert np.isnan(sc.range_m(np.array([300.0]), np.array([sc.horizon_v[300] - 2.0])))[0]


# ------------------------------------------------------------------------ the runner, with oracles

@pytest.fixture(scope="module")
def sim_sd(tmp_path_factory):
    sim = pytest.importorskip("seaeye_calib.sim")
    out = tmp_path_factory.mktemp("est") / "sd"
    sim.simulate_dataset(out, "thesis-sd", frames=4, targets=10, seed=21)
    return out


class _Oracle:
    """Truth boxes as detections, truth waterline pixels, truth horizon points."""

    name = "truth"

    def __init__(self, truth):
        self.truth = truth
        self.cur = None

    def targets(self):
        return [t for t in self.cur["targets"] if t["visible"] and t["box"] is not None]

    def detect(self, image, scene):
        return [Detection(tuple(t["box"]), 1.0) for t in self.targets()]

    def waterline(self, image, box, horizon_v=None, scene=None):
        t = next(t for t in self.targets() if tuple(t["box"]) == tuple(box))
        return SimpleNamespace(u=t["u"], v=t["v"], sigma_px=0.2, found=True, method="edge")

    def horizon(self, image, camera=None, prior=None):
        q = np.asarray(self.cur["horizon"], float)
        return SimpleNamespace(found=True, points=q, sigma_px=np.full(len(q), 0.1), reason="",
                               v_at=lambda u: np.interp(u, q[:, 0], q[:, 1]), curve=None)


def test_runner_reproduces_truth(sim_sd):
    from seaeye_calib.estimate.runner import Runner
    from seaeye_calib.vision.horizon_io import iter_frames, list_frames
    truth = json.loads((sim_sd / "truth.json").read_text())
    cf = camera_from_dict(truth["camera"])
    oracle = _Oracle(truth)
    runner = Runner(cf, oracle, refine_waterline=oracle.waterline, detect_horizon=oracle.horizon)
    by_file = {f["file"]: f for f in truth["frames"]}
    n = 0
    tracks = {}
    for fr in iter_frames(list_frames([sim_sd])):
        oracle.cur = by_file[fr.ref.name]
        res = runner.process(fr.image, frame=fr.ref.name, time_utc=fr.ref.time_utc)
        assert res.attitude == "horizon"
        assert abs(math.degrees(res.pitch_rad) - oracle.cur["pitch_deg"]) < 1e-6
        assert abs(math.degrees(res.roll_rad) - oracle.cur["roll_deg"]) < 1e-6
        for rec, t in zip(res.records, oracle.targets()):
            assert rec["frame"] == fr.ref.name and rec["time_utc"] == oracle.cur["time_utc"]
            assert rec["range_m"] == pytest.approx(t["range_m"], rel=1e-6)
            assert rec["rel_bearing_deg"] == pytest.approx(t["rel_bearing_deg"], abs=1e-5)
            assert rec["range_near_m"] <= rec["range_m"] and (rec["range_far_m"] is None or rec["range_far_m"] >= rec["range_m"])
            assert rec["range_sigma_m"] > 0 and rec["bearing_sigma_deg"] > 0
            # exact waterlines: the track follows the vessel, one number each, at its true range
            tracks.setdefault(t["vessel_id"], set()).add(rec["track"])
            # (within its stated σ: the filter weighs each frame's range by the waterline's 0.2 px)
            assert abs(rec["track_range_m"] - t["range_m"]) <= 3.0 * rec["track_range_sigma_m"]
            assert abs(rec["track_rel_bearing_deg"] - t["rel_bearing_deg"]) <= 3.0 * rec["track_bearing_sigma_deg"]
            n += 1
    assert n >= 10
    assert all(len(ids) == 1 for ids in tracks.values()), tracks
    assert len({i for ids in tracks.values() for i in ids}) == len(tracks)


def test_runner_ranges_the_waterlines_kept_shares_as_kept(thesis_camera):
    """The waterline's ``u_sigma_px`` (box centre ≠ hull centre) and ``kept_sigma_px`` go into the
    record's σ as the vessel's kept share, not into the per-frame part the tracks average: the
    record's σ equals range_points' with them as kept σ, and the track's first σ is the same."""
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner, RunnerSettings
    from seaeye_calib.vision.waterline import Waterline

    class TwoBoxes:
        name = "two"

        def detect(self, image, scene):
            return [Detection((347.0, 380.0, 357.0, 400.0), 1.0), Detection((322.0, 380.0, 382.0, 400.0), 1.0)]

    wls = iter([Waterline(u=352.0, v=400.0, sigma_px=0.5, found=True, method="edge", fit_sigma_px=0.3, u_sigma_px=0.25),
                Waterline(u=352.0, v=400.0, sigma_px=0.5, found=True, method="edge", fit_sigma_px=0.3, u_sigma_px=1.5)])
    no_horizon = lambda *a, **k: SimpleNamespace(found=False, points=np.zeros((0, 2)), sigma_px=np.zeros(0),
                                                 reason="none", curve=None)
    r = Runner(CameraFile(thesis_camera), TwoBoxes(), RunnerSettings(box_offset_window=0),
               refine_waterline=lambda *a, **k: next(wls), detect_horizon=no_horizon)
    recs = r.process(np.zeros((576, 704), np.uint8)).records
    want = range_points(thesis_camera, [352.0, 352.0], [400.0, 400.0], sigma_u_px=0.5, sigma_v_px=0.3,
                        sigma_u_kept_px=[0.25, 1.5], sigma_v_kept_px=0.4)   # (no horizon: level attitude)
    frame_only = range_points(thesis_camera, [352.0, 352.0], [400.0, 400.0], sigma_u_px=0.5, sigma_v_px=0.3)
    for k, rec in enumerate(recs):
        assert rec["bearing_sigma_deg"] == pytest.approx(want.bearing_sigma_deg[k], rel=1e-9)
        assert rec["range_sigma_m"] == pytest.approx(want.range_sigma_m[k], rel=1e-9)
        assert rec["track_bearing_sigma_deg"] == pytest.approx(want.bearing_sigma_deg[k], rel=1e-9)
    assert want.bearing_sigma_deg[1] > 2.0 * frame_only.bearing_sigma_deg[1]


def test_runner_falls_back_to_last_attitude(sim_sd, thesis_camera):
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner
    answers = iter([
        SimpleNamespace(found=True, points=_horizon_points(thesis_camera, 0.01, 0.02), sigma_px=np.full(40, 0.1),
                        reason="", v_at=lambda u: u * np.nan, curve=None),
        SimpleNamespace(found=False, points=np.zeros((0, 2)), sigma_px=np.zeros(0), reason="fog", curve=None),
    ])

    class NoDet:
        name = "none"

        def detect(self, image, scene):
            return []

    r = Runner(CameraFile(thesis_camera), NoDet(), detect_horizon=lambda *a, **k: next(answers),
               refine_waterline=lambda *a, **k: None)
    img = np.zeros((576, 704), np.uint8)
    a = r.process(img)
    b = r.process(img)
    assert a.attitude == "horizon" and b.attitude == "last-horizon"
    assert b.pitch_rad == pytest.approx(0.01, abs=1e-9) and b.roll_rad == pytest.approx(0.02, abs=1e-9)
    r2 = Runner(CameraFile(thesis_camera), NoDet(), detect_horizon=lambda *a, **k: SimpleNamespace(
        found=False, points=np.zeros((0, 2)), sigma_px=np.zeros(0), reason="fog", curve=None),
        refine_waterline=lambda *a, **k: None)
    assert r2.process(img).attitude == "nominal"


def test_edges_far_from_the_detectors_box_offsets_are_not_taken(thesis_camera):
    """An edge whose (box bottom − v) is an outlier of the detector's offsets for boxes of its size
    (> 3 robust σ, ≥ 0.75 px, ≥ 0.1 × box height) gets the moved box bottom instead."""
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner, RunnerSettings
    from seaeye_calib.vision.waterline import Waterline
    runner = Runner(CameraFile(thesis_camera), detector=None, settings=RunnerSettings(box_offset_min=5))
    box = lambda y1, h=8.0: Detection((100.0, y1 - h, 120.0, y1), 1.0)
    edge = lambda y1, off: Waterline(u=110.0, v=y1 - off, sigma_px=0.1, found=True, method="edge")
    rng = np.random.default_rng(1)
    offs = 1.5 + rng.normal(0, 0.15, 12)
    runner._offset_fallbacks([box(200.0 + i) for i in range(12)], [edge(200.0 + i, o) for i, o in enumerate(offs)])
    dets = [box(300.0), box(310.0), box(320.0)]
    out = runner._offset_fallbacks(dets, [edge(300.0, -1.0), edge(310.0, 1.8), edge(320.0, 4.0)])
    med = float(np.median(list(offs) + [-1.0, 1.8, 4.0]))
    assert out[0].method == "box-offset" and not out[0].found and out[0].v == pytest.approx(300.0 - med)
    assert out[0].sigma_px >= 1.0 and "above the box bottom" in out[0].reason
    assert out[1].method == "edge" and out[1].v == 310.0 - 1.8
    assert out[2].method == "box-offset"
    # a big box: its own offsets, and a spread of at least a tenth of its height
    big = [box(400.0 + i, 40.0) for i in range(6)]
    runner._offset_fallbacks(big, [edge(400.0 + i, 2.0 + 0.1 * (i % 2)) for i in range(6)])
    out = runner._offset_fallbacks([box(500.0, 40.0), box(510.0, 40.0)], [edge(500.0, 5.5), edge(510.0, 7.0)])
    assert out[0].method == "edge" and out[1].method == "box-offset"


def test_outlier_spread_is_capped_where_most_edges_are_wrong(thesis_camera):
    """Where the edges of small boxes scatter widely (most of them sea texture), their own MAD
    would pass every one: the robust-σ part of the spread is capped (``box_offset_outlier_max_px``)."""
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner, RunnerSettings
    from seaeye_calib.vision.waterline import Waterline
    box = lambda y1: Detection((100.0, y1 - 4.5, 106.0, y1), 1.0)
    edge = lambda y1, off: Waterline(u=103.0, v=y1 - off, sigma_px=0.3, found=True, method="edge")
    offs = np.concatenate([np.full(6, 1.5), np.linspace(-2.0, 5.0, 14)])  # median 1.5, 3 robust σ 4.8 px
    mad = float(np.median(np.abs(offs - np.median(offs))))
    assert 3.0 * 1.4826 * mad > 2.5 > 1.5
    outs = {}
    for cap in (1.5, np.inf):
        runner = Runner(CameraFile(thesis_camera), detector=None,
                        settings=RunnerSettings(box_offset_min=5, box_offset_outlier_max_px=cap))
        runner._offset_fallbacks([box(200.0 + i) for i in range(20)], [edge(200.0 + i, o) for i, o in enumerate(offs)])
        outs[cap] = runner._offset_fallbacks([box(300.0), box(310.0)], [edge(300.0, -1.0), edge(310.0, 2.4)])
    med = float(np.median(list(offs) + [-1.0, 2.4]))
    assert outs[1.5][0].method == "box-offset" and outs[1.5][0].v == pytest.approx(300.0 - med)   # 2.5 px off
    assert outs[1.5][1].method == "edge"                                                           # 0.9 px off
    assert [w.method for w in outs[np.inf]] == ["edge", "edge"]


def test_box_bottom_fallbacks_move_by_the_median_edge_offset(thesis_camera):
    """A detector's box bottom is not the waterline: once enough edges were found, a fallback is
    moved up by their median (box bottom − edge) offset; hull-down ones stay at the box bottom."""
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner, RunnerSettings
    from seaeye_calib.vision.waterline import Waterline
    runner = Runner(CameraFile(thesis_camera), detector=None, settings=RunnerSettings(box_offset_min=5))
    box = lambda y1: Detection((100.0, y1 - 8.0, 120.0, y1), 1.0)
    edge = lambda y1, off: Waterline(u=110.0, v=y1 - off, sigma_px=0.1, found=True, method="edge")
    fall = lambda y1, why="weak edge": Waterline(u=110.0, v=y1, sigma_px=1.0, found=False, method="box-bottom",
                                                 reason=why)
    rng = np.random.default_rng(0)
    offs = 1.6 + rng.normal(0, 0.2, 4)
    dets = [box(200.0 + i) for i in range(4)] + [box(300.0)]
    out = runner._offset_fallbacks(dets, [edge(200.0 + i, o) for i, o in enumerate(offs)] + [fall(300.0)])
    assert out[-1].method == "box-bottom" and out[-1].v == 300.0   # 4 edges: not yet enough
    dets2 = [box(210.0), box(310.0), box(320.0)]
    out = runner._offset_fallbacks(dets2, [edge(210.0, 1.5), fall(310.0), fall(320.0, "hull-down")])
    med = float(np.median(list(offs) + [1.5]))
    assert out[1].method == "box-offset" and out[1].v == pytest.approx(310.0 - med)
    assert out[2].method == "box-bottom" and out[2].v == 320.0
    assert out[0].method == "edge"
