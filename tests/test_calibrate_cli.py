"""`seaeye calibrate` from horizon.csv and matches.csv files: output, report, refusals, exit codes."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from seaeye_calib.camera_file import camera_to_dict, read_camera
from seaeye_calib.cli import main
from seaeye_calib.fit.synthetic import make_scene


def _write_inputs(tmp_path, scene, *, horizon=True):
    ds = tmp_path / "ds"
    ds.mkdir()
    with open(ds / "frames.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["file", "time_utc"])
        for i, name in enumerate(scene.obs.frames):
            w.writerow([name, f"2020-06-01T10:00:{i * 2 % 60:02d}.000Z"])
    o = scene.obs
    if horizon:
        with open(tmp_path / "horizon.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frame", "u", "v", "weight"])
            for fi, (u, v) in zip(o.h_frame, o.h_q):
                w.writerow([o.frames[fi], f"{u:.4f}", f"{v:.4f}", "1.0"])
    with open(tmp_path / "matches.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m"])
        for k in range(len(o.a_frame)):
            w.writerow([o.frames[o.a_frame[k]], "2020-06-01T10:00:00.000Z", o.a_mmsi[k], f"{o.a_q[k, 0]:.4f}",
                        f"{o.a_q[k, 1]:.4f}", f"{o.a_range_m[k]:.3f}", f"{np.degrees(o.a_bearing_rad[k]):.6f}",
                        f"{o.a_range_sigma_m[k]:.2f}"])
    init = camera_to_dict(scene.init)
    init.pop("intrinsics")
    init.pop("format")
    w_, _ = scene.init.imagersize
    init["hfov_deg"] = float(np.degrees(2 * np.arctan(w_ / 2 / float(scene.init.intrinsics[0]))))
    (tmp_path / "init.json").write_text(json.dumps(init))
    return ds


def test_calibrate_writes_camera_with_covariance_and_report(tmp_path):
    scene = make_scene(frames=30, ais_points=150, seed=1)
    ds = _write_inputs(tmp_path, scene)
    rc = main(["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
               "--matches", str(tmp_path / "matches.csv"), "-o", str(tmp_path / "camera.json"),
               "--detection-sigma-px", "0.3", "--report", str(tmp_path / "report"), "-q"])
    assert rc == 0
    cf = read_camera(tmp_path / "camera.json")
    assert cf.covariance["parameters"] == ["f", "cx", "cy", "k1", "k2", "k3", "height", "pitch", "roll", "yaw"]
    assert abs(float(cf.camera.height_m) - 30.0) < 0.5
    fit = cf.fit
    assert {p["name"] for p in fit["parameters"]} >= {"height", "pitch"}
    assert len(fit["frames"]) == 30 and fit["residuals"]["ais"]["count"] == 150
    page = (tmp_path / "report" / "report.html").read_text()
    assert "Calibration report" in page and page.count("data:image/png;base64,") >= 4
    # self-contained (the range rings were a file link) and the unfloored √(χ²/dof) shown
    assert 'src="range_rings.png"' not in page and "√(χ²/dof)" in page
    # the exported products of the fitted camera carry a finite range σ now
    assert main(["export", str(tmp_path / "camera.json"), "-o", str(tmp_path / "p"), "--formats", "npz"]) == 0
    z = np.load(tmp_path / "p" / "range.npz")
    assert np.isfinite(z["range_sigma_m"]).sum() > 1000


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "seaeye_calib", *args], capture_output=True, text=True)


def test_refused_problem_exits_1_and_writes_nothing(tmp_path):
    scene = make_scene(frames=2, ais_points=3, seed=4, with_horizon=False)
    ds = _write_inputs(tmp_path, scene, horizon=False)
    r = _cli("calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--matches", str(tmp_path / "matches.csv"),
             "-o", str(tmp_path / "camera.json"), "-q")
    assert r.returncode == 1, r.stderr
    assert "too few observations" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "camera.json").exists()


def test_bad_matches_file_names_the_line(tmp_path):
    scene = make_scene(frames=2, ais_points=3, seed=4, with_horizon=False)
    ds = _write_inputs(tmp_path, scene, horizon=False)
    lines = (tmp_path / "matches.csv").read_text().splitlines()
    lines[2] = lines[2].replace(lines[2].split(",")[5], "far")
    (tmp_path / "matches.csv").write_text("\n".join(lines) + "\n")
    r = _cli("calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--matches", str(tmp_path / "matches.csv"),
             "-o", str(tmp_path / "camera.json"), "-q")
    assert r.returncode == 1 and "matches.csv:3" in r.stderr and "range_m" in r.stderr
    # a line cut short: its field count, not "column 'range_sigma_m': expected a number, got None"
    lines[2] = ",".join(lines[1].split(",")[:6])
    (tmp_path / "matches.csv").write_text("\n".join(lines) + "\n")
    r = _cli("calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--matches", str(tmp_path / "matches.csv"),
             "-o", str(tmp_path / "camera.json"), "-q")
    assert r.returncode == 1 and "matches.csv:3: 6 fields, the header has 8" in r.stderr, r.stderr


@pytest.mark.parametrize("args", [["--free", "f,zoom"], ["--prior", "height=30"], [], ["--free", "f,fx"],
                                  ["--free", "f,f,height"], ["--prior", "foo=1:1"]])
def test_bad_arguments_exit_2(tmp_path, args):
    base = ["calibrate", str(tmp_path), "--init", "x.json", "-o", "y.json"] if args else ["calibrate"]
    assert _cli(*base, *args).returncode == 2


@pytest.mark.parametrize("free, message", [("k4", "'k4' does not exist in LENSMODEL_OPENCV5: its distortion "
                                                   "parameters are k1, k2, p1, p2, k3"), ("", "no parameter given")])
def test_free_names_the_lens_model_lacks_are_bad_arguments_with_the_names_it_has(tmp_path, free, message):
    """--free k4 with an OPENCV5 INIT: exit 2 naming the lens's own parameters (exit 1, no list);
    --free "" said "unknown parameter(s) (none)"."""
    scene = make_scene(frames=5, ais_points=20, seed=6)
    ds = _write_inputs(tmp_path, scene)
    r = _cli("calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--free", free, "-o", str(tmp_path / "c.json"))
    assert r.returncode == 2 and message in r.stderr and not (tmp_path / "c.json").exists(), r.stderr


@pytest.mark.parametrize("free,message", [
    ("f,cx,cy,k1,k2,k3,height,pitch,roll,yaw", "height cannot be fitted from the horizon alone"),
    ("pitch,roll,yaw", "yaw cannot be fitted without AIS points"),
    ("f,cx,k1,pitch,roll", "the observations do not determine f ±")])
def test_a_horizon_only_fit_of_what_a_horizon_cannot_see_is_refused(tmp_path, free, message):
    """A horizon alone fixes neither height (its dip trades with pitch) nor yaw (the horizon looks
    the same all round), nor — here — the focal length: refused with the reason and nothing
    written (they exited 0 with height 8e-6 m ± 2 m, yaw 7° ± 770°, f = 299 286 px). The
    attitude alone is a horizon's to fit."""
    scene = make_scene(frames=20, ais_points=0, seed=2)
    ds = _write_inputs(tmp_path, scene)
    base = ["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
            "-q"]
    r = _cli(*base, "--free", free, "-o", str(tmp_path / "camera.json"))
    assert r.returncode == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "camera.json").exists()
    assert main([*base, "--free", "pitch,roll", "-o", str(tmp_path / "att.json")]) == 0


