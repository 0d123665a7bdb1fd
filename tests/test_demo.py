"""``seaeye demo``: the whole chain end to end on a short thesis-sd run (~1.5 min on 2 cores).

No other test runs the demo's own glue (the INIT it hands calibrate, the thesis-model table); a
NameError there once passed `make test`."""

from __future__ import annotations

import json

import pytest

from seaeye_calib.cli import main


def test_demo_chain_on_a_short_thesis_sd_run_remakes_a_dataset_without_pixel_aspect(tmp_path, capsys):
    out = tmp_path / "demo"
    data = out / "thesis-sd" / "dataset"
    assert main(["simulate", str(data), "--preset", "thesis-sd", "--frames", "12", "--targets", "14", "--seed", "7",
                 "--quiet"]) == 0
    init = json.loads((data / "camera_init.json").read_text())
    del init["pixel_aspect"]   # as a dataset kept from before simulate wrote it
    (data / "camera_init.json").write_text(json.dumps(init))
    assert main(["demo", str(out), "--presets", "thesis-sd", "--frames", "12", "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "thesis" in table and "height" in table
    assert "pixel_aspect" in json.loads((data / "camera_init.json").read_text())   # made again
    p = out / "thesis-sd"
    for name in ("summary.txt", "camera.json", "report/report.html", "products/range.npz",
                 "evaluation/metrics.json", "evaluation_thesis/metrics.json", "evaluation_tracked/metrics.json"):
        assert (p / name).is_file(), name
    truth = json.loads((data / "truth.json").read_text())["camera"]["mount"]["height_m"]
    cam = json.loads((p / "camera.json").read_text())
    assert abs(cam["mount"]["height_m"] - truth) < 1.5   # 12 frames: σ ≈ 0.5 m (measured 30.46 for 30)


@pytest.mark.parametrize("args, message", [(["--presets", "foo"], "unknown preset(s) 'foo': choose from thesis-sd, fullhd"),
                                           (["--frames", "3"], "expected an integer >= 5")])
def test_bad_demo_arguments_exit_2(tmp_path, capsys, args, message):
    """A preset that does not exist or too few frames: exit 2, a bad argument (was 1)."""
    with pytest.raises(SystemExit) as e:
        main(["demo", str(tmp_path / "out"), *args])
    assert e.value.code == 2 and message in capsys.readouterr().err and not (tmp_path / "out").exists()
