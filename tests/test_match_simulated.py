"""match on datasets written by ``seaeye_calib.sim`` (the simulator, written independently of nav/):
truth detections (every visible vessel's true waterline pixel, AIS or not), the INIT camera guess
from the dataset (datasheet field of view, no distortion), and the truth to score against."""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict

import numpy as np
import pytest

sim = pytest.importorskip("seaeye_calib.sim")


def _simulate(root, preset, frames, seed):
    return sim.simulate_dataset(root, preset, frames=frames, targets=12, seed=seed)


def _truth_detections(root):
    truth = json.loads((root / "truth.json").read_text())
    lines, label, method = [], {}, {}
    for f in truth["frames"]:
        for t in f["targets"]:
            if t["visible"] and t["u"] is not None:
                # a waterline method on some records, none on others: match must carry it as given
                m = ("edge", "box-bottom", None)[len(lines) % 3]
                lines.append(json.dumps({"frame": f["file"], "u": t["u"], "v": t["v"], "score": 1.0,
                                         **({"waterline": m} if m else {})}))
                key = (f["file"], round(t["u"], 3), round(t["v"], 3))
                label[key], method[key] = t["mmsi"], m or ""
    (root / "detections.jsonl").write_text("\n".join(lines) + "\n")
    return truth, label, method


def _check(root, camera_file, tmp_path, min_right=0.99):
    from seaeye_calib.nav.job import run_match_job
    from seaeye_calib.nav.timeutil import parse_iso_utc
    truth, label, method = _truth_detections(root)
    out = tmp_path / "matches.csv"
    job = run_match_job(root, camera_file, out)
    rows = list(csv.DictReader(out.open()))
    keys = [(r["frame"], round(float(r["u"]), 3), round(float(r["v"]), 3)) for r in rows]
    lab = [label[k] for k in keys]
    assert [r["waterline"] for r in rows] == [method[k] for k in keys]   # the detection's method, carried
    n_ais = sum(1 for m in label.values() if m)
    right = sum(1 for r, m in zip(rows, lab) if m == int(r["mmsi"]))
    no_ais = sum(1 for m in lab if m is None)
    assert no_ais == 0, "a vessel without AIS was matched"
    assert right == len(rows), f"{len(rows) - right} matches to the wrong vessel"
    assert right >= min_right * n_ais, (right, n_ais, job.result.summary.lines())

    # range error against the truth waterline point, split into the GPS errors along the line of
    # sight (the target's AIS and the own ship's: simulated, irreducible) and the rest (fix times,
    # interpolation, hull model: ours)
    by = {(f["file"], t["mmsi"]): (f, t) for f in truth["frames"] for t in f["targets"]}
    gps = defaultdict(list)
    for a in csv.DictReader((root / "truth_ais.csv").open()):
        gps[int(a["mmsi"])].append((float(a["t_fix_unix"]), float(a["error_east_m"]), float(a["error_north_m"])))
    from seaeye_calib.nav import geodesy
    own_truth = {r["time_utc"]: r for r in csv.DictReader((root / "truth_own_ship.csv").open())}
    total, ours, along = [], [], []
    lat_total, lat_ours, lat_gps, dhead = [], [], [], []
    for r in rows:
        f, t = by[(r["frame"], int(r["mmsi"]))]
        o = own_truth[r["time_utc"]]
        # the own ship's GPS error (ours − truth) along the line of sight shortens the range by as much
        s_o, az_o = geodesy.range_azimuth(float(o["lat"]), float(o["lon"]), float(r["own_lat_deg"]),
                                          float(r["own_lon_deg"]))
        g = sorted(gps[int(r["mmsi"])])
        ts = parse_iso_utc(r["time_utc"])
        ee = np.interp(ts, [x[0] for x in g], [x[1] for x in g])
        en = np.interp(ts, [x[0] for x in g], [x[2] for x in g])
        az = math.radians(f["heading_deg"] + t["rel_bearing_deg"])
        los = ee * math.sin(az) + en * math.cos(az) - s_o * math.cos(math.radians(az_o) - az)
        e = float(r["range_m"]) - t["range_m"]
        total.append(e)
        ours.append(e - los)
        along.append(los)
        assert abs(e) < 3.0 * float(r["range_sigma_m"])
        # the same across the line of sight (the bearing): the lateral error at the target, in m,
        # against the GPS errors across it (target's AIS to the right of the line of sight, own
        # ship's to the left) and the own heading's error (gyro noise and 0.1° rounding: simulated)
        lat_g = ee * math.cos(az) - en * math.sin(az) - s_o * math.sin(math.radians(az_o) - az)
        dh = (float(r["own_heading_deg"]) - f["heading_deg"] + 180.0) % 360.0 - 180.0
        db = (float(r["rel_bearing_deg"]) - t["rel_bearing_deg"] + 180.0) % 360.0 - 180.0
        lat_e = t["range_m"] * math.radians(db)
        lat_total.append(lat_e)
        lat_ours.append(t["range_m"] * math.radians(db + dh) - lat_g)
        lat_gps.append(lat_g)
        dhead.append(dh)
        assert abs(db) < 3.0 * float(r["bearing_sigma_deg"])
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))
    assert rms(ours) < 0.5 * rms(along) and rms(ours) < 1.5, (rms(ours), rms(along))   # well below the GPS
    assert rms(total) < 10.0                             # (the simulated GPS RMS is 5–10 m per vessel)
    # bearing: what is left after the simulated GPS errors is ours (camera vs antenna position,
    # hull reference point, fix times, heading source/time): a metre-level lateral bias of near
    # vessels shows here, while in pixels it hides among the GPS errors of one or two near vessels
    assert rms(lat_ours) < 0.5 * rms(lat_gps) and rms(lat_ours) < 1.0, (rms(lat_ours), rms(lat_gps))
    assert abs(float(np.median(dhead))) < 0.05 and rms(dhead) < 0.1, (np.median(dhead), rms(dhead))
    return job, right, n_ais


@pytest.fixture(scope="module")
def sd_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim") / "sd"
    _simulate(root, "thesis-sd", 8, seed=1)
    return root


def test_simulated_thesis_sd_with_the_init_camera(sd_dataset, tmp_path):
    job, _, _ = _check(sd_dataset, sd_dataset / "camera_init.json", tmp_path)
    assert job.result.rows and all(r.frame.startswith("frames/") for r in job.result.rows)


def test_simulated_thesis_sd_with_the_true_camera(sd_dataset, tmp_path):
    truth = json.loads((sd_dataset / "truth.json").read_text())
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps(truth["camera"]))
    _check(sd_dataset, cam, tmp_path)


@pytest.mark.slow
def test_simulated_presets_and_seeds(tmp_path):
    """Both presets, three seeds each, INIT cameras: no wrong vessel anywhere; ≥ 99 % of the visible
    AIS targets matched over all, ≥ 98 % in every dataset. (What stays unmatched are AIS vessels a
    few pixels from a vessel without AIS: the association refuses such ambiguous pairs by design.)"""
    right = total = 0
    for preset in ("thesis-sd", "fullhd"):
        for seed in (3, 4, 5):
            root = tmp_path / f"{preset}-{seed}"
            _simulate(root, preset, 30, seed)
            job, r, n = _check(root, root / "camera_init.json", tmp_path, min_right=0.98)
            right, total = right + r, total + n
    assert right >= 0.99 * total, (right, total)
