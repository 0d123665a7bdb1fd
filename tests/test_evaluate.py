"""`seaeye evaluate`: exact statistics on hand-made truth, association edge cases, the pixel floor
against an independent closed form, strict JSON, and the command's files and exit codes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from seaeye_calib.camera_file import camera_to_dict
from seaeye_calib.cli import main
from seaeye_calib.errors import InputFileError
from seaeye_calib.evaluate import (BANDS_M, PLOT_FILES, band_index, evaluate, floor_relative_error, metrics_json,
                                   read_detections, read_matches, read_truth, wrap_deg, write_metrics, write_plots)
from seaeye_calib.geometry import Camera

# ------------------------------------------------------------------------------------------ helpers

FX, FY, CX, CY, W, H = 800.0, 800.0, 639.5, 479.5, 1280, 960
HEIGHT, PITCH_DEG, R_EARTH, K = 30.0, -5.0, 6371000.0, 0.13


@pytest.fixture(scope="module")
def pinhole():
    """A pinhole camera with no distortion, pitched down 5°, level, looking dead ahead."""
    return Camera.make("LENSMODEL_PINHOLE", [FX, FY, CX, CY], (W, H), height_m=HEIGHT, pitch_deg=PITCH_DEG,
                       earth_radius_m=R_EARTH, refraction_k=K)


def target(u, v, range_m, bearing_deg=0.0, *, visible=True, box=None, vid=None):
    return {"vessel_id": vid, "mmsi": None, "u": u, "v": v, "box": box, "range_m": range_m,
            "rel_bearing_deg": bearing_deg, "visible": visible}


def truth(*frames, camera=None):
    """truth.json with frames/frame_000k.jpg holding the given target lists."""
    d = {"format": "seaeye-truth/1",
         "frames": [{"file": f"frames/frame_{k:04d}.jpg", "time_utc": f"2020-06-01T10:00:{2 * k:02d}.000Z",
                     "pitch_deg": 0.0, "roll_deg": 0.0, "targets": [dict(t, vessel_id=t["vessel_id"] or j + 1)
                                                                     for j, t in enumerate(ts)]}
                    for k, ts in enumerate(frames)]}
    if camera is not None:
        d["camera"] = camera_to_dict(camera)
    return d


def det(u, v, range_m, bearing_deg=0.0, *, frame="frames/frame_0000.jpg", box=None, **kw):
    d = {"frame": frame, "u": u, "v": v, "range_m": range_m, "rel_bearing_deg": bearing_deg, "score": 0.9}
    if box is not None:
        d["box"] = box
    d.update(kw)
    return d


def strict_loads(text: str):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


# -------------------------------------------------------------------------------- exact statistics

def test_band_statistics_are_exact():
    # five targets in 0–1 km with relative errors +1 %, −2 %, +3 %, +4 %, −5 %; two in 3–5 km
    errs = [0.01, -0.02, 0.03, 0.04, -0.05]
    ts = [target(100.0 * (i + 1), 600.0, 500.0 + 50 * i) for i in range(5)]
    ts += [target(700.0, 500.0, 4000.0), target(900.0, 500.0, 3000.0)]
    ds = [det(t["u"], t["v"], t["range_m"] * (1 + e)) for t, e in zip(ts, errs)]
    ds += [det(700.0, 500.0, 4000.0 * 1.10), det(900.0, 500.0, 3000.0 * 0.80)]
    m = evaluate(ds, truth(ts))
    b0 = m.bands[0]
    assert b0.count == 5 and b0.matched == 5 and b0.recall == 1.0
    assert b0.median_abs_rel_error == pytest.approx(0.03, abs=1e-12)
    assert b0.mean_abs_rel_error == pytest.approx(0.03, abs=1e-12)
    # numpy linear percentile: rank 0.9·(5−1) = 3.6 between 4 % and 5 % → 4.6 %
    assert b0.p90_abs_rel_error == pytest.approx(0.046, abs=1e-12)
    assert b0.median_rel_error == pytest.approx(0.01, abs=1e-12)
    assert b0.mean_rel_error == pytest.approx(0.002, abs=1e-12)
    b3 = m.bands[3]
    assert b3.count == 2 and b3.median_abs_rel_error == pytest.approx(0.15, abs=1e-12)
    assert b3.p90_abs_rel_error == pytest.approx(0.1 + 0.9 * 0.1, abs=1e-12)
    for i in (1, 2, 4, 5):
        b = m.bands[i]
        assert b.count == 0 and b.median_abs_rel_error is None and b.p90_abs_rel_error is None and b.recall is None
    assert m.overall.count == 7
    assert m.recall == 1.0 and m.precision == 1.0 and m.bearing_mae_deg == pytest.approx(0.0)


def test_sigma_honesty_is_exact():
    """median |error| / range_sigma_m and the share within 1 σ, over the detections with a σ."""
    ts = [target(100.0 * (i + 1), 600.0, 500.0 + 50 * i) for i in range(5)]
    errs_m, sig = [10.0, -30.0, 5.0, 40.0, 1.0], [20.0, 10.0, 10.0, 20.0, None]   # |z| 0.5, 3, 0.5, 2, –
    ds = [det(t["u"], t["v"], t["range_m"] + e, range_sigma_m=s) for t, e, s in zip(ts, errs_m, sig)]
    b0 = evaluate(ds, truth(ts)).bands[0]
    assert b0.sigma_count == 4 and b0.count == 5
    assert b0.median_abs_z == pytest.approx(1.25, abs=1e-12) and b0.within_1_sigma == pytest.approx(0.5)
    assert evaluate([det(t["u"], t["v"], t["range_m"]) for t in ts], truth(ts)).bands[0].median_abs_z is None
    # the bearing's: errors 0.1, −0.3, 0.05, 0.4° over σ 0.2, 0.1, 0.1, 0.2° → |z| 0.5, 3, 0.5, 2
    ds = [det(t["u"], t["v"], t["range_m"], t["rel_bearing_deg"] + e, bearing_sigma_deg=s)
          for t, e, s in zip(ts, [0.1, -0.3, 0.05, 0.4, 0.01], [0.2, 0.1, 0.1, 0.2, None])]
    m = evaluate(ds, truth(ts))
    assert m.bands[0].bearing_median_abs_z == pytest.approx(1.25, abs=1e-9)
    assert m.overall.bearing_median_abs_z == pytest.approx(1.25, abs=1e-9)


def test_band_edges_are_half_open():
    assert [b for b in BANDS_M][-1] == (10000.0, math.inf)
    assert band_index(999.999) == 0 and band_index(1000.0) == 1 and band_index(0.0) == 0
    assert band_index(5000.0) == 4 and band_index(9999.9) == 4 and band_index(10000.0) == 5
    assert band_index(50000.0) == 5 and band_index(math.nan) is None
    ts = [target(100.0, 600.0, 1000.0), target(300.0, 600.0, 10000.0), target(500.0, 600.0, 2999.999)]
    m = evaluate([det(t["u"], t["v"], t["range_m"]) for t in ts], truth(ts))
    assert [b.count for b in m.bands] == [0, 1, 1, 0, 0, 1]
    d = strict_loads(metrics_json(m))
    assert d["bands"][5]["range_min_m"] == 10000.0 and d["bands"][5]["range_max_m"] is None
    assert [(b["range_min_m"], b["range_max_m"]) for b in d["bands"][:5]] == [
        (0.0, 1000.0), (1000.0, 2000.0), (2000.0, 3000.0), (3000.0, 5000.0), (5000.0, 10000.0)]


def test_bearing_error_wraps_around():
    np.testing.assert_allclose(wrap_deg([-180.0, 180.0, 540.0, 359.0, -359.0, 0.5, -190.0]),
                               [180.0, 180.0, 180.0, -1.0, 1.0, 0.5, 170.0])
    ts = [target(100.0, 600.0, 500.0, 179.0), target(400.0, 600.0, 700.0, -179.5), target(700.0, 600.0, 800.0, 10.0)]
    ds = [det(100.0, 600.0, 500.0, -179.0), det(400.0, 600.0, 700.0, 179.5), det(700.0, 600.0, 800.0, 9.0)]
    m = evaluate(ds, truth(ts))
    # errors: −179 − 179 = −358 → +2°; 179.5 − (−179.5) = 359 → −1°; −1°
    assert m.bearing_mae_deg == pytest.approx((2.0 + 1.0 + 1.0) / 3, abs=1e-12)
    assert m.bearing_median_error_deg == pytest.approx(-1.0, abs=1e-12)


# ------------------------------------------------------------------------------------ association

def test_two_detections_on_one_target_make_one_tp_and_one_fp():
    ts = [target(400.0, 500.0, 2500.0)]
    ds = [det(401.0, 500.0, 2600.0), det(398.0, 500.0, 2400.0)]  # the nearer one (1 px) is the match
    m = evaluate(ds, truth(ts))
    assert m.counts["matched"] == 1 and m.counts["false_positives"] == 1
    assert m.recall == 1.0 and m.precision == 0.5
    assert m.bands[2].median_rel_error == pytest.approx(0.04, abs=1e-12)


def test_of_two_detections_the_nearer_in_pixels_is_the_pair_whatever_their_boxes():
    """A detection 3 px from the target with a 10 px box and one 8 px away with a 40 px box: the
    nearer is the true positive (divided by each one's gate the far one won, and the frame's
    median error was 30 % instead of 1 %)."""
    ts = [target(100.0, 100.0, 2000.0)]
    a = det(103.0, 100.0, 2020.0, box=[98.0, 90.0, 108.0, 100.0])
    b = det(108.0, 100.0, 2600.0, box=[88.0, 60.0, 128.0, 100.0])
    for ds in ([a, b], [b, a]):
        m = evaluate(ds, truth(ts))
        assert m.counts["matched"] == 1 and m.counts["false_positives"] == 1
        assert m.bands[2].median_rel_error == pytest.approx(0.01, abs=1e-12)


def test_a_frame_named_by_a_unicode_digit_is_an_unknown_frame_not_a_crash(tmp_path):
    """"²" is a digit to str.isdigit but no number to int: the line is reported as naming no frame
    and skipped (the run stopped with a ValueError)."""
    from seaeye_calib.evaluate.readers import read_detections
    p = tmp_path / "d.jsonl"
    p.write_text(json.dumps({"frame": "²", "u": 1.0, "v": 2.0, "range_m": 100.0}) + "\n"
                 + json.dumps({"frame": "frames/frame_0000.jpg", "u": 400.0, "v": 500.0, "range_m": 2500.0}) + "\n")
    m = evaluate(read_detections(p), truth([target(400.0, 500.0, 2500.0)]))
    assert m.counts["matched"] == 1


def test_a_band_of_misses_has_its_median_true_range_with_or_without_a_camera(pinhole):
    """A band whose targets were all missed states their median true range (as the docs say), also
    without a camera (it was null then, the camera's branch alone fell back to the misses)."""
    ts = [target(400.0, 500.0, 2500.0), target(200.0, 300.0, 7000.0), target(250.0, 300.0, 8000.0)]
    for cam in (None, pinhole):
        m = evaluate([det(401.0, 500.0, 2500.0)], truth(ts, camera=cam))
        assert m.bands[2].median_true_range_m == 2500.0
        assert m.bands[4].median_true_range_m == 7500.0


def test_false_positive_and_missed_target():
    ts = [target(100.0, 600.0, 500.0), target(900.0, 500.0, 4000.0), target(1100.0, 480.0, 12000.0)]
    ds = [det(100.5, 600.0, 510.0), det(600.0, 900.0, 120.0)]  # the second is on no target
    m = evaluate(ds, truth(ts))
    assert m.counts["matched"] == 1 and m.counts["false_positives"] == 1 and m.counts["missed"] == 2
    assert m.recall == pytest.approx(1 / 3) and m.precision == pytest.approx(0.5)
    assert [b.recall for b in m.bands] == [1.0, None, None, 0.0, None, 0.0]
    assert m.bands[3].missed == 1 and m.bands[3].count == 0 and m.bands[3].truth_visible == 1


def test_misses_in_frames_without_detections_count_unless_asked():
    ts0, ts1 = [target(100.0, 600.0, 500.0)], [target(200.0, 600.0, 600.0)]
    m = evaluate([det(100.0, 600.0, 500.0)], truth(ts0, ts1))
    assert m.recall == 0.5 and m.counts["frames_evaluated"] == 2
    m = evaluate([det(100.0, 600.0, 500.0)], truth(ts0, ts1), only_detected_frames=True)
    assert m.recall == 1.0 and m.counts["frames_evaluated"] == 1


def test_detection_on_not_visible_target_is_neither():
    ts = [target(300.0, 600.0, 800.0), target(600.0, 550.0, 1500.0, visible=False)]
    ds = [det(300.0, 600.0, 800.0), det(601.0, 550.0, 1400.0)]
    m = evaluate(ds, truth(ts))
    assert m.counts["matched"] == 1 and m.counts["ignored_not_visible"] == 1 and m.counts["false_positives"] == 0
    assert m.precision == 1.0 and m.recall == 1.0 and m.bands[1].count == 0
    # a visible target takes precedence over a hidden one at the same place
    ts = [target(600.0, 550.0, 1500.0, visible=False), target(602.0, 550.0, 1600.0)]
    m = evaluate([det(600.0, 550.0, 1600.0)], truth(ts))
    assert m.counts["matched"] == 1 and m.counts["ignored_not_visible"] == 0
    # a target with no waterline pixel and no box is never matched: the detection is a false positive
    m = evaluate([det(600.0, 550.0, 1600.0)], truth([target(None, None, 25000.0, visible=False)]))
    assert m.counts["false_positives"] == 1 and m.recall is None
    # a hull-down one with a box (its superstructure above the horizon): the middle of the box's
    # bottom stands for it, and a detection there is neither (a real ship, not a false alarm)
    hd = target(None, None, 22000.0, visible=False, box=[596.0, 546.0, 604.0, 550.0])
    m = evaluate([det(600.0, 551.0, None)], truth([hd]))
    assert m.counts["ignored_not_visible"] == 1 and m.counts["false_positives"] == 0 and m.precision is None
    m = evaluate([det(600.0, 570.0, None)], truth([hd]))   # 20 px below it: outside the gate
    assert m.counts["false_positives"] == 1


def test_gate_scales_with_the_box():
    ts = [target(500.0, 500.0, 2000.0)]
    assert evaluate([det(506.0, 500.0, 2000.0)], truth(ts)).counts["matched"] == 0      # 6 px > 5 px
    box = [490.0, 470.0, 510.0, 500.0]                                                   # 20×30 → gate 15 px
    assert evaluate([det(506.0, 500.0, 2000.0, box=box)], truth(ts)).counts["matched"] == 1
    assert evaluate([det(516.0, 500.0, 2000.0, box=box)], truth(ts)).counts["matched"] == 0
    # the truth box stands in when the detection has none
    ts = [target(500.0, 500.0, 2000.0, box=box)]
    assert evaluate([det(506.0, 500.0, 2000.0)], truth(ts)).counts["matched"] == 1
    assert evaluate([det(506.0, 500.0, 2000.0)], truth(ts), gate_box_fraction=0.1).counts["matched"] == 0


def test_assignment_is_optimal_not_greedy():
    # greedy nearest-first would pair the 4.5 px detection with the target at 8 (3.5 px) and leave
    # the other two unpaired; the assignment pairs both
    ts = [target(100.0, 500.0, 2000.0), target(108.0, 500.0, 2100.0)]
    ds = [det(104.5, 500.0, 2000.0), det(112.0, 500.0, 2100.0)]
    m = evaluate(ds, truth(ts))
    assert m.counts["matched"] == 2 and m.counts["false_positives"] == 0
    assert m.bands[2].max_abs_rel_error == pytest.approx(0.0, abs=1e-12)


def test_detection_without_range_counts_as_found():
    ts = [target(100.0, 600.0, 500.0), target(300.0, 440.0, 15000.0)]
    ds = [det(100.0, 600.0, 505.0), det(300.0, 440.0, None), det(700.0, 100.0, math.nan)]
    m = evaluate(ds, truth(ts))
    assert m.recall == 1.0 and m.counts["detections_without_range"] == 2
    b = m.bands[5]
    assert b.matched == 1 and b.no_range == 1 and b.count == 0 and b.median_abs_rel_error is None
    assert b.bearing_count == 1
    strict_loads(metrics_json(m))


def test_frames_are_found_by_path_base_name_index_and_time():
    ts = [target(100.0, 600.0, 500.0)]
    tr = truth([], ts)  # the target is in frame 1
    for ref in ({"frame": "/data/run1/frames/frame_0001.jpg"}, {"frame": "frame_0001.jpg"}, {"frame": 1},
                {"frame": "./frames/frame_0001.jpg"}, {"frame": None, "time_utc": "2020-06-01T10:00:02.001Z"}):
        d = dict(det(100.0, 600.0, 500.0), **ref)
        assert evaluate([d], tr).counts["matched"] == 1, ref
    m = evaluate([det(100.0, 600.0, 500.0, frame="elsewhere/other.jpg")], tr)
    assert m.counts["detections_unknown_frame"] == 1 and m.counts["matched"] == 0 and m.notes


def test_matches_as_truth_has_no_recall(tmp_path):
    p = tmp_path / "matches.csv"
    p.write_text("frame,time_utc,mmsi,u,v,range_m,rel_bearing_deg,range_sigma_m\n"
                 "frames/frame_0000.jpg,2020-06-01T10:00:00.000Z,230000001,100.0,600.0,500.0,1.0,5.0\n"
                 "frames/frame_0000.jpg,2020-06-01T10:00:00.000Z,230000002,400.0,500.0,2500.0,-3.0,10.0\n")
    rows = read_matches(p)
    ds = [det(100.0, 600.0, 550.0, 1.5), det(900.0, 500.0, 3000.0)]
    m = evaluate(ds, rows)
    assert m.recall is None and m.precision is None and not m.truth_complete
    assert m.counts["false_positives"] is None and m.counts["unmatched_detections"] == 1
    assert m.counts["unmatched_truth"] == 1 and m.bands[0].median_rel_error == pytest.approx(0.1)
    assert m.bearing_mae_deg == pytest.approx(0.5)
    d = strict_loads(metrics_json(m))
    assert d["recall"] is None and d["truth_kind"] == "matches.csv"
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,time_utc,mmsi,u,v,range_m,rel_bearing_deg,range_sigma_m\nf.jpg,,1,1,2,-5,0,1\n")
    with pytest.raises(InputFileError, match=r"bad\.csv:2: column 'range_m'"):
        read_matches(bad)


# --------------------------------------------------------------------------------------- readers

def test_bad_detection_lines_are_counted_and_skipped(tmp_path):
    p = tmp_path / "d.jsonl"
    p.write_text(json.dumps(det(100.0, 600.0, 500.0)) + "\n"
                 "{not json\n"
                 "\n"
                 '{"frame": "frames/frame_0000.jpg", "u": "x", "v": 3}\n'
                 '{"frame": "frames/frame_0000.jpg", "u": 1, "v": 2, "range_m": NaN}\n'
                 '{"frame": "frames/frame_0000.jpg", "u": 1, "v": 2, "box": [5, 5, 1, 1]}\n'
                 '[1, 2]\n')
    d = read_detections(p)
    assert d.lines == [1, 5] and [n for n, _ in d.bad_lines] == [2, 4, 6, 7]
    m = evaluate(d, truth([target(100.0, 600.0, 500.0)]))
    assert m.counts["bad_detection_lines"] == 4 and m.counts["detections"] == 2 and m.inputs["detections"] == str(p)


def test_file_without_valid_line_is_an_error(tmp_path):
    p = tmp_path / "d.jsonl"
    p.write_text('\n{"u": 1}\nnope\n')
    with pytest.raises(InputFileError, match=r"d\.jsonl:2: 'frame'.*no valid detection"):
        read_detections(p)
    p.write_text("")
    with pytest.raises(InputFileError, match="empty"):
        read_detections(p)
    with pytest.raises(InputFileError, match=r"\[0\]"):
        evaluate([{"frame": "f.jpg"}], truth([]))


def test_bad_truth_names_the_key(tmp_path):
    p = tmp_path / "truth.json"
    tr = truth([target(100.0, 600.0, 500.0)])
    tr["frames"][0]["targets"][0]["range_m"] = "far"
    p.write_text(json.dumps(tr))
    with pytest.raises(InputFileError, match=r"truth\.json: key 'frames\[0\]\.targets\[0\]'"):
        read_truth(p)
    p.write_text("{")
    with pytest.raises(InputFileError, match=r"truth\.json:1: not valid JSON"):
        read_truth(p)


# --------------------------------------------------------------------------------- pixel floor

def _depression(s):
    """Spherical depression of the sea point at surface distance s (effective sphere): independent of
    geometry.earth. tan δ = (R + h − R cos φ) / (R sin φ), φ = s / R."""
    r = R_EARTH / (1 - K)
    phi = s / r
    return math.atan2(r + HEIGHT - r * math.cos(phi), r * math.sin(phi))


def _closed_form_floor(s, dv):
    """(near, far) for the centre column of the pinhole camera: v = cy + f tan(δ(s) − pitch_down)."""
    r = R_EARTH / (1 - K)
    pd = math.radians(-PITCH_DEG)
    dip = math.acos(r / (r + HEIGHT))
    s_h = r * dip
    v0 = CY + FY * math.tan(_depression(s) - pd)
    out = []
    for v in (v0 + dv, v0 - dv):
        d = pd + math.atan((v - CY) / FY)
        if d <= dip:
            out.append(math.inf)
            continue
        s2 = brentq(lambda x: _depression(x) - d, 1e-3, s_h, xtol=1e-10, rtol=1e-14, maxiter=500)
        out.append((s2 - s) / s)
    return v0, out[0], out[1]


def test_floor_matches_the_closed_form_at_the_centre_column(pinhole):
    from seaeye_calib.geometry import range_bearing_to_pixel
    ranges = np.array([150.0, 400.0, 1000.0, 3000.0, 8000.0, 15000.0, 20500.0])
    for dv in (0.3, 1.0):
        near, far = floor_relative_error(pinhole, ranges, 0.0, dv, sides=True)
        mx = floor_relative_error(pinhole, ranges, 0.0, dv)
        for k, s in enumerate(ranges):
            v0, n_ref, f_ref = _closed_form_floor(s, dv)
            q = np.asarray(range_bearing_to_pixel(pinhole, s, 0.0))
            assert q[0] == pytest.approx(CX, abs=1e-9) and q[1] == pytest.approx(v0, abs=1e-7)
            assert near[k] == pytest.approx(n_ref, rel=1e-7, abs=1e-12)
            if math.isinf(f_ref):
                assert math.isinf(far[k]) and math.isinf(mx[k])
            else:
                assert far[k] == pytest.approx(f_ref, rel=1e-7, abs=1e-12)
                assert mx[k] == pytest.approx(max(-n_ref, f_ref), rel=1e-7)
            assert near[k] < 0 and far[k] > 0
    # the flat-sea limit near the camera: s = h / tan δ, so Δs/s ≈ Δv · cos²(δ−θ_d) / (f · sin δ cos δ)...
    # at 150 m the ±1 px sides agree with the flat-sea closed form to < 0.1 % of their value
    s, dv, pd = 150.0, 1.0, math.radians(-PITCH_DEG)
    v0 = CY + FY * math.tan(math.atan(HEIGHT / s) - pd)
    flat = [(HEIGHT / math.tan(pd + math.atan((v - CY) / FY)) - s) / s for v in (v0 + dv, v0 - dv)]
    near, far = floor_relative_error(pinhole, s, 0.0, dv, sides=True)
    assert near == pytest.approx(flat[0], rel=2e-3) and far == pytest.approx(flat[1], rel=2e-3)
    # points that cannot be seen: NaN
    assert np.isnan(floor_relative_error(pinhole, 30000.0, 0.0, 1.0))
    with pytest.raises(ValueError):
        floor_relative_error(pinhole, 1000.0, 0.0, 0.0)


def test_band_floors_in_metrics(pinhole):
    ts = [target(100.0, 600.0, 600.0, 2.0), target(300.0, 600.0, 800.0, 4.0), target(500.0, 500.0, 4000.0, 6.0)]
    m = evaluate([det(t["u"], t["v"], t["range_m"], t["rel_bearing_deg"]) for t in ts], truth(ts, camera=pinhole))
    assert m.floor_bearing_deg == pytest.approx(4.0)
    b = m.bands[0]
    assert b.median_true_range_m == pytest.approx(700.0)
    f1 = b.floor(1.0)
    n, f = floor_relative_error(pinhole, 700.0, 4.0, 1.0, sides=True)
    assert f1.near_rel_error == pytest.approx(float(n)) and f1.far_rel_error == pytest.approx(float(f))
    assert b.floor(0.3).abs_rel_error < f1.abs_rel_error
    assert m.bands[1].floors == [] and len(m.bands[3].floors) == 2
    d = strict_loads(metrics_json(m))
    assert d["bands"][0]["floors"][1]["dv_px"] == 1.0 and d["floor_px"] == [0.3, 1.0]


# ------------------------------------------------------------------------------------ files, CLI

@pytest.fixture
def files(tmp_path, pinhole):
    ts = [target(100.0, 600.0, 600.0), target(300.0, 500.0, 2500.0), target(900.0, 470.0, 12000.0, -20.0),
          target(1000.0, 470.0, 15000.0, 10.0)]
    tr = truth(ts, ts, camera=pinhole)
    (tmp_path / "truth.json").write_text(json.dumps(tr))
    lines = [json.dumps(det(100.2, 600.0, 610.0, 0.1)), json.dumps(det(300.0, 500.5, 2400.0, -0.2)),
             json.dumps(det(900.0, 470.0, None, -20.05)), json.dumps(det(50.0, 50.0, 80.0)), "oops",
             json.dumps(det(100.0, 600.0, 590.0, 0.0, frame="frames/frame_0001.jpg"))]
    (tmp_path / "d.jsonl").write_text("\n".join(lines) + "\n")
    return tmp_path


def test_cli_writes_strict_json_and_plots(files, capsys):
    out = files / "eval"
    rc = main(["evaluate", "--detections", str(files / "d.jsonl"), "--truth", str(files / "truth.json"),
               "-o", str(out), "--label", "unit test"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "d.jsonl:5" in cap.err and "0–1 km" in cap.out
    d = strict_loads((out / "metrics.json").read_text())
    assert set(d) >= {"bands", "bearing_mae_deg", "recall", "precision"}
    assert len(d["bands"]) == 6
    for b in d["bands"]:
        assert {"range_min_m", "range_max_m", "count", "median_abs_rel_error", "mean_abs_rel_error",
                "p90_abs_rel_error"} <= set(b)
    assert d["counts"]["bad_detection_lines"] == 1 and d["counts"]["frames"] == 2
    assert d["recall"] == pytest.approx(4 / 8) and d["precision"] == pytest.approx(4 / 5)
    assert d["bands"][0]["count"] == 2 and d["bands"][0]["median_abs_rel_error"] == pytest.approx(0.0166666666667)
    assert d["label"] == "unit test" and d["inputs"]["truth"] == str(files / "truth.json")
    assert d["bands"][0]["floors"] and d["bands"][5]["no_range"] == 1
    # the table shows the no-range count beside n: the 10+ km row has none with a range, one without
    row = next(line for line in cap.out.splitlines() if line.strip().startswith("10+ km"))
    assert row.split()[2:4] == ["0", "1"], row
    assert "1 matched detections have no range" in cap.out
    assert (out / "associations.csv").read_text().count("\n") == 1 + 4 + 1 + 4  # header, matched, false positive, missed
    import cv2
    for name in PLOT_FILES:
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 200
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_cli_with_matches_and_without_camera(files, capsys):
    (files / "m.csv").write_text("frame,time_utc,mmsi,u,v,range_m,rel_bearing_deg,range_sigma_m\n"
                                 "frames/frame_0000.jpg,,230000001,100.0,600.0,600.0,0.0,5.0\n")
    rc = main(["evaluate", "--detections", str(files / "d.jsonl"), "--matches", str(files / "m.csv"),
               "-o", str(files / "ev"), "--no-plots"])
    assert rc == 0
    d = strict_loads((files / "ev" / "metrics.json").read_text())
    assert d["recall"] is None and d["precision"] is None and d["bands"][0]["floors"] == []
    assert not (files / "ev" / PLOT_FILES[0]).exists()
    assert "not meaningful" in capsys.readouterr().out


def test_cli_bad_file_exits_1_naming_file_and_line(files, capsys):
    (files / "bad.jsonl").write_text('{"frame": "frames/frame_0000.jpg"}\n')
    rc = main(["evaluate", "--detections", str(files / "bad.jsonl"), "--truth", str(files / "truth.json"),
               "-o", str(files / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "bad.jsonl:1:" in err and len(err.splitlines()) == 1
    assert not (files / "o").exists()
    (files / "far.jsonl").write_text(json.dumps(det(1.0, 2.0, 3.0, frame="nowhere.jpg")) + "\n")
    rc = main(["evaluate", "--detections", str(files / "far.jsonl"), "--truth", str(files / "truth.json"),
               "-o", str(files / "o")])
    assert rc == 1 and "far.jsonl" in capsys.readouterr().err and not (files / "o").exists()
    rc = main(["evaluate", "--detections", str(files / "missing.jsonl"), "--truth", str(files / "truth.json"),
               "-o", str(files / "o")])
    assert rc == 1 and "missing.jsonl" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [[], ["--truth", "t.json", "--matches", "m.csv"], ["--truth", "t.json",
                                   "--gate-px", "-1"], ["--truth", "t.json", "--floor-px", "0.3,x"]])
def test_cli_bad_arguments_exit_2(extra, capsys):
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--detections", "d.jsonl", "-o", "out", *extra])
    assert e.value.code == 2


def test_library_writers(tmp_path, pinhole):
    ts = [target(100.0, 600.0, 600.0)]
    m = evaluate([det(100.0, 600.0, 630.0)], truth(ts, camera=pinhole), label="lib")
    p = write_metrics(tmp_path / "new", m)
    assert strict_loads(p.read_text())["bands"][0]["median_abs_rel_error"] == pytest.approx(0.05)
    paths = write_plots(tmp_path / "new", m, camera=pinhole)
    assert [x.name for x in paths] == list(PLOT_FILES) and all(x.stat().st_size > 1000 for x in paths)


def test_tracked_values_replace_the_frames_own(tmp_path):
    p = tmp_path / "d.jsonl"
    p.write_text(json.dumps(det(100.0, 600.0, 550.0, 1.0, track=3, track_range_m=510.0, track_rel_bearing_deg=0.5,
                                track_range_sigma_m=9.0, track_bearing_sigma_deg=0.1)) + "\n"
                 + json.dumps(det(300.0, 600.0, 880.0, 0.0)) + "\n")   # (no track: keeps its own)
    t = truth([target(100.0, 600.0, 500.0, 0.0), target(300.0, 600.0, 800.0, 0.0)])
    own, tracked = evaluate(read_detections(p), t), evaluate(read_detections(p, use_tracks=True), t)
    assert own.bands[0].median_abs_rel_error == pytest.approx((0.1 + 0.1) / 2)
    assert tracked.bands[0].median_abs_rel_error == pytest.approx((0.02 + 0.1) / 2)
    assert own.bearing_mae_deg == pytest.approx(0.5) and tracked.bearing_mae_deg == pytest.approx(0.25)


def test_demo_table_shows_the_no_range_count(pinhole):
    """The demo's per-band table: a far target found but with no range is counted in `no rng` and
    is not in n; a band with no range at all still shows its count."""
    from seaeye_calib.demo import PresetResult, table
    ts = [target(100.0, 600.0, 500.0), target(300.0, 440.0, 15000.0), target(500.0, 450.0, 6000.0)]
    ds = [det(100.0, 600.0, 505.0), det(300.0, 440.0, None), det(500.0, 450.0, 6600.0)]
    m = evaluate(ds, truth(ts), camera=pinhole)
    cam = {"intrinsics": [FX, FY, CX, CY], "mount": {"height_m": HEIGHT, "pitch_deg": PITCH_DEG, "roll_deg": 0.0,
                                                     "yaw_deg": 0.0}}
    text = table(PresetResult("unit", m, m, cam, cam, 1.0))
    rows = {line.split()[0]: line.split() for line in text.splitlines()[2:8]}
    assert rows["0–1"][2:4] == ["1", "0"] and rows["5–10"][2:4] == ["1", "0"]
    assert rows["10+"][2:4] == ["0", "1"]
    assert "no rng" in text.splitlines()[1]


def test_demo_table_with_no_match_and_a_band_only_the_thesis_model_ranged(pinhole):
    """No detection matched: the table says "–" for the bearing MAE (it raised a TypeError on None);
    a band where seaeye has n = 0 still shows the thesis model's value there (it was dropped)."""
    from seaeye_calib.demo import PresetResult, table
    ts = [target(100.0, 600.0, 500.0)]
    none = evaluate([det(600.0, 100.0, 505.0)], truth(ts), camera=pinhole)
    cam = {"intrinsics": [FX, FY, CX, CY], "mount": {"height_m": HEIGHT, "pitch_deg": PITCH_DEG, "roll_deg": 0.0,
                                                     "yaw_deg": 0.0}}
    text = table(PresetResult("unit", none, none, cam, cam, 1.0))
    assert "bearing MAE: seaeye –" in text
    ours = evaluate([det(100.0, 600.0, None)], truth(ts), camera=pinhole)      # no range: n = 0 in 0–1 km
    thesis = evaluate([det(100.0, 600.0, 550.0)], truth(ts), camera=pinhole)   # the thesis model: 10 %
    row = [x for x in table(PresetResult("unit", ours, thesis, cam, cam, 1.0)).splitlines() if x.startswith("0–1")][0]
    assert row.split()[2:6] == ["0", "1", "—", "10.0%"]
