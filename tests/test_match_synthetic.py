"""match end to end on a synthetic dataset built here: nmea.log from a known scene, frames.csv, and
detections that are the true waterline points projected with each frame's true ship attitude (plus
vessels without AIS and missed detections). The truth is computed independently of nav/hull.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.synth import make_scene, synth_nmea_lines
from seaeye_calib.nav.timeutil import format_iso_utc

T0 = 1591005600.0
N_FRAMES = 24


def _camera():
    from seaeye_calib.geometry import Camera
    return Camera.make("LENSMODEL_OPENCV5", [935.0, 935.0, 959.5, 539.5, -0.06, 0.015, 1e-4, -1e-4, 0.0],
                       (1920, 1080), height_m=30.0, pitch_deg=-4.0, roll_deg=0.3, yaw_deg=2.0)


def _truth_waterline(scene, v, t):
    """Range and relative bearing of vessel v's near-side waterline on the line of sight to its hull
    centre (the simulator's definition), from the scene's true positions and heading."""
    lat, lon, cog = v.mover.at(t)
    hdg = (cog + v.heading_offset_deg) % 360.0
    a, b, c, d = v.dims
    clat, clon = geodesy.offset(lat, lon, hdg, 0.5 * (a - b), 0.5 * (d - c))
    olat, olon, ocog = scene.own_at(t)
    s, azi1, azi2 = geodesy.inverse(olat, olon, clat, clon)
    gamma = math.radians(azi2 + 180.0 - hdg)          # line of sight (centre → own) in the hull frame
    d_near = _exit_by_bisection(0.5 * (a + b), 0.5 * (c + d), math.cos(gamma), math.sin(gamma))
    return s - d_near, geodesy.wrap180(azi1 - ocog)   # own heading = own COG in the synthetic log


def _inside(hl, hb, x, y, bow=0.25):
    """The waterline model of nav/hull.py as a point test: rectangle aft, elliptic bow forward."""
    lb = bow * 2 * hl
    xb = hl - lb
    if abs(y) > hb or abs(x) > hl:
        return False
    return x <= xb or ((x - xb) / lb) ** 2 + (y / hb) ** 2 <= 1.0


def _exit_by_bisection(hl, hb, ux, uy):
    lo, hi = 0.0, 2.0 * (hl + hb)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _inside(hl, hb, mid * ux, mid * uy) else (lo, mid)
    return lo


@pytest.mark.parametrize("deg", [0.0, 10.0, 30.0, 45.0, 60.0, 89.0, 90.0, 135.0, 180.0, -20.0])
def test_waterline_model_closed_form_equals_bisection(deg):
    from seaeye_calib.nav.hull import waterline_exit_m
    ux, uy = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    assert waterline_exit_m(60.0, 10.0, ux, uy) == pytest.approx(_exit_by_bisection(60.0, 10.0, ux, uy), abs=1e-9)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from seaeye_calib.camera_file import camera_to_dict
    from seaeye_calib.nav.visibility import in_image, predict_px
    root = tmp_path_factory.mktemp("synthset")
    cam = _camera()
    (root / "camera.json").write_text(json.dumps(camera_to_dict(cam)))
    scene = make_scene(24, seed=21, radius_m=9000.0, n_anchored=4, n_class_b=4)
    # from 400 s before the first frame: every vessel's static data (every 6 min) is in the log
    lines = synth_nmea_lines(scene, T0 - 400.0, 480.0, seed=22, shuffle_fraction=0.02)
    (root / "nmea.log").write_text("\n".join(lines) + "\n")
    rng = np.random.default_rng(23)
    times = T0 + 3.0 * np.arange(N_FRAMES) + rng.uniform(0, 0.9, N_FRAMES).round(3)
    frames = [f"frames/{k:03d}.png" for k in range(N_FRAMES)]
    (root / "frames.csv").write_text("file,time_utc\n" + "".join(
        f"{f},{format_iso_utc(t)}\n" for f, t in zip(frames, times)))
    det_lines, truth = [], {}
    att = np.radians(np.c_[rng.normal(0.0, 1.0, N_FRAMES), rng.normal(0.0, 2.5, N_FRAMES)])
    rb = np.array([[_truth_waterline(scene, v, t) for v in scene.vessels] for t in times])   # (F, V, 2)
    q_all = predict_px(cam, rb[..., 0], rb[..., 1], att[:, 0:1], att[:, 1:2], math.radians(0.3))  # gyro 0.3° off
    for k, f in enumerate(frames):
        dets = []
        for i, v in enumerate(scene.vessels):
            q = q_all[k, i]
            if np.isfinite(q).all() and in_image(cam, q[None], 0.0)[0] and rng.uniform() > 0.05:
                dets.append((v.mmsi, q + rng.normal(0, 0.5, 2)))
        for _ in range(3):   # vessels without AIS: somewhere on the sea below the horizon
            dets.append((0, np.array([rng.uniform(0, 1919), rng.uniform(560, 1079)])))
        for mmsi, q in dets:
            det_lines.append(json.dumps({"frame": f, "u": float(q[0]), "v": float(q[1]), "score": 0.9}))
            truth[(f, round(float(q[0]), 3), round(float(q[1]), 3))] = mmsi
    (root / "detections.jsonl").write_text("\n".join(det_lines) + "\n")
    return root, scene, truth


def test_match_synthetic_dataset(dataset, tmp_path):
    import csv
    from seaeye_calib.nav.job import run_match_job
    root, scene, truth = dataset
    out = tmp_path / "matches.csv"
    job = run_match_job(root, root / "camera.json", out, candidates=tmp_path / "cands.csv")
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0])[:8] == ["frame", "time_utc", "mmsi", "u", "v", "range_m", "rel_bearing_deg",
                                 "range_sigma_m"]
    n_ais_dets = sum(1 for m in truth.values() if m)
    right = sum(1 for r in rows if truth[(r["frame"], float(r["u"]), float(r["v"]))] == int(r["mmsi"]))
    wrong_vessel = sum(1 for r in rows if truth[(r["frame"], float(r["u"]), float(r["v"]))] not in (0, int(r["mmsi"])))
    no_ais = sum(1 for r in rows if truth[(r["frame"], float(r["u"]), float(r["v"]))] == 0)
    assert wrong_vessel == 0 and no_ais == 0
    assert right >= 0.97 * n_ais_dets, (right, n_ais_dets, job.result.summary.lines())
    # AIS range and bearing at the frame time against the truth: within the encoding, fix times and hull model
    err_r, err_b = [], []
    for r in rows:
        v = next(v for v in scene.vessels if v.mmsi == int(r["mmsi"]))
        from seaeye_calib.nav.timeutil import parse_iso_utc
        tr, tb = _truth_waterline(scene, v, parse_iso_utc(r["time_utc"]))
        err_r.append(abs(float(r["range_m"]) - tr) / float(r["range_sigma_m"]))
        err_b.append(abs(geodesy.wrap180(float(r["rel_bearing_deg"]) - tb)))
    assert np.median(err_r) < 0.2 and max(err_r) < 2.0
    assert max(err_b) < 0.1    # degrees (heading quantised to 0.1° in the synthetic HDT)
    # the gyro's 0.3° bias is found as the frames' heading correction
    offs = [float(r["heading_offset_deg"]) for r in rows]
    assert np.median(offs) == pytest.approx(0.3, abs=0.05)
    assert (tmp_path / "cands.csv").exists()
    s = job.result.summary
    assert s.matched == len(rows) and s.unmatched_detections >= 3 * N_FRAMES


def test_cli_match_strict_and_refusals(dataset, tmp_path, capsys):
    from seaeye_calib.cli import main
    root, _, _ = dataset
    out = tmp_path / "m.csv"
    assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "matched" in err and "nmea.log" in err and out.exists()
    # one corrupted line: counted, reported; --strict fails before writing
    bad = tmp_path / "bad.log"
    text = (root / "nmea.log").read_text().splitlines()
    text[5] = text[5][:-1] + ("0" if text[5][-1] != "0" else "1")
    bad.write_text("\n".join(text) + "\n")
    out2 = tmp_path / "m2.csv"
    assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out2), "--nmea", str(bad)]) == 0
    assert "bad_checksum ×1 (line 6)" in capsys.readouterr().err
    out3 = tmp_path / "m3.csv"
    assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out3), "--nmea", str(bad),
                 "--strict"]) == 1
    err = capsys.readouterr().err
    assert "--strict" in err and "bad_checksum" in err and not out3.exists()
    assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out3),
                 "--detections", str(tmp_path / "none.jsonl")]) == 1
    assert "cannot read" in capsys.readouterr().err
    # a whole file of which no line is usable is the wrong file: refused, naming it (0 matches
    # were written, exit 0)
    for opt, wrong in (("--nmea", root / "frames.csv"), ("--detections", root / "nmea.log")):
        assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out3), opt, str(wrong)]) == 1
        err = capsys.readouterr().err
        assert f"{wrong}: no usable line: " in err and "right file?" in err and not out3.exists(), err
    # … but one log of several that is unusable is said, and the others are used
    assert main(["match", str(root), "--camera", str(root / "camera.json"), "-o", str(out3),
                 "--nmea", str(root / "nmea.log"), "--nmea", str(root / "frames.csv")]) == 0
    err = capsys.readouterr().err
    assert "frames.csv: " in err and "warning: no usable line, is it the right file?" in err and out3.exists(), err


def test_match_with_iso_prefixed_log_and_with_a_dma_csv(dataset, tmp_path):
    """The same scene through the other input shapes: an ISO-prefixed NMEA log, and AIS from a DMA
    CSV export (own ship still from NMEA) — the same vessels are matched."""
    import csv
    from datetime import datetime, timezone
    from seaeye_calib.nav.job import run_match_job
    from seaeye_calib.nav.nmea import read_nmea
    root, scene, truth = dataset
    ref = run_match_job(root, root / "camera.json", tmp_path / "ref.csv").result.rows
    key = lambda rows: sorted((r.frame, r.mmsi) for r in rows)
    # ISO prefixes instead of TAG blocks
    iso = tmp_path / "iso.log"
    iso.write_text("\n".join(synth_nmea_lines(scene, T0 - 400.0, 480.0, seed=22, time_style="iso")) + "\n")
    rows = run_match_job(root, root / "camera.json", tmp_path / "iso.csv", nmea=[iso]).result.rows
    assert len(set(key(rows)) ^ set(key(ref))) <= 0.02 * len(ref)
    # AIS as a DMA CSV (fix times from the NMEA decode), own ship from the NMEA lines only
    log = read_nmea(root / "nmea.log")
    statics = {s.mmsi: s for s in log.statics}
    header = ("# Timestamp,Type of mobile,MMSI,Latitude,Longitude,Navigational status,ROT,SOG,COG,Heading,IMO,"
              "Callsign,Name,Ship type,Cargo type,Width,Length,Type of position fixing device,Draught,"
              "Destination,ETA,Data source type,A,B,C,D")
    with open(tmp_path / "aisdk.csv", "w", newline="") as f:
        f.write(header + "\n")
        w = csv.writer(f)
        for p in log.positions:
            st = statics.get(p.mmsi)
            dims = [int(st.to_bow_m), int(st.to_stern_m), int(st.to_port_m), int(st.to_starboard_m)] if st else [""] * 4
            ts = datetime.fromtimestamp(p.time_s, timezone.utc).strftime("%d/%m/%Y %H:%M:%S")
            w.writerow([ts, "Class A" if p.msg_type != 18 else "Class B", p.mmsi, f"{p.lat_deg:.6f}", f"{p.lon_deg:.6f}",
                        "At anchor" if p.nav_status == 1 else "Under way using engine", "", p.sog_kn, p.cog_deg,
                        p.heading_deg if p.heading_deg == p.heading_deg else "", "", "", "", "", "", "", "",
                        "GPS", "", "", "", "AIS", *dims])
    own_only = tmp_path / "own.log"
    own_only.write_text("".join(x + "\n" for x in (root / "nmea.log").read_text().splitlines() if "$" in x))
    rows = run_match_job(root, root / "camera.json", tmp_path / "csv.csv", nmea=[own_only],
                         ais_csv=[tmp_path / "aisdk.csv"]).result.rows
    assert len(set(key(rows)) ^ set(key(ref))) <= 0.02 * len(ref)
