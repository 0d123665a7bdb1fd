"""The commissioning fit: observations, the least-squares problem, solve, covariance, diagnostics."""

from seaeye_calib.fit.observations import Observations as Observations
from seaeye_calib.fit.observations import observations_from_files as observations_from_files
from seaeye_calib.fit.problem import Settings as Settings
from seaeye_calib.fit.solve import FitResult as FitResult
from seaeye_calib.fit.solve import fit_camera as fit_camera
