"""seaeye_calib — camera calibration and geometry toolkit for ships."""

import os as _os

# OpenBLAS's own threads fight XLA's on small machines: a 6000×71 least-squares solve took 0.8 s
# with OpenBLAS threading and 10 ms with one thread on this 2-core machine (bearing-model fit,
# covariance SVD). Our matrices are small; XLA parallelises the big work. Takes effect when
# seaeye_calib is imported before numpy (the CLI); set OPENBLAS_NUM_THREADS yourself to override.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from seaeye_calib import jaxconfig as _jaxconfig  # noqa: E402,F401  (float64, compilation cache)

__version__ = "0.1.0"
