"""`seaeye horizon`: inputs (files, folder, DATASET, video), outputs (CSV, summary, overlays),
unreadable frames, camera files and exit statuses."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from conftest import write_mjpg
from seaeye_calib.camera_file import write_camera
from seaeye_calib.cli import main
from seaeye_calib.vision.horizon_scenes import render_scene


@pytest.fixture(scope="module")
def scenes():
    return {"clear": render_scene("clear", seed=21), "fog": render_scene("fog", seed=21),
            "ir": render_scene("ir", seed=22)}


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_folder_with_an_unreadable_frame(tmp_path, scenes, capsys):
    src = tmp_path / "in"
    src.mkdir()
    cv2.imwrite(str(src / "a_clear.png"), scenes["clear"].image)
    cv2.imwrite(str(src / "b_fog.jpg"), scenes["fog"].image)
    cv2.imwrite(str(src / "c_ir.png"), scenes["ir"].image)
    (src / "d_broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    out = tmp_path / "out" / "horizon.csv"
    rc = main(["horizon", str(src), "-o", str(out), "--overlay", str(tmp_path / "ov"), "--no-progress"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "d_broken.png: skipped" in err and "b_fog.jpg: no horizon" in err
    rows = _rows(out)
    assert list(rows[0]) == ["frame", "u", "v", "weight", "sigma_px", "confidence"]
    frames = {r["frame"] for r in rows}
    assert frames == {"a_clear.png", "c_ir.png"}  # the fog frame has no rows
    clear = [r for r in rows if r["frame"] == "a_clear.png"]
    u = np.array([float(r["u"]) for r in clear])
    v = np.array([float(r["v"]) for r in clear])
    assert np.median(np.abs(v - np.interp(u, np.arange(704), scenes["clear"].horizon_v))) < 0.2
    assert all(0 < float(r["weight"]) <= 1 for r in rows)
    summ = json.loads((tmp_path / "out" / "horizon.summary.json").read_text())
    st = {f["frame"]: f for f in summ["frames"]}
    assert st["b_fog.jpg"]["status"] == "refused" and st["b_fog.jpg"]["reason"]
    assert st["d_broken.png"]["status"] == "error"
    assert summ["totals"] == {**summ["totals"], "frames": 4, "found": 2, "refused": 1, "unreadable": 1}
    overlays = sorted(p.name for p in (tmp_path / "ov").iterdir())
    assert overlays == ["a_clear.png", "b_fog.png", "c_ir.png"]
    assert cv2.imread(str(tmp_path / "ov" / "a_clear.png")).shape == (576, 704, 3)


def test_dataset_folder_uses_frames_csv_names_and_a_camera(tmp_path, scenes):
    ds = tmp_path / "DS"
    (ds / "frames").mkdir(parents=True)
    cv2.imwrite(str(ds / "frames" / "f0.png"), scenes["clear"].image)
    cv2.imwrite(str(ds / "frames" / "f1.png"), scenes["fog"].image)
    (ds / "frames.csv").write_text("file,time_utc\nframes/f0.png,2020-06-01T10:00:00.000Z\n"
                                   "frames/f1.png,2020-06-01T10:00:02.000Z\n")
    cam = tmp_path / "cam.json"
    write_camera(cam, scenes["clear"].camera)
    out = tmp_path / "h.csv"
    assert main(["horizon", str(ds), "-o", str(out), "--camera", str(cam), "--no-progress"]) == 0
    assert {r["frame"] for r in _rows(out)} == {"frames/f0.png"}


def test_single_files_and_video(tmp_path, scenes):
    img = tmp_path / "x.png"
    cv2.imwrite(str(img), scenes["clear"].image)
    vid = write_mjpg(tmp_path / "v.avi", scenes["clear"].image, 2)
    out = tmp_path / "h.csv"
    assert main(["horizon", str(img), str(vid), "-o", str(out), "--no-progress"]) == 0
    assert {r["frame"] for r in _rows(out)} == {str(img), f"{vid}#0", f"{vid}#1"}


def test_failures_exit_1_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "h.csv"
    assert main(["horizon", str(tmp_path / "missing"), "-o", str(out)]) == 1
    assert "no such file or folder" in capsys.readouterr().err
    ds = tmp_path / "DS"
    ds.mkdir()
    (ds / "frames.csv").write_text("name,time\nx.png,0\n")
    assert main(["horizon", str(ds), "-o", str(out)]) == 1
    assert "frames.csv:1" in capsys.readouterr().err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"")
    assert main(["horizon", str(bad), "-o", str(out), "--no-progress"]) == 1
    assert "no frame could be read" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "h.summary.json").exists()   # (a failed run writes none)
    (ds / "frames.csv").write_text("file,time_utc\n")   # a DATASET of no frame (it exited 0)
    assert main(["horizon", str(ds), "-o", str(out), "--no-progress"]) == 1
    assert "no frame could be read" in capsys.readouterr().err


@pytest.mark.parametrize("args", [[], ["--min-confidence", "2"], ["--columns", "3"]])
def test_bad_arguments_exit_2(tmp_path, args):
    with pytest.raises(SystemExit) as e:
        main(["horizon", str(tmp_path), *(["-o", str(tmp_path / "h.csv")] if args else []), *args])
    assert e.value.code == 2


def test_overlays_of_frames_with_one_flat_name_keep_apart():
    """a.jpg and a.png, x/y.png and x__y.png flatten to one overlay name: the later frame's picture
    gets "~2" (it overwrote the earlier one's)."""
    from seaeye_calib.vision.horizon_io import OverlayNames, overlay_name
    names = OverlayNames()
    got = [names(n) for n in ("a.jpg", "a.png", "x/y.png", "x__y.png", "a.tif", "b~2.png")]
    assert got == ["a.png", "a~2.png", "x__y.png", "x__y~2.png", "a~3.png", "b_2.png"]
    assert len(set(got)) == len(got) and overlay_name("a.jpg") == "a.png"


def test_frames_of_another_size_than_the_camera_are_not_called_unreadable(tmp_path, capsys):
    """Read, but 64 × 48 against the camera's 704 × 576: counted apart, and with no other frame the
    error says so (it said "no frame could be read"), and nothing is written (a header-only CSV
    and its summary were left, "written")."""
    from conftest import REPO
    img = tmp_path / "small.png"
    cv2.imwrite(str(img), np.full((48, 64), 128, np.uint8))
    out = tmp_path / "h.csv"
    assert main(["horizon", str(img), "-o", str(out), "--camera", str(REPO / "examples" / "thesis_camera.json"),
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "1 of 1 are of another size than the camera's" in err and "no frame could be read" not in err
    assert "0 unreadable, 1 of the wrong size; nothing written" in err and " written in " not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.png"]


def test_the_summary_and_overlay_places_are_checked_before_the_frames(tmp_path, capsys):
    """--summary DIR / --overlay FILE are argument errors, and the default summary beside the CSV
    being a folder is refused before any frame (the CSV was written, then a traceback naming a
    temporary file that no longer existed)."""
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), np.full((48, 64), 128, np.uint8))
    (tmp_path / "adir").mkdir()
    for extra in (["--summary", str(tmp_path / "adir")], ["--overlay", str(img)]):
        with pytest.raises(SystemExit) as e:
            main(["horizon", str(img), "-o", str(tmp_path / "h.csv"), *extra])
        assert e.value.code == 2
    (tmp_path / "h2.summary.json").mkdir()
    assert main(["horizon", str(img), "-o", str(tmp_path / "h2.csv"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "h2.summary.json: is a folder" in err and "--summary FILE.json" in err, err
    assert not (tmp_path / "h.csv").exists() and not (tmp_path / "h2.csv").exists()
