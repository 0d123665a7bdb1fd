"""Simulator geometry: truth pixels, ranges, horizon and camera against independent computations.

Independent means: mrcal's projection, SciPy's rotations built from the documented conventions
(geometry/rotation.py: R_level_cam = Ry(p) Rx(r) · Rz(ψ) Ry(θ) Rx(φ) M), the DESIGN §4 formulas
written out here, and GeographicLib on the positions the dataset states.
"""

from __future__ import annotations

import csv
import json
import math

import jax.numpy as jnp
import mrcal
import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from seaeye_calib.camera_file import camera_from_dict, read_init
from seaeye_calib.geometry import earth, horizon_elevation_residual_rad, lens, range_bearing_to_pixel
from seaeye_calib.sim import npgeom
from seaeye_calib.sim.presets import PRESETS, fov_from_focal, get_preset, nominal_fov_deg, true_camera

from test_sim_support import dataset, main_sd, truth

M = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def R_level_cam_indep(cam: dict, pitch_deg: float, roll_deg: float) -> np.ndarray:
    m = cam["mount"]
    R_ship_cam = Rotation.from_euler("ZYX", [m["yaw_deg"], m["pitch_deg"], m["roll_deg"]], degrees=True).as_matrix() @ M
    R_level_ship = Rotation.from_euler("YX", [pitch_deg, roll_deg], degrees=True).as_matrix()
    return R_level_ship @ R_ship_cam


def r_eff(cam: dict) -> float:
    return cam["earth"]["radius_m"] / (1.0 - cam["earth"]["refraction_k"])


def project_indep(cam: dict, range_m, bearing_deg, pitch_deg, roll_deg) -> np.ndarray:
    """DESIGN §4 depression, level-frame direction, SciPy rotation, mrcal lens."""
    R, h = r_eff(cam), cam["mount"]["height_m"]
    phi = np.asarray(range_m) / R
    dep = np.arctan2(R + h - R * np.cos(phi), R * np.sin(phi))
    b = np.radians(bearing_deg)
    v_level = np.stack([np.cos(dep) * np.cos(b), np.cos(dep) * np.sin(b), np.sin(dep)], axis=-1)
    v_cam = v_level @ R_level_cam_indep(cam, pitch_deg, roll_deg)  # R^T v, row vectors
    return mrcal.project(np.ascontiguousarray(v_cam), cam["lensmodel"], np.asarray(cam["intrinsics"], float))


# ---------------------------------------------------------------- the renderer's NumPy geometry


@settings(max_examples=60, deadline=None)
@given(s=st.floats(1.0, 30000.0), h=st.floats(2.0, 60.0), k=st.floats(0.0, 0.2))
def test_numpy_earth_matches_core(s, h, k):
    R = earth.effective_radius_m(6_371_000.0, k)
    assert npgeom.depression_of_range(s, h, R) == pytest.approx(float(earth.depression_of_range(s, h, R)), abs=1e-13)
    d = float(earth.depression_of_range(s, h, R))
    got, want = npgeom.range_of_depression(d, h, R), float(earth.range_of_depression(d, h, R))
    assert got == pytest.approx(want, rel=1e-9) or (math.isinf(got) and math.isinf(want))
    assert npgeom.dip_rad(h, R) == pytest.approx(float(earth.dip_rad(h, R)), abs=1e-15)
    p, up, e_r, _ = npgeom.sea_point_level(s, 0.3, h, R)
    assert npgeom.depression_of_point(p) == pytest.approx(d, abs=1e-10)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_numpy_lens_matches_core_and_mrcal(name):
    cam = true_camera(get_preset(name), np.random.default_rng(3))
    intr = np.asarray(cam.intrinsics, float)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.9, 0.9, size=(500, 2))
    v = np.column_stack([xy, np.ones(len(xy))])
    q = npgeom.distort(xy, intr)
    np.testing.assert_allclose(q, np.asarray(lens.project(jnp.asarray(v), cam.lensmodel, cam.intrinsics)), atol=1e-9)
    np.testing.assert_allclose(q, mrcal.project(v, cam.lensmodel, intr), atol=1e-9)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_field_of_view_is_exact(name):
    """The image borders through the principal point's row/column see ±FOV/2 (distortion included)."""
    p = get_preset(name)
    cam = true_camera(p, np.random.default_rng(1))
    intr = np.asarray(cam.intrinsics, float)
    w, h = cam.imagersize
    hfov, vfov = nominal_fov_deg(p)
    if name == "thesis-sd":
        assert (hfov, vfov) == pytest.approx((82.0, 60.0), abs=1e-9)
    else:  # square pixels: f from the vertical FOV, the horizontal one follows from the lens
        assert vfov == pytest.approx(60.0, abs=1e-9) and intr[0] == intr[1]
        hfov = fov_from_focal(w / 2, intr[0], intr[4], intr[5], intr[8])
    fx, fy, cx, cy = intr[:4]
    # the nominal FOV refers to the image centre: borders at ±W/2 from the principal point
    q = np.array([[cx - w / 2, cy], [cx + w / 2, cy], [cx, cy - h / 2], [cx, cy + h / 2]])
    v = mrcal.unproject(q, cam.lensmodel, intr, normalize=True)
    ang = lambda a, b: math.degrees(math.acos(np.clip(v[a] @ v[b], -1, 1)))
    assert ang(0, 1) == pytest.approx(hfov, abs=0.02)  # tangential terms move it by < 0.02°
    assert ang(2, 3) == pytest.approx(vfov, abs=0.02)


