"""`seaeye calibrate DATASET --init INIT` alone: the automatic horizon → match → fit → re-match chain.

The DATASET's detections.jsonl holds the simulator's true vessel boxes and waterline pixels (an
oracle detector), so this checks the loop itself — horizon detection, AIS matching with INIT, the fit,
re-matching with the fitted camera — against the true camera.
"""

from __future__ import annotations

import json

import pytest

from seaeye_calib.cli import main


@pytest.fixture(scope="module")
def sd_with_detections(tmp_path_factory):
    sim = pytest.importorskip("seaeye_calib.sim")
    out = tmp_path_factory.mktemp("auto") / "sd"
    sim.simulate_dataset(out, "thesis-sd", frames=16, targets=14, seed=12)
    truth = json.loads((out / "truth.json").read_text())
    with open(out / "detections.jsonl", "w") as f:
        for fr in truth["frames"]:
            for t in fr["targets"]:
                if t["visible"] and t["box"] is not None:
                    f.write(json.dumps({"frame": fr["file"], "time_utc": fr["time_utc"], "box": t["box"],
                                        "score": 1.0, "class": "boat", "u": t["u"], "v": t["v"]}) + "\n")
    init = json.loads((out / "camera_init.json").read_text())
    c = truth["camera"]["intrinsics"]
    init["pixel_aspect"] = c[1] / c[0]  # the sensor datasheet's fy/fx (see docs/model.md)
    (out / "init.json").write_text(json.dumps(init))
    return out, truth


def test_automatic_chain(sd_with_detections, tmp_path):
    ds, truth = sd_with_detections
    out = tmp_path / "camera.json"
    assert main(["calibrate", str(ds), "--init", str(ds / "init.json"), "-o", str(out), "-q"]) == 0
    cam = json.loads(out.read_text())
    auto = cam["fit"]["automatic"]
    work = tmp_path / "camera.auto"
    assert auto["work"] == str(work) and (work / "horizon.csv").exists() and (work / "matches_0.csv").exists()
    assert len(auto["rounds"]) >= 2 and auto["rounds"][0]["matches"] > 50 and auto["converged"] is True
    t = truth["camera"]
    assert abs(cam["mount"]["height_m"] - t["mount"]["height_m"]) < 1.0
    assert abs(cam["mount"]["pitch_deg"] - t["mount"]["pitch_deg"]) < 0.5
    assert abs(cam["intrinsics"][0] / t["intrinsics"][0] - 1) < 0.01


