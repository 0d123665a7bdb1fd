"""Vision: horizon detection, vessel detectors and waterline refinement, with OpenCV.

Public names are re-exported here. Horizon: ``horizon*.py`` (docs/horizon.md). The detector
interface: ``detection.py``; detectors: ``detector_classical.py`` (docs/detector.md) and
``detector_onnx.py`` (docs/detector_onnx.md); waterline: ``waterline.py``. The detectors are
imported from their modules (the ONNX one loads OpenCV DNN).
"""

from seaeye_calib.vision.horizon import (
    HorizonResult as HorizonResult,
    HorizonSettings as HorizonSettings,
    detect_horizon as detect_horizon,
    to_grey as to_grey,
)
from seaeye_calib.vision.horizon_curve import PolyCurve as PolyCurve
from seaeye_calib.vision.detection import Detection as Detection, Detector as Detector, FrameScene as FrameScene
