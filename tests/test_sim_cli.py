"""``seaeye simulate``: arguments, exit codes, refusal to overwrite, and files other commands read."""

from __future__ import annotations

import json

import pytest

from seaeye_calib.camera_file import camera_from_dict, read_init
from seaeye_calib.cli import main

from test_sim_support import scratch


def test_simulate_writes_a_dataset_the_other_commands_can_read(capsys):
    out = scratch("cli")
    assert main(["simulate", str(out), "--frames", "1", "--targets", "2", "--seed", "3", "--quiet",
                 "--fog", "haze", "--refraction-k", "0.16", "--image-format", "png"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert (out / "frames" / "frame_0000.png").is_file()
    init = read_init(out / "camera_init.json")
    t = json.loads((out / "truth.json").read_text())
    cam = camera_from_dict(t["camera"]).camera
    assert float(cam.refraction_k) == 0.16 and float(init.camera.refraction_k) == 0.13
    assert t["frames"][0]["visibility_m"] == 35000.0
    assert t["simulation"]["options"]["fog"] == "haze"

    # a second run into the same folder is refused, --force replaces a dataset
    assert main(["simulate", str(out), "--frames", "1", "--targets", "1", "--quiet"]) == 1
    assert "not empty" in capsys.readouterr().err
    assert main(["simulate", str(out), "--frames", "1", "--targets", "1", "--quiet", "--force"]) == 0
    assert not (out / "frames" / "frame_0000.png").exists() and (out / "frames" / "frame_0000.jpg").exists()


def test_simulate_never_replaces_a_folder_that_is_not_a_dataset(capsys):
    out = scratch("notds")
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["simulate", str(out), "--frames", "1", "--targets", "1", "--quiet", "--force"]) == 1
    assert "not a dataset" in capsys.readouterr().err
    assert (out / "precious.txt").read_text() == "keep me"


@pytest.mark.parametrize("argv", [["--frames", "0"], ["--targets", "-1"], ["--target-range", "900,300"],
                                  ["--preset", "vga"], ["--fog", "soup"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(scratch("bad")), *argv])
    assert e.value.code == 2


def test_inconsistent_options_exit_2(capsys):
    assert main(["simulate", str(scratch("bad")), "--frames", "2", "--no-horizon-frames", "3", "--quiet"]) == 2
    assert "no_horizon_frames" in capsys.readouterr().err


def test_help_lists_the_options(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = capsys.readouterr().out
    for opt in ("--preset", "--frames", "--targets", "--seed", "--preview", "--fog", "--no-horizon-frames",
                "--refraction-k", "--workers"):
        assert opt in text