def test_automatic_chain_needs_frames(tmp_path, capsys):
    ds = tmp_path / "ds"
    ds.mkdir()
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"format": "seaeye-camera/1", "imagersize": [704, 576], "lensmodel": "LENSMODEL_OPENCV5",
                                "hfov_deg": 82, "mount": {"height_m": 30, "pitch_deg": -15, "roll_deg": 0, "yaw_deg": 0}}))
    assert main(["calibrate", str(ds), "--init", str(init), "-o", str(tmp_path / "c.json")]) == 1
    assert "frames.csv" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_unreadable_frames_or_no_log_are_refused_not_fitted_from_an_earlier_run(sd_with_detections, tmp_path,
                                                                                 capsys):
    """A DATASET whose frames are all unreadable: the detector processes none, and the chain
    refuses — it fitted a camera from the detections.jsonl an earlier run had left in the work
    folder (exit 0). A DATASET without nmea.log is refused before the horizon and detector runs,
    with advice calibrate can follow (it pointed at a --nmea calibrate does not have)."""
    import shutil
    ds, _ = sd_with_detections
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad, ignore=shutil.ignore_patterns("detections.jsonl"))
    for f in (bad / "frames").iterdir():
        f.write_bytes(b"not an image")
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(ds / "detections.jsonl", work / "detections.jsonl")   # an earlier run's
    out = tmp_path / "c.json"
    assert main(["calibrate", str(bad), "--init", str(ds / "init.json"), "-o", str(out), "--work", str(work),
                 "-q"]) == 1
    assert "no frame could be processed by the detector" in capsys.readouterr().err and not out.exists()
    (bad / "nmea.log").unlink()
    assert main(["calibrate", str(bad), "--init", str(ds / "init.json"), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "no nmea.log" in err and "seaeye match" in err and not out.exists()
    assert not (tmp_path / "c.auto").exists()   # refused up front: not even its work folder


def test_box_bottom_waterlines_are_fitted_by_their_column_only(tmp_path):
    """Matches whose waterline is a detector's fallback (matches.csv's ``waterline`` column, carried
    from detections.jsonl by match) are fitted by their column: the reader gives their row the
    fallback σ (30 px), edges and those given without a method none; when too few edges would
    carry the rows, the fallbacks' rows count too (their method blanked in the fit's copy)."""
    import csv
    from seaeye_calib.fit.auto import _fit_matches
    from seaeye_calib.fit.observations import FALLBACK_V_SIGMA_PX, read_matches_csv
    m = tmp_path / "m.csv"
    methods = ["box-bottom"] * 3 + ["box-offset"] * 2 + ["edge"] * 23 + [""] * 2
    with open(m, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg", "range_sigma_m", "waterline"])
        for i, meth in enumerate(methods):
            w.writerow([f"f{i}.png", "", 100 + i, f"{10.0 + i:.3f}", "100.250", 1000.0, 1.0, 10.0, meth])
    said = []
    assert _fit_matches(m, tmp_path / "m_fit.csv", said.append) == m
    assert "5 of 30" in said[0] and "column" in said[0]
    vs = read_matches_csv(m)["vs"]
    assert vs == [FALLBACK_V_SIGMA_PX] * 5 + [0.0] * 25
    out = _fit_matches(m, tmp_path / "m2.csv", said.append, min_kept=26)
    assert out != m and read_matches_csv(out)["vs"] == [0.0] * 30 and "fitted fully" in said[1]
    assert len(list(csv.DictReader(open(out)))) == 30


def test_a_fallback_row_has_no_weight_beside_its_column():
    """The AIS point's whitening: a fallback's row σ (30 px) added to v only; its column keeps the
    weight of an edge match's."""
    import numpy as np
    from seaeye_calib.fit.observations import Observations
    from seaeye_calib.fit.problem import ais_whitening
    from seaeye_calib.geometry.camera import Camera
    cam = Camera.make("LENSMODEL_PINHOLE", [500.0, 500.0, 352.0, 288.0], (704, 576), height_m=20.0, pitch_deg=-1.0)
    base = dict(frames=["a"], a_frame=np.zeros(2, int), a_q=np.array([[300.0, 300.0], [300.0, 300.0]]),
                a_range_m=np.full(2, 3000.0), a_bearing_rad=np.zeros(2), a_range_sigma_m=np.full(2, 5.0),
                a_bearing_sigma_rad=np.full(2, 1e-4), a_mmsi=np.arange(2))
    W = ais_whitening(cam, Observations(**base, a_v_sigma_px=np.array([0.0, 30.0])), np.zeros((1, 2)), 0.5)
    C = np.linalg.inv(np.swapaxes(W, 1, 2) @ W)   # the pixel covariance back
    assert C[1, 1, 1] - C[0, 1, 1] == pytest.approx(900.0, rel=1e-9)
    np.testing.assert_allclose([C[1, 0, 0], C[1, 0, 1]], [C[0, 0, 0], C[0, 0, 1]], rtol=1e-9, atol=1e-12)
    # without the field (old constructors), no extra σ
    W0 = ais_whitening(cam, Observations(**base), np.zeros((1, 2)), 0.5)
    np.testing.assert_allclose(W0[1], W0[0], rtol=1e-12)


def test_ctrl_c_in_the_detector_run_ends_the_chain(sd_with_detections, tmp_path, monkeypatch, capsys):
    """Ctrl-C while the chain's detector runs ends the run with nothing written (the chain carried
    on with the frames detected so far and wrote a camera, exit 0)."""
    import shutil

    from seaeye_calib.estimate.runner import Runner
    ds, _ = sd_with_detections
    nodet = tmp_path / "nodet"
    shutil.copytree(ds, nodet, ignore=shutil.ignore_patterns("detections.jsonl"))
    real, calls = Runner.process, []

    def process(self, image, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(self, image, **kw)

    monkeypatch.setattr(Runner, "process", process)
    out = tmp_path / "c.json"
    assert main(["calibrate", str(nodet), "--init", str(ds / "init.json"), "-o", str(out), "-q"]) == 1
    assert "interrupted" in capsys.readouterr().err and not out.exists() and len(calls) == 3