# ---------------------------------------------------------------- truth.json against the geometry


@pytest.fixture(scope="module", params=["thesis-sd", "fullhd"])
def ds(request):
    return main_sd() if request.param == "thesis-sd" else dataset("fullhd", frames=1, targets=10, seed=1)


def _targets(t):
    for fr in t["frames"]:
        for tg in fr["targets"]:
            yield fr, tg


def test_truth_pixels_are_projections_of_range_and_bearing(ds):
    """Each truth waterline pixel = projection of (range_m, rel_bearing_deg) with the true camera and
    the frame's attitude, to 1e-6 px: by the geometry core and by an independent mrcal chain."""
    t = truth(ds)
    cam = camera_from_dict(t["camera"]).camera
    n = 0
    for fr, tg in _targets(t):
        if tg["u"] is None:
            assert tg["range_m"] >= t["simulation"]["horizon_distance_m"] or not tg["visible"]
            continue
        q = np.asarray(range_bearing_to_pixel(cam, tg["range_m"], math.radians(tg["rel_bearing_deg"]),
                                              math.radians(fr["pitch_deg"]), math.radians(fr["roll_deg"])))
        assert np.max(np.abs(q - [tg["u"], tg["v"]])) <= 1e-6
        qi = project_indep(t["camera"], tg["range_m"], tg["rel_bearing_deg"], fr["pitch_deg"], fr["roll_deg"])
        assert np.max(np.abs(qi - [tg["u"], tg["v"]])) <= 1e-6
        n += 1
    assert n >= 10


def test_truth_range_is_the_geodesic_to_the_waterline_point(ds):
    """range_m = WGS84 geodesic distance camera → waterline point; bearing = azimuth − heading."""
    t = truth(ds)
    g = Geodesic.WGS84
    for fr, tg in _targets(t):
        inv = g.Inverse(fr["lat"], fr["lon"], tg["waterline_lat"], tg["waterline_lon"])
        assert inv["s12"] == pytest.approx(tg["range_m"], abs=1e-3)
        rel = (inv["azi1"] - fr["heading_deg"] + 180.0) % 360.0 - 180.0
        assert (rel - tg["rel_bearing_deg"] + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-7)
        # W is the near-side waterline in front of the hull centre, inside the hull's half-diagonal
        d_near = tg["centre_range_m"] - tg["range_m"]
        assert 0.4 * tg["beam_m"] - 1e-6 <= d_near <= math.hypot(tg["length_m"], tg["beam_m"]) / 2


def test_tracks_csv_agrees_with_truth_and_ais_dimensions(ds):
    """truth_tracks.csv: the antenna sits where the AIS dimensions say, relative to the hull centre."""
    t = truth(ds)
    ves = {v["vessel_id"]: v for v in t["vessels"]}
    g = Geodesic.WGS84
    rows = list(csv.DictReader(open(ds / "truth_tracks.csv")))
    assert len(rows) == len(t["frames"]) * len(t["vessels"])
    for r in rows:
        v = ves[int(r["vessel_id"])]
        inv = g.Inverse(float(r["centre_lat"]), float(r["centre_lon"]), float(r["antenna_lat"]), float(r["antenna_lon"]))
        fwd = v["length_m"] / 2 - v["to_bow"]
        stbd = v["to_port"] - v["beam_m"] / 2
        assert inv["s12"] == pytest.approx(math.hypot(fwd, stbd), abs=1e-3)
        if math.hypot(fwd, stbd) > 1:
            want = (float(r["heading_deg"]) + math.degrees(math.atan2(stbd, fwd))) % 360.0
            assert (inv["azi1"] - want + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-4)