def test_a_lens_calibration_gives_every_intrinsic_not_only_priors_on_the_free_ones(tmp_path):
    """--prior-intrinsics with a chessboard lens whose fy differs from INIT's aspect (and with
    tangential terms): under `--free f,…` the fixed fy/fx ratio and p1, p2 are the lens's, so the
    fit recovers the camera (INIT's aspect stayed: fy 601 against 543 px, height 12 σ off)."""
    import mrcal

    from seaeye_calib.fit.synthetic import thesis_truth
    truth = thesis_truth()
    intr = np.asarray(truth.intrinsics, float).copy()
    intr[1] *= 0.93                   # fy: an aspect INIT's hfov-only guess does not have
    intr[6:8] = [4e-4, -3e-4]         # p1, p2: not free below
    import equinox as eqx
    truth = eqx.tree_at(lambda c: c.intrinsics, truth, intr)
    scene = make_scene(truth, frames=20, ais_points=120, seed=3)
    ds = _write_inputs(tmp_path, scene)
    lens = tmp_path / "lens.cameramodel"
    mrcal.cameramodel(intrinsics=(truth.lensmodel, intr), imagersize=np.array(truth.imagersize)).write(str(lens))
    rc = main(["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
               "--matches", str(tmp_path / "matches.csv"), "--prior-intrinsics", str(lens),
               "--detection-sigma-px", "0.3", "-o", str(tmp_path / "camera.json"), "-q"])
    assert rc == 0
    cam = read_camera(tmp_path / "camera.json").camera
    got = np.asarray(cam.intrinsics, float)
    assert got[1] / got[0] == pytest.approx(intr[1] / intr[0], rel=1e-9)
    assert np.allclose(got[6:8], intr[6:8], atol=1e-12)
    assert abs(float(cam.height_m) - float(truth.height_m)) < 0.3


