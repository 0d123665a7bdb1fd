"""`seaeye export`: every product re-read by an independent reader and checked against the geometry."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import jax.numpy as jnp
import mrcal
import numpy as np
import pytest

from conftest import REPO, SHARED_DATA
from seaeye_calib.cli import main
from seaeye_calib.geometry import Camera, pixel_to_range_bearing
from seaeye_calib.products import compute_products, range_bearing_sigma
from seaeye_calib.products.bearing_model import BearingModel

EXAMPLE = REPO / "examples" / "thesis_camera.json"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    frame = np.full((576, 704, 3), 90, np.uint8)
    cv2.imwrite(str(out / "frame.png"), frame)
    assert main(["export", str(EXAMPLE), "-o", str(out / "p"), "--frame", str(out / "frame.png")]) == 0
    return out / "p"


@pytest.fixture(scope="module")
def products(thesis_camera):
    from seaeye_calib.camera_file import read_camera
    cf = read_camera(EXAMPLE)
    return cf, compute_products(cf.camera, cf.covariance)


def test_npz_equals_in_memory_products(exported, products):
    _, p = products
    z = np.load(exported / "range.npz")
    assert set(z.files) == {"range_m", "range_near_m", "range_far_m", "range_sigma_m", "bearing_deg"}
    for k, a in p.arrays().items():
        assert z[k].dtype == np.float32 and z[k].shape == (576, 704)
        np.testing.assert_array_equal(z[k], a)


def test_tiff_and_csv_read_back(exported, products):
    _, p = products
    for name, arr in [("range_m", p.range_m), ("bearing_deg", p.bearing_deg)]:
        t = cv2.imread(str(exported / f"{name}.tif"), cv2.IMREAD_UNCHANGED)
        assert t.dtype == np.float32
        np.testing.assert_array_equal(t, arr)
    c = np.loadtxt(exported / "range_m.csv", delimiter=",")
    assert c.shape == (576, 704)
    np.testing.assert_allclose(c, p.range_m, atol=5e-4, rtol=1e-6, equal_nan=True)


def test_cameramodel_and_metadata(exported, products):
    cf, _ = products
    m = mrcal.cameramodel(str(exported / "camera.cameramodel"))
    assert m.intrinsics()[0] == cf.camera.lensmodel
    np.testing.assert_allclose(m.intrinsics()[1], np.asarray(cf.camera.intrinsics))
    meta = json.loads((exported / "products.json").read_text())
    assert meta["units"]["range_m"] == "m" and meta["shape"] == [576, 704]
    assert "NaN" in meta["conventions"]["range_m"]
    assert {"range.npz", "range_m.tif", "bearing_deg.tif", "range_m.csv", "camera.cameramodel",
            "range_rings.png"} <= set(meta["files"])
    png = cv2.imread(str(exported / "range_rings.png"))
    assert png is not None and png.shape[0] > 300


def test_range_values_are_the_geometry(products):
    cf, p = products
    cam = cf.camera
    rng = np.random.default_rng(0)
    uv = np.c_[rng.integers(0, 704, 500), rng.integers(0, 576, 500)]
    s, b = (np.asarray(x) for x in pixel_to_range_bearing(cam, jnp.asarray(uv, float)))
    got = p.range_m[uv[:, 1], uv[:, 0]]
    fin = np.isfinite(s)
    np.testing.assert_allclose(got[fin], s[fin].astype(np.float32))
    assert np.all(np.isnan(got[~fin]))
    np.testing.assert_allclose(p.bearing_deg[uv[:, 1], uv[:, 0]], np.degrees(b).astype(np.float32), atol=1e-5)


def test_near_far_bracket_the_range(products):
    _, p = products
    fin = np.isfinite(p.range_m)
    assert np.all(p.range_near_m[fin] <= p.range_m[fin]) and np.all(p.range_m[fin] <= p.range_far_m[fin])
    # the footprint of a pixel just below the horizon reaches it: far is +inf there
    assert np.isinf(p.range_far_m[fin]).any()
    # at 1 km one pixel is a few per cent of range (DESIGN §4 table, f≈499): the interval is that wide
    v, u = int(np.nanargmin(np.abs(p.range_m[:, 352] - 1000.0))), 352
    width = (p.range_far_m[v, u] - p.range_near_m[v, u]) / p.range_m[v, u]
    assert 0.05 < float(width) < 0.2


def test_sigma_matches_finite_difference_propagation(products):
    cf, p = products
    cam, cov = cf.camera, cf.covariance
    from seaeye_calib.geometry.parameters import get_params, with_params
    names = cov["parameters"]
    S = np.asarray(cov["matrix"])
    q = jnp.array([400.0, 230.0])
    p0 = np.asarray(get_params(cam, names))
    g = []
    for i in range(len(names)):
        e = np.zeros_like(p0)
        e[i] = 1e-6 * max(1.0, abs(p0[i]))
        f = lambda x: float(pixel_to_range_bearing(with_params(cam, names, jnp.asarray(x)), q)[0])
        g.append((f(p0 + e) - f(p0 - e)) / (2 * e[i]))
    g = np.array(g)
    sig_fd = np.sqrt(g @ S @ g)
    sig, _ = range_bearing_sigma(cam, cov, q)
    assert float(sig) == pytest.approx(sig_fd, rel=1e-4)
    # the map factors σ through the ray depression and interpolates the smooth part (heatmap.py)
    assert float(p.range_sigma_m[230, 400]) == pytest.approx(sig_fd, rel=1e-3)


def test_sigma_map_equals_exact_propagation_everywhere(products):
    cf, p = products
    rng = np.random.default_rng(1)
    uv = np.c_[rng.integers(0, 704, 3000), rng.integers(0, 576, 3000)]
    exact, _ = range_bearing_sigma(cf.camera, cf.covariance, jnp.asarray(uv, float))
    exact = np.asarray(exact)
    got = p.range_sigma_m[uv[:, 1], uv[:, 0]]
    fin = np.isfinite(exact)
    assert fin.sum() > 1000 and np.array_equal(np.isfinite(got), fin)
    rel = np.abs(got[fin] / exact[fin] - 1)
    assert rel.max() < 5e-3 and np.median(rel) < 5e-4


def test_a_one_pixel_wide_image_gets_its_sigma():
    """A 1 × 576 px camera: one knot across, whose value is the column's (the interpolation divided
    0 by 0 and σ was NaN at every sea pixel, with no note)."""
    cam = Camera.make("LENSMODEL_PINHOLE", [400.0, 400.0, 0.0, 287.5], (1, 576), height_m=30.0, pitch_deg=-15.0)
    cov = {"parameters": ["height", "pitch"], "matrix": [[0.01, 0.0], [0.0, 1e-4]]}
    p = compute_products(cam, cov, bearing_tolerance_deg=None)
    vv = np.flatnonzero(np.isfinite(p.range_m[:, 0]))
    assert vv.size > 300 and np.isfinite(p.range_sigma_m[vv, 0]).all()
    exact, _ = range_bearing_sigma(cam, cov, jnp.asarray(np.c_[np.zeros(vv.size), vv], float))
    assert np.allclose(p.range_sigma_m[vv, 0], np.asarray(exact), rtol=5e-3)


def test_sigma_is_nan_without_covariance():
    cam = Camera.make("LENSMODEL_PINHOLE", [200.0, 200.0, 79.5, 59.5], (160, 120), height_m=20.0, pitch_deg=-10.0)
    p = compute_products(cam, None)
    assert np.all(np.isnan(p.range_sigma_m)) and any("no covariance" in n for n in p.notes)


def test_bearing_model_states_its_max_error(exported, products):
    _, p = products
    meta = json.loads((exported / "products.json").read_text())
    bm = BearingModel.from_dict(meta["bearing_model"])
    vv, uu = np.nonzero(np.isfinite(p.range_m))
    err = np.abs(bm(uu, vv) - p.bearing_deg[vv, uu])
    assert err.max() <= bm.max_error_deg * (1 + 1e-6) + 1e-6
    assert bm.max_error_deg < 0.01


@pytest.mark.parametrize("cam", [
    Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0], (1920, 1080),
                height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0),
    Camera.make("LENSMODEL_OPENCV5", [400.0, 400.0, 350.0, 290.0, -0.2, 0.03, 0.0, 0.0, 0.0], (704, 576),
                height_m=30.0, pitch_deg=-15.0, roll_deg=0.5)], ids=["1080p", "strong-k1"])
def test_bearing_model_error_is_the_float64_max_over_every_sea_pixel(cam):
    """Both ways of fitting (knots of the fast path; samples of the map, the exact path's way)
    state the max |model − map| of the float64 model over every sea pixel, and meet the tolerance
    where the lens allows it. Independent check: the model evaluated per pixel in float64."""
    from seaeye_calib.products import fit_bearing_model
    p = compute_products(cam, None, bearing_tolerance_deg=0.01)
    w, h = cam.imagersize
    vv, uu = np.nonzero(np.isfinite(p.range_m))
    cx, cy = (float(c) for c in np.asarray(cam.intrinsics)[2:4])
    for bm in (p.bearing_model, fit_bearing_model(p.bearing_deg, np.isfinite(p.range_m), cx, cy)):
        err = np.abs(bm(uu, vv) - p.bearing_deg[vv, uu].astype(float))
        assert bm.max_error_deg == pytest.approx(err.max(), rel=1e-9, abs=1e-12)
        assert bm.rms_error_deg == pytest.approx(np.sqrt(np.mean(err ** 2)), rel=1e-2)   # (float32 sums)
    assert p.bearing_model.max_error_deg < (0.01 if w == 1920 else 0.02)
    # a formula that misses the tolerance says so in the notes (products.json), one that meets it not
    missed = [n for n in p.notes if "misses its tolerance" in n]
    assert bool(missed) == (p.bearing_model.max_error_deg > 0.01), (p.notes, p.bearing_model.max_error_deg)


def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "seaeye_calib", *args], capture_output=True, text=True)


@pytest.mark.parametrize("content", ['{"format": "seaeye-camera/1"', '{"format": "seaeye-camera/1", "imagersize": [704, 576], '
                                     '"lensmodel": "LENSMODEL_OPENCV5", "intrinsics": [400,400,350,290,0,0,0,0,0], '
                                     '"mount": {"height_m": -30, "pitch_deg": -15}}'])
def test_bad_camera_exits_1_and_writes_nothing(tmp_path, content):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    r = _run_cli("export", str(bad), "-o", str(tmp_path / "out"))
    assert r.returncode == 1
    assert "bad.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_bad_arguments_exit_2(tmp_path):
    assert _run_cli("export", str(EXAMPLE), "-o", str(tmp_path), "--formats", "gif").returncode == 2
    assert _run_cli("export").returncode == 2


def test_frame_of_wrong_size_is_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "f.png"), np.zeros((10, 10, 3), np.uint8))
    r = _run_cli("export", str(EXAMPLE), "-o", str(tmp_path / "o"), "--frame", str(tmp_path / "f.png"))
    assert r.returncode == 1 and "704×576" in r.stderr and not (tmp_path / "o").exists()
    # a frame that is not there, or a grey one: one line, no OpenCV warning before it; grey is drawn
    r = _run_cli("export", str(EXAMPLE), "-o", str(tmp_path / "o"), "--frame", str(tmp_path / "none.jpg"))
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        f"seaeye export: error: {tmp_path / 'none.jpg'}: cannot read: No such file or directory"], r.stderr
    cv2.imwrite(str(tmp_path / "grey.png"), np.full((576, 704), 90, np.uint8))
    assert main(["export", str(EXAMPLE), "-o", str(tmp_path / "g"), "--frame", str(tmp_path / "grey.png"),
                 "--formats", "png"]) == 0
    assert cv2.imread(str(tmp_path / "g" / "range_rings.png")).shape[2] == 3


@pytest.mark.parametrize("yaw_deg,pitch_deg,size", [(180.0, -10.0, (160, 120)), (-170.0, -10.0, (160, 120)),
                                                     (0.0, 40.0, (160, 120)), (0.0, -10.0, (8, 6))],
                         ids=["aft", "aft-170", "sky", "8x6"])
def test_a_camera_facing_aft_or_seeing_no_sea_gets_its_maps(tmp_path, yaw_deg, pitch_deg, size):
    """A camera facing aft (its bearings all beyond ±89° of the bow, where tan b is infinite), one
    looking at the sky (no sea) and an 8 × 6 px one: `seaeye export` writes the maps — it ended in
    a traceback before. The aft camera's formula is relative to its own bearing (``offset_deg``)
    and states its max error over every sea pixel; the others get none (null) and a note. The aft
    maps are the geometry's own, and no bearing is −180 (float32 rounded one to it: (−180, 180])."""
    from seaeye_calib.camera_file import write_camera
    w, h = size
    cam = Camera.make("LENSMODEL_PINHOLE", [0.8 * w, 0.8 * w, (w - 1) / 2, (h - 1) / 2], size, height_m=20.0,
                      pitch_deg=pitch_deg, yaw_deg=yaw_deg)
    write_camera(tmp_path / "cam.json", cam)
    r = _run_cli("export", str(tmp_path / "cam.json"), "-o", str(tmp_path / "p"), "--formats", "npz")
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "p" / "products.json").read_text())
    z = np.load(tmp_path / "p" / "range.npz")
    b, rng = z["bearing_deg"], z["range_m"]
    if abs(yaw_deg) > 90 and w > 100:
        bm = BearingModel.from_dict(meta["bearing_model"])
        assert abs(((bm.offset_deg - yaw_deg + 180.0) % 360.0) - 180.0) <= 2.0   # (the sea's mean bearing)
        vv, uu = np.nonzero(np.isfinite(rng))
        err = np.abs(((bm(uu, vv) - b[vv, uu] + 180.0) % 360.0) - 180.0)
        assert err.max() <= bm.max_error_deg * (1 + 1e-6) + 1e-6 and bm.max_error_deg < 1e-3
        assert np.all(np.abs(bm(uu, vv)) <= 180.0)
    else:
        assert meta["bearing_model"] is None and any("no compact bearing model" in n for n in meta["notes"])
    assert b.shape == (h, w) and not np.any(b == -180.0) and np.all(b[np.isfinite(b)] <= 180.0)
    if pitch_deg > 0:
        assert np.all(np.isnan(rng))
    elif w > 100:
        vv, uu = np.nonzero(np.isfinite(rng))
        s, brg = (np.asarray(a) for a in pixel_to_range_bearing(cam, np.stack([uu, vv], -1).astype(float)))
        brg = np.degrees(brg)
        assert np.allclose(rng[vv, uu], s, rtol=1e-5) and np.all(np.abs(np.abs(brg) - 180.0) < 45.0)
        assert np.allclose(((b[vv, uu] - brg + 180.0) % 360.0) - 180.0, 0.0, atol=1e-4)


def test_a_lens_calibration_without_a_mount_is_refused(tmp_path):
    """A chessboard .cameramodel (the real OPENCV8 one of mrcal's docs) has a lens but no mount:
    its range maps would be those of a level camera 1 m above the sea (it exported them, exit 0).
    Refused with the reason; nothing written. A .cameramodel that export wrote (mount in its
    extrinsics) still exports."""
    r = _run_cli("export", str(SHARED_DATA / "mrcal" / "opencv8-0.cameramodel"),
                 "-o", str(tmp_path / "p"))
    if "no such file" in r.stderr.lower() or "not a readable" in r.stderr:
        pytest.skip("the shared mrcal data is not beside this checkout")
    assert r.returncode == 1 and "no mount" in r.stderr and not (tmp_path / "p").exists()
    assert main(["export", str(EXAMPLE), "-o", str(tmp_path / "a"), "--formats", "cameramodel"]) == 0
    assert main(["export", str(tmp_path / "a" / "camera.cameramodel"), "-o", str(tmp_path / "b"),
                 "--formats", "npz"]) == 0
