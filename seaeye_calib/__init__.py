"""seaeye_calib — camera calibration and geometry toolkit for ships."""

from seaeye_calib import jaxconfig as _jaxconfig  # noqa: F401  (float64, compilation cache)

__version__ = "0.1.0"
