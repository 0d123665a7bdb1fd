"""frames.csv and detections.jsonl readers: frame references, fallbacks, bad lines counted."""

from __future__ import annotations

import json

import pytest

from seaeye_calib.errors import InputFileError
from seaeye_calib.nav.dataset import read_detections_jsonl, read_frames_csv
from seaeye_calib.nav.timeutil import parse_iso_utc


def test_frames_csv(tmp_path):
    f = tmp_path / "frames.csv"
    f.write_text("file,time_utc\nframes/a.png,2020-06-01T10:00:00.040Z\nframes/b.png,yesterday\n"
                 ",2020-06-01T10:00:01Z\nframes/c.png,2020-06-01T10:00:02.000Z\n")
    frames, rep = read_frames_csv(f)
    assert [(fr.index, fr.file) for fr in frames] == [(0, "frames/a.png"), (1, "frames/c.png")]
    assert frames[0].time_s == parse_iso_utc("2020-06-01T10:00:00.040Z")
    assert rep.problems["malformed"] == 2 and rep.first_lines["malformed"] == [3, 4] and rep.balanced
    (tmp_path / "bad.csv").write_text("name,t\n")
    with pytest.raises(InputFileError, match="file,time_utc"):
        read_frames_csv(tmp_path / "bad.csv")


def test_detections_frame_references_and_fallbacks(tmp_path):
    frames_csv = tmp_path / "frames.csv"
    frames_csv.write_text("file,time_utc\nframes/a.png,2020-06-01T10:00:00.040Z\nframes/b.png,2020-06-01T10:00:02Z\n")
    frames, _ = read_frames_csv(frames_csv)
    lines = [
        {"frame": "frames/a.png", "u": 10.5, "v": 300.25, "pitch_deg": 0.5, "roll_deg": -1.0},
        {"frame": "b.png", "u": 11.0, "v": 301.0},                       # base name
        {"frame": 1, "box": [100, 200, 140, 260]},                        # index; box bottom-middle
        {"time_utc": "2020-06-01T10:00:00.0405Z", "u": 1.0, "v": 2.0},  # by time, within 1 ms
        {"frame": "frames/zzz.png", "u": 1.0, "v": 2.0},                 # unknown frame
        {"frame": "frames/a.png", "u": "x", "v": 2.0},                    # not a pixel
        "[1, 2]",
        "{not json",
    ]
    p = tmp_path / "d.jsonl"
    p.write_text("\n".join(x if isinstance(x, str) else json.dumps(x) for x in lines) + "\n\n")
    d = read_detections_jsonl(p, frames)
    assert d.of(0).tolist() == [[10.5, 300.25], [1.0, 2.0]]
    assert d.of(1).tolist() == [[11.0, 301.0], [120.0, 260.0]]
    assert d.attitude_deg == {0: (0.5, -1.0)}
    rep = d.report
    assert rep.used == 4 and rep.problems == {"bad_value": 1, "malformed": 3} and rep.balanced
    assert rep.first_lines["malformed"] == [6, 7, 8]


def test_a_numeric_frame_is_the_row_of_frames_csv_not_of_the_frames_with_a_time(tmp_path):
    """``"frame": 1`` is frames.csv's second row, also when the first row has no usable time (it
    counted the rows that parsed, and put the detection on the third frame, a second later, with no
    sign); the row without a time is no frame, and its detections are dropped as unmatched."""
    frames_csv = tmp_path / "frames.csv"
    frames_csv.write_text("file,time_utc\nframes/a.png,not-a-time\nframes/b.png,2020-06-01T10:00:01Z\n"
                          "frames/c.png,2020-06-01T10:00:02Z\n")
    frames, _ = read_frames_csv(frames_csv)
    assert [(fr.index, fr.file, fr.row) for fr in frames] == [(0, "frames/b.png", 1), (1, "frames/c.png", 2)]
    p = tmp_path / "d.jsonl"
    p.write_text("\n".join(json.dumps(x) for x in ({"frame": 1, "u": 10, "v": 20}, {"frame": 2, "u": 11, "v": 21},
                                                   {"frame": 0, "u": 12, "v": 22})) + "\n")
    d = read_detections_jsonl(p, frames)
    assert d.of(0).tolist() == [[10.0, 20.0]] and d.of(1).tolist() == [[11.0, 21.0]]
    assert d.report.problems == {"bad_value": 1}


def test_a_base_name_two_frames_share_pairs_neither(tmp_path):
    """``"frame": "f1.png"`` with frames camA/f1.png and camB/f1.png is not a frame (it was taken as
    the first, silently); a Windows spelling of a unique base name pairs (seaeye_calib.frame_names,
    the rule evaluate and calibrate use too)."""
    frames_csv = tmp_path / "frames.csv"
    frames_csv.write_text("file,time_utc\ncamA/f1.png,2020-06-01T10:00:00Z\ncamB/f1.png,2020-06-01T10:00:01Z\n"
                          "camB/f2.png,2020-06-01T10:00:02Z\n")
    frames, _ = read_frames_csv(frames_csv)
    p = tmp_path / "d.jsonl"
    p.write_text("\n".join(json.dumps(x) for x in ({"frame": "f1.png", "u": 1, "v": 2},
                                                   {"frame": "D:\\rec\\camB\\f2.png", "u": 3, "v": 4})) + "\n")
    d = read_detections_jsonl(p, frames)
    assert d.of(0).size == 0 and d.of(1).size == 0 and d.of(2).tolist() == [[3.0, 4.0]]
    assert d.report.problems == {"bad_value": 1}