def test_horizon_and_matches_spelling_one_frame_two_ways_are_one_frame(tmp_path):
    """`seaeye horizon DATASET/frames` names frames by their file (frame0000.png), matches.csv by
    frames.csv's file (frames/frame0000.png): one frame, fitted with one attitude (it was two
    frames, each with an attitude of its own, and a vaguer height)."""
    from seaeye_calib.fit import observations_from_files
    scene = make_scene(frames=6, ais_points=30, seed=5)
    o = scene.obs
    _write_inputs(tmp_path, scene)   # horizon.csv: frame0000.png …
    frames = [f"frames/{f}" for f in o.frames]
    lines = (tmp_path / "matches.csv").read_text().splitlines()
    (tmp_path / "matches.csv").write_text("\n".join([lines[0]] + [f"frames/{x}" for x in lines[1:]]) + "\n")
    for order in (frames, None):
        obs = observations_from_files(tmp_path / "horizon.csv", tmp_path / "matches.csv", frame_order=order)
        assert sorted(obs.frames) == sorted(frames) and obs.n_frames == 6
        assert len(obs.h_frame) == len(o.h_frame) and set(obs.h_frame) == set(range(6))


def test_a_prior_on_a_parameter_left_fixed_sets_its_value(tmp_path):
    """`--prior height=29.2±0.05` with height not in --free: the measured height is the camera's
    (it was ignored with a note, camera.json keeping INIT's)."""
    scene = make_scene(frames=10, ais_points=60, seed=6)
    ds = _write_inputs(tmp_path, scene)
    rc = main(["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
               "--matches", str(tmp_path / "matches.csv"), "--free", "f,pitch,roll,yaw", "--prior", "height=29.2±0.05",
               "-o", str(tmp_path / "camera.json"), "-q"])
    assert rc == 0
    assert float(read_camera(tmp_path / "camera.json").camera.height_m) == pytest.approx(29.2, abs=1e-9)


