"""camera.json / INIT / .cameramodel reading and writing, against mrcal itself and the real models."""

from __future__ import annotations

import json

import mrcal
import numpy as np
import pytest

from conftest import REPO, field_pixels, shared
from seaeye_calib.camera_file import (camera_to_dict, read_camera, read_cameramodel, read_init, write_camera,
                                      write_cameramodel)
from seaeye_calib.errors import CameraFileError
from seaeye_calib.geometry import lens


def _example():
    return json.loads((REPO / "examples" / "thesis_camera.json").read_text())


def test_example_is_the_thesis_setup():
    c = read_camera(REPO / "examples" / "thesis_camera.json").camera
    assert c.imagersize == (704, 576) and float(c.height_m) == 30.0
    assert np.degrees(float(c.pitch_rad)) == pytest.approx(-15.0)
    fx, fy = np.asarray(c.intrinsics[:2])
    assert 2 * np.degrees(np.arctan(352 / fx)) == pytest.approx(82.0, abs=0.01)
    assert 2 * np.degrees(np.arctan(288 / fy)) == pytest.approx(60.0, abs=0.01)
    assert float(c.intrinsics[4]) == pytest.approx(-0.2)


def test_json_round_trip(tmp_path):
    cf = read_camera(REPO / "examples" / "thesis_camera.json")
    write_camera(tmp_path / "c.json", cf)
    again = read_camera(tmp_path / "c.json")
    assert camera_to_dict(again) == camera_to_dict(cf)
    assert camera_to_dict(cf)["covariance"]["parameters"][0] == "f"


def test_init_with_fov(tmp_path):
    d = {"imagersize": [704, 576], "hfov_deg": 82.0, "vfov_deg": 60.0,
         "mount": {"height_m": 31.0, "pitch_deg": -14.0}}
    (tmp_path / "init.json").write_text(json.dumps(d))
    c = read_init(tmp_path / "init.json").camera
    assert c.lensmodel == "LENSMODEL_OPENCV5"
    np.testing.assert_allclose(np.asarray(c.intrinsics[:4]),
                               [352 / np.tan(np.radians(41)), 288 / np.tan(np.radians(30)), 351.5, 287.5])
    assert np.all(np.asarray(c.intrinsics[4:]) == 0)
    with pytest.raises(CameraFileError, match="format"):
        read_camera(tmp_path / "init.json")  # a camera.json must say its format and intrinsics


def test_init_pixel_aspect_sets_fy(tmp_path):
    d = {"imagersize": [704, 576], "hfov_deg": 82.0, "vfov_deg": 60.0, "pixel_aspect": 1.1,
         "mount": {"height_m": 30.0, "pitch_deg": -15.0}}
    (tmp_path / "init.json").write_text(json.dumps(d))
    c = read_init(tmp_path / "init.json").camera
    assert float(c.intrinsics[1]) == pytest.approx(1.1 * float(c.intrinsics[0]))
    d["pixel_aspect"] = 0.0
    (tmp_path / "init.json").write_text(json.dumps(d))
    with pytest.raises(CameraFileError, match="pixel_aspect"):
        read_init(tmp_path / "init.json")


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.pop("imagersize"), "imagersize"),
    (lambda d: d.update(lensmodel="LENSMODEL_CAHVORE"), "unknown lens model"),
    (lambda d: d.update(intrinsics=[1.0, 2.0]), "takes a list of 9"),
    (lambda d: d["mount"].update(height_m=-3.0), r"mount.height_m.*must be >"),
    (lambda d: d["mount"].pop("pitch_deg"), "mount.pitch_deg"),
    (lambda d: d["mount"].update(pitch_deg="down"), "expected a finite number"),
    (lambda d: d.update(format="other/2"), "format"),
    (lambda d: d["covariance"].update(matrix=[[1.0]]), "covariance.matrix"),
    (lambda d: d["covariance"]["parameters"].__setitem__(0, "zoom"), "unknown parameter 'zoom'"),
    (lambda d: d["earth"].update(refraction_k=1.5), "earth.refraction_k"),
])
def test_bad_camera_json_names_the_problem(tmp_path, edit, match):
    d = _example()
    edit(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CameraFileError, match=match) as e:
        read_camera(p)
    assert str(p) in str(e.value)


@pytest.mark.parametrize("text, match", [("{", "not valid JSON"), ("[1, 2]", "JSON object"), ("", "not valid JSON")])
def test_malformed_json(tmp_path, text, match):
    p = tmp_path / "c.json"
    p.write_text(text)
    with pytest.raises(CameraFileError, match=match):
        read_camera(p)


@pytest.mark.parametrize("fov", [180.0, 0.0, -5.0, 200.0])
def test_impossible_fov(tmp_path, fov):
    p = tmp_path / "init.json"
    p.write_text(json.dumps({"imagersize": [704, 576], "hfov_deg": fov, "mount": {"height_m": 30, "pitch_deg": -15}}))
    with pytest.raises(CameraFileError, match="hfov_deg"):
        read_init(p)


