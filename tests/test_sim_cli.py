"""``seaeye simulate``: arguments, exit codes, refusal to overwrite, and files other commands read."""

from __future__ import annotations

import json

import numpy as np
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
    # the sensor's pixel aspect, as a datasheet states it, sets INIT's fy/fx (not the two FOVs,
    # 6–12 % off through a pinhole for these lenses)
    fx, fy = t["camera"]["intrinsics"][:2]
    ix, iy = np.asarray(init.camera.intrinsics)[:2]
    assert init.aspect_from == "pixel_aspect" and abs(iy / ix - fy / fx) < 1e-4
    # its one key of its own says where the camera is, which stays true in the camera.json that
    # calibrate writes from it (unknown keys are kept); "not the true camera" did not
    assert init.extra == {"dataset": "seaeye simulate, preset thesis-sd, seed 3"}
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


def test_simulate_into_the_current_folder_and_through_a_link(capsys, monkeypatch):
    """OUT = "." (run from inside it): an empty folder gets a dataset, and --force replaces the
    dataset with a new one — it deleted both, the new one having been made inside the old, and
    ended in a traceback. The dataset folder has a plain folder's permissions (mkdtemp's were
    0700). A symbolic link as OUT is refused with the reason (rmtree refused it after rendering)."""
    import os
    import stat
    out = scratch("dot")
    out.mkdir()
    monkeypatch.chdir(out)
    assert main(["simulate", ".", "--frames", "1", "--targets", "1", "--quiet"]) == 0
    assert (out / "truth.json").is_file()
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~umask
    assert main(["simulate", ".", "--frames", "1", "--targets", "1", "--seed", "5", "--quiet", "--force"]) == 0
    assert json.loads((out / "truth.json").read_text())["simulation"]["seed"] == 5
    assert os.getcwd() == str(out) and not [p for p in out.parent.iterdir() if p.name.startswith(".dot.tmp")]
    link = out.parent / "dotlink"
    link.symlink_to(out)
    capsys.readouterr()
    assert main(["simulate", str(link), "--frames", "1", "--targets", "1", "--quiet", "--force"]) == 1
    assert "symbolic link" in capsys.readouterr().err and (out / "truth.json").is_file()


def test_target_range_is_kept_or_refused():
    """--target-range is the user's interval: a crowded spot retries another range in it (the range
    grew 3 % a try with no bound: 36 of 40 targets asked at 300–400 m lay up to 1.1 km away), too
    many targets for it are refused, and an interval wholly nearer than the own ship's clearance
    (250 m) is refused with that reason."""
    from seaeye_calib.errors import RefusedError
    from seaeye_calib.sim import build_scenario, get_preset
    from seaeye_calib.sim.options import SimOptions
    pre = get_preset("thesis-sd")
    for seed, (lo, hi), n in ((1, (5000.0, 6000.0), 12), (2, (400.0, 1200.0), 10)):
        scn = build_scenario(pre, SimOptions.from_kwargs(frames=1, targets=n, seed=seed, target_range_m=(lo, hi),
                                                         out_of_view=0))
        t_mid = scn.frame_t[0]
        lat, lon = scn.own.at(t_mid)[:2]
        from geographiclib.geodesic import Geodesic
        for p in scn.fleet:
            plat, plon = p.track.at(t_mid)[:2]
            s = Geodesic.WGS84.Inverse(lat, lon, float(plat), float(plon))["s12"]
            assert lo * 0.999 <= s <= hi * 1.001, (seed, s)
    with pytest.raises(RefusedError, match="too many targets"):
        build_scenario(pre, SimOptions.from_kwargs(frames=1, targets=40, seed=0, target_range_m=(300.0, 400.0)))
    with pytest.raises(RefusedError, match="250 m"):
        build_scenario(pre, SimOptions.from_kwargs(frames=1, targets=3, seed=0, target_range_m=(100.0, 200.0)))


def test_frames_stay_in_time_order_at_video_rates():
    """At 25 frames/s the 20 ms jitter (clipped at 60 ms) put a frame before the one before it;
    clipped at a quarter of the interval too, the times increase."""
    from seaeye_calib.sim import build_scenario, get_preset
    from seaeye_calib.sim.options import SimOptions
    for seed in range(4):
        scn = build_scenario(get_preset("thesis-sd"), SimOptions.from_kwargs(frames=40, seed=seed, frame_interval_s=0.04))
        assert np.all(np.diff(scn.frame_t) > 0.0)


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