def test_truth_horizon_points_lie_on_the_dip_cone(ds):
    """Every truth horizon point's ray (mrcal unproject, SciPy rotation) is depressed by the dip
    cos δ = R_eff / (R_eff + h), to 1e-9 rad; and the core agrees."""
    t = truth(ds)
    cam_d = t["camera"]
    cam = camera_from_dict(cam_d).camera
    R, h = r_eff(cam_d), cam_d["mount"]["height_m"]
    dip = math.acos(R / (R + h))
    w, hh = cam_d["imagersize"]
    for fr in t["frames"]:
        hz = np.asarray(fr["horizon"], float)
        assert len(hz) >= w // 8 - 2  # the horizon crosses the whole image in these runs
        assert np.all(np.diff(hz[:, 0]) > 0) and hz[0, 0] == 0.0 and hz[-1, 0] == w - 1
        v = mrcal.unproject(np.ascontiguousarray(hz), cam_d["lensmodel"], np.asarray(cam_d["intrinsics"], float))
        v_level = v @ R_level_cam_indep(cam_d, fr["pitch_deg"], fr["roll_deg"]).T
        dep = np.arctan2(v_level[:, 2], np.hypot(v_level[:, 0], v_level[:, 1]))
        assert np.max(np.abs(dep - dip)) < 1e-9
        res = horizon_elevation_residual_rad(cam, jnp.asarray(hz), math.radians(fr["pitch_deg"]),
                                             math.radians(fr["roll_deg"]))
        assert float(jnp.max(jnp.abs(res))) < 1e-9


def test_visibility_flags_are_consistent(ds):
    t = truth(ds)
    w, h = t["camera"]["imagersize"]
    s_h = t["simulation"]["horizon_distance_m"]
    n_vis = 0
    for fr, tg in _targets(t):
        if tg["visible"]:
            n_vis += 1
            assert tg["in_image"] and not tg["hull_down"] and not tg["occluded"] and tg["range_m"] < s_h
            assert -0.5 <= tg["u"] <= w - 0.5 and -0.5 <= tg["v"] <= h - 0.5
            x0, y0, x1, y1 = tg["box"]
            assert x0 - 1e-6 <= tg["u"] <= x1 + 1e-6 and y0 < tg["v"] <= y1 + 1e-6
        if tg["hull_down"]:
            assert tg["range_m"] >= s_h and not tg["visible"]
        if tg["box"] is not None:
            x0, y0, x1, y1 = tg["box"]
            assert -0.5 <= x0 < x1 <= w - 0.5 and -0.5 <= y0 < y1 <= h - 0.5
    assert n_vis >= 5


def test_camera_init_is_a_realistic_perturbation(ds):
    t = truth(ds)
    init = read_init(ds / "camera_init.json").camera
    true = camera_from_dict(t["camera"]).camera
    raw = t["camera"]["mount"]
    assert abs(float(init.height_m) - raw["height_m"]) <= 2.05
    assert abs(math.degrees(float(init.pitch_rad)) - raw["pitch_deg"]) <= 1.05
    assert abs(math.degrees(float(init.roll_rad)) - raw["roll_deg"]) <= 0.55
    assert init.imagersize == true.imagersize
    # the datasheet FOV is the true lens's (distortion included) within ±3 %
    d = json.loads((ds / "camera_init.json").read_text())
    intr = np.asarray(t["camera"]["intrinsics"], float)
    w, h = t["camera"]["imagersize"]
    q = np.array([[intr[2] - w / 2, intr[3]], [intr[2] + w / 2, intr[3]], [intr[2], intr[3] - h / 2], [intr[2], intr[3] + h / 2]])
    v = mrcal.unproject(q, t["camera"]["lensmodel"], intr, normalize=True)
    hfov, vfov = (math.degrees(math.acos(v[a] @ v[b])) for a, b in ((0, 1), (2, 3)))
    assert abs(d["hfov_deg"] / hfov - 1.0) <= 0.031 and abs(d["vfov_deg"] / vfov - 1.0) <= 0.031


def test_same_seed_same_scene_other_seed_other_scene():
    from seaeye_calib.sim import SimOptions, build_scenario
    p = get_preset("thesis-sd")
    a = build_scenario(p, SimOptions(frames=3, targets=5, seed=4))
    b = build_scenario(p, SimOptions(frames=3, targets=5, seed=4))
    c = build_scenario(p, SimOptions(frames=3, targets=5, seed=5))
    d = build_scenario(p, SimOptions(frames=7, targets=5, seed=4))
    assert np.array_equal(np.asarray(a.camera.intrinsics), np.asarray(b.camera.intrinsics))
    assert [x.vessel.mmsi for x in a.fleet] == [x.vessel.mmsi for x in b.fleet]
    assert not np.array_equal(np.asarray(a.camera.intrinsics), np.asarray(c.camera.intrinsics))
    # the camera does not depend on the number of frames
    assert np.array_equal(np.asarray(a.camera.intrinsics), np.asarray(d.camera.intrinsics))
