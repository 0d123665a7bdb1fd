"""`seaeye calibrate` from horizon.csv and matches.csv files: output, report, refusals, exit codes."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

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
    assert "Calibration report" in page and page.count("data:image/png;base64,") >= 3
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


@pytest.mark.parametrize("args", [["--free", "f,zoom"], ["--prior", "height=30"], []])
def test_bad_arguments_exit_2(tmp_path, args):
    base = ["calibrate", str(tmp_path), "--init", "x.json", "-o", "y.json"] if args else ["calibrate"]
    assert _cli(*base, *args).returncode == 2
