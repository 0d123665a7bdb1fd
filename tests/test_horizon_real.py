"""Horizon detector on real infrared frames with hand-labelled horizons (shared/data/ir_horizon).

39 thermal frames (384×288) from FJsRepo/InfML-HDD with 13 integer (x, y) horizon points each: low
contrast, bright breaking waves below the horizon. Reported (printed in the test output): median
and 95th percentile of |Δv| between the detected curve and the labels at the labelled columns, the
refusals, and wrong horizons (found, with median |Δv| > 5 px: a different edge, typically a surf
line; the labels themselves are integers drawn by hand, ±1–2 px). No parameter is set per frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import SHARED_DATA
from seaeye_calib.vision import detect_horizon

DATA = SHARED_DATA / "ir_horizon"

pytestmark = pytest.mark.skipif(not (DATA / "labels.jsonl").is_file(), reason=f"no real IR frames at {DATA}")


def _frames():
    labels = {}
    for line in (DATA / "labels.jsonl").read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            labels[Path(d["raw_file"]).name] = (np.array(d["x_coordinate"], float), np.array(d["y_coordinate"], float))
    return [(p, labels[p.name]) for p in sorted((DATA / "images").glob("*.png")) if p.name in labels]


def test_real_ir_frames(request):
    frames = _frames()
    assert len(frames) == 39
    errs, refused, wrong, rows = [], 0, [], []
    for path, (x, y) in frames:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        res = detect_horizon(img)  # RGBA grey as stored: the detector drops alpha itself
        if not res.found:
            refused += 1
            rows.append(f"  {path.name}: refused: {res.reason}")
            continue
        e = res.v_at(x) - y
        if np.median(np.abs(e)) > 5.0:
            wrong.append((path.name, round(float(np.median(e)), 1), round(res.confidence, 2)))
            continue
        errs.append(e)
    e = np.abs(np.concatenate(errs))
    med, p95 = float(np.median(e)), float(np.percentile(e, 95))
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\nreal IR horizon frames: {len(frames)} frames, {len(frames) - refused - len(wrong)} right, "
              f"{refused} refused, {len(wrong)} wrong {wrong}; at the labelled columns of the right ones "
              f"median |dv| {med:.2f} px, p95 {p95:.2f} px\n" + "\n".join(rows))
    assert med <= 1.0
    assert p95 <= 3.0
    assert refused <= 12
    # goal: none (met in the last measurement). Borderline: 2021-08-29-21-12-43, whose faint horizon is
    # missed and whose first surf line has been seen to pass at confidence ≈ 0.57 after small changes
    # of the detector (docs/horizon.md, "known failures"); allowed once, and only at low confidence
    assert len(wrong) <= 1, wrong
    assert all(c < 0.7 for _, _, c in wrong), wrong