def test_report_residual_arrows_point_from_the_detection_to_the_projection(monkeypatch):
    """The AIS residual arrows are drawn in data coordinates on the image's (inverted) v axis: a
    projection 2 px below its detection points down (the v component was negated: drawn upwards)."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    from seaeye_calib.fit import fit_camera
    from seaeye_calib.fit.report import _residual_plots
    from seaeye_calib.fit.solve import default_free
    scene = make_scene(frames=10, ais_points=80, seed=1)
    res = fit_camera(scene.init, scene.obs, default_free(scene.init.lensmodel))
    seen = {}
    real = Axes.quiver

    def quiver(self, x, y, u, v, *a, **k):
        seen["uv"] = (np.asarray(u), np.asarray(v))
        return real(self, x, y, u, v, *a, **k)

    monkeypatch.setattr(Axes, "quiver", quiver)
    _residual_plots(res, res.obs, res.camera)
    good = ~res.ais_outlier
    assert np.array_equal(seen["uv"][1], res.ais_residual_px[good, 1])


def test_calibrate_keeps_the_inputs_unknown_keys_and_replaces_its_own(tmp_path):
    """docs/formats.md: unknown top-level keys of the INIT (a vessel, a serial) are in camera.json,
    and again after camera.json is recalibrated; seaeye's keys are the new fit's — the datasheet
    hfov_deg is gone, the old covariance and fit are replaced, not kept beside the new ones (they
    dropped every unknown key)."""
    user = {"vessel": "MV Example", "camera_serial": "X123", "site": {"port": "Kiel", "deck": 3}}
    scene = make_scene(frames=10, ais_points=60, seed=6)
    ds = _write_inputs(tmp_path, scene)
    init = json.loads((tmp_path / "init.json").read_text())
    init["mount"]["installer_note"] = "tape measure"  # inside seaeye's mount object: not kept
    (tmp_path / "init.json").write_text(json.dumps({**init, **user}))
    fit_args = ["--horizon", str(tmp_path / "horizon.csv"), "--matches", str(tmp_path / "matches.csv"), "-q"]
    assert main(["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "-o", str(tmp_path / "first.json"),
                 *fit_args]) == 0
    first = json.loads((tmp_path / "first.json").read_text())
    assert {k: first[k] for k in user} == user
    assert "hfov_deg" not in first and "installer_note" not in first["mount"]
    # recalibrate the written camera with fewer free parameters: the covariance and fit are the
    # second fit's only, the user's keys still there
    assert main(["calibrate", str(ds), "--init", str(tmp_path / "first.json"), "-o", str(tmp_path / "second.json"),
                 "--free", "pitch,roll,yaw", *fit_args]) == 0
    second = json.loads((tmp_path / "second.json").read_text())
    assert {k: second[k] for k in user} == user
    assert second["covariance"]["parameters"] == ["pitch", "roll", "yaw"]
    assert [p["name"] for p in second["fit"]["parameters"]] == ["pitch", "roll", "yaw"]
    assert set(second) == set(first)


def test_the_valid_intrinsics_region_is_the_fitted_lens_own(tmp_path, capsys):
    """A chessboard's valid-intrinsics region describes that lens fit. INIT's goes on only while no
    lens parameter is free; with the lens refitted it is dropped with a note (it was copied into
    every camera.json); --prior-intrinsics gives its own region (INIT's was kept instead)."""
    import mrcal

    scene = make_scene(frames=10, ais_points=60, seed=6)
    ds = _write_inputs(tmp_path, scene)
    w, h = scene.init.imagersize
    init_region = [[10.0, 10.0], [w - 11.0, 10.0], [w - 11.0, h - 11.0], [10.0, h - 11.0], [10.0, 10.0]]
    init = json.loads((tmp_path / "init.json").read_text())
    (tmp_path / "init.json").write_text(json.dumps({**init, "valid_intrinsics_region": init_region}))
    base = ["calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
            "--matches", str(tmp_path / "matches.csv")]
    region = lambda name: json.loads((tmp_path / name).read_text()).get("valid_intrinsics_region")

    assert main([*base, "--free", "height,pitch,roll,yaw", "-o", str(tmp_path / "mount.json"), "-q"]) == 0
    assert region("mount.json") == init_region

    capsys.readouterr()
    assert main([*base, "-o", str(tmp_path / "lens.json")]) == 0
    assert region("lens.json") is None
    assert "valid_intrinsics_region is not kept" in capsys.readouterr().err

    truth = scene.truth
    board = np.array([[100.0, 50.0], [w - 101.0, 50.0], [w - 101.0, h - 51.0], [100.0, h - 51.0], [100.0, 50.0]])
    lens = tmp_path / "board.cameramodel"
    mrcal.cameramodel(intrinsics=(truth.lensmodel, np.asarray(truth.intrinsics, float)),
                      imagersize=np.array(truth.imagersize), valid_intrinsics_region=board).write(str(lens))
    assert main([*base, "--prior-intrinsics", str(lens), "-o", str(tmp_path / "board.json"), "-q"]) == 0
    np.testing.assert_allclose(region("board.json"), board)


def test_an_output_that_cannot_be_written_is_refused_before_the_fit(tmp_path, monkeypatch, capsys):
    """calibrate -o FOLDER (or --report FILE): an argument error before anything runs (the
    automatic chain ran, minutes on a real dataset, then died with IsADirectoryError, the fit lost
    and no camera.json)."""
    import seaeye_calib.fit

    monkeypatch.setattr(seaeye_calib.fit, "fit_camera", lambda *a, **k: pytest.fail("fitted"))
    scene = make_scene(frames=5, ais_points=20, seed=6)
    ds = _write_inputs(tmp_path, scene)
    (tmp_path / "folder").mkdir()
    base = ["calibrate", str(ds), "--init", str(tmp_path / "init.json")]
    for args, message in ((["-o", str(tmp_path / "folder")], "-o/--output: "),
                          (["-o", str(tmp_path / "c.json"), "--report", str(tmp_path / "init.json")], "--report: ")):
        with pytest.raises(SystemExit) as exit_:
            main([*base, *args])
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and message in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "folder", "horizon.csv", "init.json", "matches.csv"]


