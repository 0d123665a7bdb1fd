"""Vision: horizon detection (and, later, detectors and waterline refinement), with OpenCV.

Public names are re-exported here; the implementation lives in the ``horizon*.py`` modules
(docs/horizon.md describes the method and its measured accuracy).
"""

from seaeye_calib.vision.horizon import (
    HorizonResult as HorizonResult,
    HorizonSettings as HorizonSettings,
    detect_horizon as detect_horizon,
    to_grey as to_grey,
)
from seaeye_calib.vision.horizon_curve import PolyCurve as PolyCurve
