"""Association on synthetic frames made with the geometry core: known attitudes, clutter, misses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seaeye_calib.nav.associate import AssociationOptions, FrameInput, associate
from seaeye_calib.nav.hull import hull_point
from seaeye_calib.nav.records import AisStatic
from seaeye_calib.nav.sigma import SigmaModel, range_sigma_m
from seaeye_calib.nav.visibility import predict_px, target_horizon_m, visibility, horizon_distance_m
from seaeye_calib.nav import geodesy


@pytest.fixture(scope="module")
def cam():
    from seaeye_calib.geometry import Camera
    return Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0],
                       (1920, 1080), height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0)


def _scene(cam, n_frames, seed, roll_sd_deg=2.5, clutter=5, n=12):
    rng = np.random.default_rng(seed)
    frames, labels, atts = [], [], []
    for _ in range(n_frames):
        r = rng.uniform(300, 15000, n)
        b = rng.uniform(-45, 49, n)
        att = (math.radians(rng.normal(0.8, 1.0)), math.radians(rng.normal(0, roll_sd_deg)), math.radians(0.4))
        q = predict_px(cam, r + rng.normal(0, 8, n), b, *att)
        ok = np.isfinite(q).all(1) & (q[:, 0] > 0) & (q[:, 0] < 1920) & (q[:, 1] < 1080)
        keep = ok & (rng.uniform(size=n) > 0.1)
        det = np.vstack([q[keep] + rng.normal(0, 0.7, (keep.sum(), 2)),
                         np.c_[rng.uniform(0, 1920, clutter), rng.uniform(540, 1080, clutter)]])
        frames.append(FrameInput(r, b, np.full(n, 10.0), np.full(n, 0.1), det))
        labels.append(list(np.flatnonzero(keep)) + [-1] * clutter)
        atts.append(att)
    return frames, labels, atts


def _score(frames, labels, results):
    right = wrong = clutter = 0
    for lab, res in zip(labels, results):
        for i, j, _ in res.pairs:
            if lab[j] == i:
                right += 1
            elif lab[j] == -1:
                clutter += 1
            else:
                wrong += 1
    possible = sum(sum(1 for x in lab if x >= 0) for lab in labels)
    return right, wrong, clutter, possible


def test_association_with_unknown_attitude_and_clutter(cam):
    frames, labels, atts = _scene(cam, 20, seed=1)
    res = associate(cam, frames)
    right, wrong, clutter, possible = _score(frames, labels, res)
    assert wrong == 0 and clutter == 0
    assert right >= 0.95 * possible            # the rest: two predictions within a few px (ambiguous)
    for r, att in zip(res, atts):
        if r.n_inliers >= 4:
            assert abs(r.theta_rad[0] - att[0]) < math.radians(0.05)
            assert abs(r.theta_rad[1] - att[1]) < math.radians(0.3)
            assert abs(r.theta_rad[2] - att[2]) < math.radians(0.05)


def test_without_attitude_estimation_a_steady_camera_still_matches(cam):
    rng = np.random.default_rng(4)
    r, b = rng.uniform(500, 8000, 8), np.linspace(-40, 40, 8)
    q = predict_px(cam, r, b)
    fr = FrameInput(r, b, np.full(8, 5.0), np.full(8, 0.1), q + 0.3)
    (res,) = associate(cam, [fr], AssociationOptions(estimate_attitude=False))
    assert sorted((i, j) for i, j, _ in res.pairs) == [(k, k) for k in range(8)]
    # a 1° pitch the association may not correct: nothing gated in
    q2 = predict_px(cam, r, b, math.radians(1.0), 0.0)
    (res,) = associate(cam, [FrameInput(r, b, np.full(8, 5.0), np.full(8, 0.1), q2)],
                       AssociationOptions(estimate_attitude=False))
    assert len(res.pairs) < 8


def test_two_detections_equally_near_one_candidate_is_ambiguous(cam):
    q = predict_px(cam, [3000.0], [10.0])[0]
    fr = FrameInput(np.array([3000.0]), np.array([10.0]), np.array([5.0]), np.array([0.1]),
                    np.array([q + [1.0, 0.0], q - [1.0, 0.0]]))
    (res,) = associate(cam, [fr], AssociationOptions(estimate_attitude=False))
    assert res.pairs == [] and len(res.ambiguous) == 1


def test_frame_without_candidates_or_detections(cam):
    empty = FrameInput(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 2)))
    only_det = FrameInput(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.array([[10.0, 700.0]]))
    res = associate(cam, [empty, only_det])
    assert [r.pairs for r in res] == [[], []]


# ----------------------------------------------------------------------------------- visibility

def test_visibility_horizon_hull_down_and_field_of_view(cam):
    s_h = horizon_distance_m(cam)
    s_t = target_horizon_m(cam, 10.0)
    assert s_h == pytest.approx(20960, rel=0.002)        # DESIGN §4: 20.96 km for h = 30 m, k = 0.13
    r = np.array([5000.0, s_h + 0.5 * s_t, s_h + 1.5 * s_t, 5000.0, 5000.0])
    b = np.array([0.0, 0.0, 0.0, 170.0, 80.0])
    vis = visibility(cam, r, b)
    assert vis.could_see.tolist() == [True, True, False, False, False]
    assert vis.waterline_visible.tolist() == [True, False, False, False, False]   # 2nd: hull-down


# ----------------------------------------------------------------------------------------- hull

def _static(a, b, c, d):
    return AisStatic(1, 0.0, a, b, c, d)


def test_hull_reference_points():
    lat, lon = 52.0, 5.0
    st = _static(80, 20, 4, 16)               # 100 m × 20 m, antenna 80 m aft of the bow, 4 m from port
    # own ship 2 km due south of a vessel heading north: it sees the stern
    olat, olon = geodesy.direct(lat, lon, 180.0, 2000.0)
    s0, azi1, azi2 = geodesy.inverse(olat, olon, lat, lon)
    hp = hull_point(lat, lon, 0.0, st, "waterline", azi2 + 180.0, s0)
    fwd, stbd = _local(lat, lon, hp.lat_deg, hp.lon_deg, 0.0)
    assert hp.shifted and fwd == pytest.approx(-20.0, abs=0.05) and stbd == pytest.approx(6.0, abs=0.3)
    assert hp.extent_m == pytest.approx(100.0, abs=0.01)
    # broadside from the east: the starboard side on the line of sight to the centre (30 m fwd, 6 m stbd)
    olat, olon = geodesy.direct(lat, lon, 90.0, 2000.0)
    s0, azi1, azi2 = geodesy.inverse(olat, olon, lat, lon)
    hp = hull_point(lat, lon, 0.0, st, "waterline", azi2 + 180.0, s0)
    fwd, stbd = _local(lat, lon, hp.lat_deg, hp.lon_deg, 0.0)
    assert stbd == pytest.approx(16.0, abs=0.05) and fwd == pytest.approx(30.0, abs=0.5)
    assert hp.extent_m == pytest.approx(20.0, abs=0.5)
    hc = hull_point(lat, lon, 0.0, st, "centre", azi2 + 180.0, s0)
    assert _local(lat, lon, hc.lat_deg, hc.lon_deg, 0.0) == pytest.approx((30.0, 6.0), abs=1e-6)
    for unknown in (hull_point(lat, lon, math.nan, st, "waterline", 90.0, 2000.0),
                    hull_point(lat, lon, 0.0, _static(0, 0, 0, 0), "waterline", 90.0, 2000.0),
                    hull_point(lat, lon, 0.0, st, "antenna", 90.0, 2000.0)):
        assert not unknown.shifted and (unknown.lat_deg, unknown.lon_deg) == (lat, lon)


def test_a_zero_bow_and_port_offset_is_dimensions_without_a_reference_point():
    """A = C = 0 (B, D ≠ 0) says "reference point not available, dimensions only" (ITU-R M.1371,
    message 5; three real type 24 statics of gpsd's sample.aivdm, e.g. PROGUY, A 0 B 15 C 0 D 5):
    the point stays at the antenna, unshifted (it was moved half a hull, 9–104 m, as if the antenna
    sat at the bow's port corner), while the hull's length and beam are still known. An antenna
    at the bow on the centre line (A = 0, C = D) is an offset and moves the point."""
    lat, lon = 52.0, 5.0
    for a, b, c, d in ((0, 15, 0, 5), (0, 200, 0, 30)):
        st = _static(a, b, c, d)
        assert not st.has_dimensions and (st.length_m, st.beam_m) == (b, d)
        for ref in ("centre", "waterline"):
            hp = hull_point(lat, lon, 0.0, st, ref, 90.0, 3000.0)
            assert not hp.shifted and (hp.lat_deg, hp.lon_deg) == (lat, lon)
            assert hp.extent_m == pytest.approx(d, abs=1e-6) and hp.length_m == b
    bow = _static(0, 100, 10, 10)
    hp = hull_point(lat, lon, 0.0, bow, "centre", 90.0, 3000.0)
    assert bow.has_dimensions and hp.shifted
    assert _local(lat, lon, hp.lat_deg, hp.lon_deg, 0.0) == pytest.approx((-50.0, 0.0), abs=1e-6)


def _local(lat, lon, lat2, lon2, heading):
    s, azi = geodesy.range_azimuth(lat, lon, lat2, lon2)
    a = math.radians(azi - heading)
    return s * math.cos(a), s * math.sin(a)


def test_range_sigma_grows_with_age_and_unknown_hull():
    m = SigmaModel()
    base = dict(sog_kn=12.0, accurate=True, own_hdop=1.0)
    s = [range_sigma_m(m, mode="extrapolated", age_s=a, shifted=True, extent_m=50.0, **base) for a in (0, 10, 30)]
    assert s[0] < s[1] < s[2]
    assert range_sigma_m(m, mode="interpolated", age_s=10, shifted=True, extent_m=50.0, **base) < s[1]
    assert range_sigma_m(m, mode="report", age_s=0, shifted=False, extent_m=math.nan, **base) > \
        range_sigma_m(m, mode="report", age_s=0, shifted=True, extent_m=50.0, **base)