def test_a_file_the_system_refuses_at_run_time_is_one_line_not_a_traceback(tmp_path):
    """A place that passes the checks but takes no files (/proc) or a camera file that is an
    image: one line naming the file, exit 1 (both gave Python tracebacks)."""
    import cv2
    png = tmp_path / "camera.json"
    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((4, 4), np.uint8))
    png.write_bytes((tmp_path / "x.png").read_bytes())
    r = _cli("export", str(png), "-o", str(tmp_path / "p"))
    assert r.returncode == 1 and f"{png}: not a text file: it is a PNG image" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    if Path("/proc/self").is_dir():
        example = Path(__file__).resolve().parents[1] / "examples" / "thesis_camera.json"
        r = _cli("export", str(example), "-o", "/proc/seaeye-test/products", "--formats", "npz")
        assert r.returncode == 1 and "Traceback" not in r.stderr and "/proc/seaeye-test" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_files_with_no_rows_are_named_when_nothing_can_be_fitted(tmp_path):
    """--horizon and --matches given, both with their header only: the refusal names the files
    (it asked for --horizon and --matches, as if they had not been given)."""
    scene = make_scene(frames=5, ais_points=20, seed=6)
    ds = _write_inputs(tmp_path, scene)
    for name in ("horizon.csv", "matches.csv"):
        f = tmp_path / name
        f.write_text(f.read_text().splitlines()[0] + "\n")
    r = _cli("calibrate", str(ds), "--init", str(tmp_path / "init.json"), "--horizon", str(tmp_path / "horizon.csv"),
             "--matches", str(tmp_path / "matches.csv"), "-o", str(tmp_path / "c.json"))
    assert r.returncode == 1 and not (tmp_path / "c.json").exists()
    assert f"{tmp_path / 'horizon.csv'} has no rows; {tmp_path / 'matches.csv'} has no rows" in r.stderr, r.stderr


def test_trailing_commas_and_optional_columns_left_out_are_read(tmp_path):
    """whole_rows: empty fields past the header's (a trailing comma, as spreadsheets write) and
    optional columns left out at a line's end are fine (they were refused as "7 fields, the header
    has 6"); a line short of a required column is not."""
    from seaeye_calib.errors import InputFileError
    from seaeye_calib.fit.observations import read_horizon_csv
    h = tmp_path / "h.csv"
    h.write_text("frame,u,v,weight,sigma_px,confidence\na,1,2,1,0.3,0.9,\nb,3,4,1\n")
    frames, q, _ = read_horizon_csv(h)
    assert frames == ["a", "b"] and q.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    h.write_text("frame,u,v,weight\na,1,2\n")
    with pytest.raises(InputFileError, match=r"h.csv:2: 3 fields, the header has 4"):
        read_horizon_csv(h)
    h.write_text("frame,u,v,weight\na,1,2,1,7\n")
    with pytest.raises(InputFileError, match=r"h.csv:2: 5 fields, the header has 4"):
        read_horizon_csv(h)