@pytest.mark.parametrize("name", ["opencv8-0.cameramodel", "opencv8-1.cameramodel"])
def test_real_mrcal_models_import_project_and_export(tmp_path, name):
    path = shared("mrcal", name)
    ref = mrcal.cameramodel(str(path))
    cf = read_cameramodel(path)
    c = cf.camera
    assert c.lensmodel == "LENSMODEL_OPENCV8" and c.imagersize == (6016, 4016)
    assert cf.extra["mount_from"] == "placeholder"  # a lab chessboard frame is not a ship mount
    # identical projection over the field
    q = field_pixels(c.imagersize, 3000, seed=7)
    v = mrcal.unproject(q, *ref.intrinsics(), normalize=True)
    q_jax = np.asarray(lens.project(v, c.lensmodel, c.intrinsics))
    np.testing.assert_allclose(q_jax, mrcal.project(v, *ref.intrinsics()), atol=1e-9, rtol=0)
    # and back to an equal .cameramodel
    write_cameramodel(tmp_path / "out.cameramodel", cf)
    back = mrcal.cameramodel(str(tmp_path / "out.cameramodel"))
    assert back.intrinsics()[0] == ref.intrinsics()[0]
    np.testing.assert_array_equal(back.intrinsics()[1], ref.intrinsics()[1])
    np.testing.assert_array_equal(back.imagersize(), ref.imagersize())
    np.testing.assert_array_equal(back.valid_intrinsics_region(), ref.valid_intrinsics_region())


def test_seaeye_cameramodel_round_trip_keeps_the_mount(tmp_path):
    cf = read_camera(REPO / "examples" / "thesis_camera.json")
    d = _example()
    d["mount"].update(roll_deg=1.5, yaw_deg=-7.0)
    (tmp_path / "c.json").write_text(json.dumps(d))
    cf = read_camera(tmp_path / "c.json")
    write_camera(tmp_path / "c.cameramodel", cf)
    m = mrcal.cameramodel(str(tmp_path / "c.cameramodel"))
    # mrcal's own transform puts the camera 30 m above the sea-level frame, looking 15° down
    centre = mrcal.transform_point_rt(m.rt_ref_cam(), np.zeros(3))
    np.testing.assert_allclose(centre, [0, 0, -30.0], atol=1e-6)
    back = read_camera(tmp_path / "c.cameramodel")
    for k, v in d["mount"].items():
        assert camera_to_dict(back)["mount"][k] == pytest.approx(v, abs=1e-6)


def test_seaeye_cameramodel_round_trip_keeps_the_sea_model(tmp_path):
    """The Earth radius and refraction k are no part of mrcal's format: written as a comment line
    and read back (they fell back to 6371 km and 0.13: ranges +1.3 % at 10 km for k = 0.16). A
    .cameramodel without that line (mrcal's own, a hand edit) keeps the defaults."""
    d = _example()
    d["earth"] = {"radius_m": 6378137.0, "refraction_k": 0.16}
    (tmp_path / "c.json").write_text(json.dumps(d))
    write_camera(tmp_path / "c.cameramodel", read_camera(tmp_path / "c.json"))
    assert camera_to_dict(read_camera(tmp_path / "c.cameramodel"))["earth"] == d["earth"]
    text = (tmp_path / "c.cameramodel").read_text()
    (tmp_path / "plain.cameramodel").write_text("\n".join(x for x in text.splitlines() if "seaeye earth" not in x))
    assert camera_to_dict(read_camera(tmp_path / "plain.cameramodel"))["earth"] == {"radius_m": 6371000.0,
                                                                                   "refraction_k": 0.13}


def test_bad_cameramodel(tmp_path):
    p = tmp_path / "x.cameramodel"
    p.write_text("{ 'lensmodel': 'LENSMODEL_OPENCV5', 'intrinsics': [1, 2] }")
    with pytest.raises(CameraFileError, match="cameramodel"):
        read_camera(p)


def test_an_init_says_what_gave_its_pixel_aspect(tmp_path):
    """read_init records what gave fy/fx — calibrate's note on a two-FOV aspect reads it instead of
    reading the INIT file a second time."""
    base = {"imagersize": [704, 576], "mount": {"height_m": 30, "pitch_deg": -15}}
    for extra, want in (({"hfov_deg": 84.4, "vfov_deg": 61.7}, "fovs"), ({"hfov_deg": 84.4}, "square"),
                        ({"hfov_deg": 84.4, "vfov_deg": 61.7, "pixel_aspect": 1.1}, "pixel_aspect")):
        (tmp_path / "i.json").write_text(json.dumps({**base, **extra}))
        assert read_init(tmp_path / "i.json").aspect_from == want
    assert read_camera(REPO / "examples" / "thesis_camera.json").aspect_from == "intrinsics"


