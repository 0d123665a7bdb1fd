"""Evaluation of detections against truth: range error by band, bearing error, recall, plots.

    from seaeye_calib import evaluate as ev
    m = ev.evaluate(ev.read_detections("det.jsonl"), ev.read_truth("sd/truth.json"))
    ev.write_metrics("eval/", m); ev.write_plots("eval/", m, camera=cam)
    ev.floor_relative_error(cam, 5000.0, 0.0, 1.0)      # the ±1 px floor at 5 km, dead ahead

Formulas, the association rule and the files: docs/evaluate.md.
"""

from seaeye_calib.evaluate.associate import Pair as Pair, associate_frame as associate_frame
from seaeye_calib.evaluate.floor import floor_relative_error as floor_relative_error
from seaeye_calib.evaluate.metrics import (BANDS_M as BANDS_M, BandStats as BandStats, Floor as Floor,
                                           Metrics as Metrics, band_index as band_index, evaluate as evaluate,
                                           metrics_json as metrics_json, wrap_deg as wrap_deg,
                                           write_associations as write_associations, write_metrics as write_metrics)
from seaeye_calib.evaluate.plots import PLOT_FILES as PLOT_FILES, write_plots as write_plots
from seaeye_calib.evaluate.readers import (Detections as Detections, read_detections as read_detections,
                                           read_matches as read_matches, read_truth as read_truth, tracked as tracked,
                                           truth_set as truth_set)