def test_read_camera_refuses_a_lens_without_a_mount_read_cameramodel_reads_it(tmp_path):
    """A chessboard .cameramodel (lab frame: no camera above a sea) is a lens: read_camera, the
    reader of export, horizon --camera and evaluate --camera, refuses it (it was a level camera 1 m
    up for all three; export alone checked); read_cameramodel gives the lens (--prior-intrinsics)."""
    m = mrcal.cameramodel(intrinsics=("LENSMODEL_PINHOLE", np.array([400.0, 400.0, 351.5, 287.5])),
                          imagersize=np.array([704, 576]))
    m.write(str(tmp_path / "lab.cameramodel"))
    with pytest.raises(CameraFileError, match="no mount"):
        read_camera(tmp_path / "lab.cameramodel")
    assert read_cameramodel(tmp_path / "lab.cameramodel").extra["mount_from"] == "placeholder"


# unknown keys: what a rewrite keeps (docs/formats.md, "Unknown top-level keys")

_USER_KEYS = {"vessel": "MV Example", "camera_serial": "X123", "site": {"port": "Kiel", "deck": 3},
              "notes": ["mast camera", 2020]}


def test_unknown_top_level_keys_survive_a_rewrite_unchanged(tmp_path):
    """Keys seaeye does not know (a vessel name, a serial, nested notes) come back as they were."""
    (tmp_path / "in.json").write_text(json.dumps({**_example(), **_USER_KEYS}))
    cf = read_camera(tmp_path / "in.json")
    assert cf.extra == _USER_KEYS
    write_camera(tmp_path / "out.json", cf)
    out = json.loads((tmp_path / "out.json").read_text())
    assert {k: out[k] for k in _USER_KEYS} == _USER_KEYS
    assert read_camera(tmp_path / "out.json").extra == _USER_KEYS


def test_an_init_keeps_unknown_keys_but_not_its_datasheet_lens_keys(tmp_path):
    """hfov_deg, vfov_deg and pixel_aspect are seaeye's (they became `intrinsics`): written again
    beside the intrinsics they would be a second, stale lens; the user's keys stay."""
    d = {"imagersize": [704, 576], "hfov_deg": 82.0, "vfov_deg": 60.0, "pixel_aspect": 1.2,
         "mount": {"height_m": 30.0, "pitch_deg": -15.0}, **_USER_KEYS}
    (tmp_path / "init.json").write_text(json.dumps(d))
    out = camera_to_dict(read_init(tmp_path / "init.json"))
    assert not {"hfov_deg", "vfov_deg", "pixel_aspect"} & set(out)
    assert {k: out[k] for k in _USER_KEYS} == _USER_KEYS and out["format"] == "seaeye-camera/1"


def test_an_owned_key_in_extra_never_overrides_the_camera(tmp_path):
    """`extra` holds only what seaeye does not own: a stale covariance, fit or mount put there (a
    CameraFile built from an old file's dict) is not written over — or instead of — the new ones."""
    import dataclasses
    old = read_camera(REPO / "examples" / "thesis_camera.json")
    stale = {"covariance": old.covariance, "fit": {"old": True}, "mount": {"height_m": 1.0, "pitch_deg": 0.0},
             "hfov_deg": 50.0, "format": "seaeye-camera/0"}
    cf = dataclasses.replace(old, covariance=None, fit=None, extra={**stale, **_USER_KEYS})
    out = camera_to_dict(cf)
    assert "covariance" not in out and "fit" not in out and "hfov_deg" not in out
    assert out["mount"]["height_m"] == 30.0 and out["format"] == "seaeye-camera/1"
    assert {k: out[k] for k in _USER_KEYS} == _USER_KEYS


def test_unknown_keys_inside_seaeye_objects_are_not_kept(tmp_path):
    """mount, earth, covariance and fit are seaeye's objects, rewritten whole from the camera: an
    unknown key inside one (it may describe the old values: a σ of the old height) is dropped."""
    d = _example()
    d["mount"]["height_note"] = "from the drawings"
    d["earth"]["source"] = "WGS84 mean"
    (tmp_path / "in.json").write_text(json.dumps(d))
    out = camera_to_dict(read_camera(tmp_path / "in.json"))
    assert set(out["mount"]) == {"height_m", "pitch_deg", "roll_deg", "yaw_deg"}
    assert set(out["earth"]) == {"radius_m", "refraction_k"}
    assert "height_note" not in out and "source" not in out  # not promoted to the top level either


def test_a_camera_file_in_another_encoding_says_which(tmp_path):
    """UTF-16 (Notepad's "Unicode") and Latin-1 text: named as such with the fix (both were "not a
    text file: it is binary data"); a BOM'd UTF-8 file is read."""
    import json as _json

    import pytest as _pytest

    from seaeye_calib.camera_file import read_init
    from seaeye_calib.errors import CameraFileError
    good = (REPO / "examples" / "thesis_camera.json").read_text()
    f = tmp_path / "c.json"
    f.write_bytes(good.encode("utf-16"))
    with _pytest.raises(CameraFileError, match="UTF-16 text .*save it as UTF-8"):
        read_init(f)
    f.write_bytes(_json.dumps({**_json.loads(good), "vessel": "Kö"}).encode("latin-1").replace(b"\\u00f6", b"\xf6"))
    with _pytest.raises(CameraFileError, match="not UTF-8 text"):
        read_init(f)
    f.write_bytes(b"\xef\xbb\xbf" + good.encode())
    assert read_init(f).camera.imagersize == (704, 576)
