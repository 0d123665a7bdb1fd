"""What a fit says about itself, as the ``covariance`` and ``fit`` blocks of camera.json."""

from __future__ import annotations

import math

import numpy as np

from seaeye_calib.fit.observations import Observations
from seaeye_calib.fit.solve import FitResult
from seaeye_calib.geometry.camera import Camera
from seaeye_calib.geometry.parameters import UNITS, get_params


def fit_block(result: FitResult, init: Camera, obs: Observations, *, priors: dict) -> dict:
    """The ``fit`` object of camera.json: parameters with σ and change from INIT, residuals by kind,
    rejected AIS points and why, per-frame attitude, conditioning, the solver's stages."""
    names = list(result.names)
    p = np.asarray(get_params(result.camera, names))
    p0 = np.asarray(get_params(init, names))
    sig = np.sqrt(np.diag(result.covariance))
    params = [{"name": n, "unit": UNITS[n], "value": float(p[i]), "sigma": float(sig[i]),
               "init": float(p0[i]), "change": float(p[i] - p0[i]),
               **({"prior": list(priors[n])} if n in priors else {})} for i, n in enumerate(names)]
    corr = result.correlations()
    strong = [{"a": names[i], "b": names[j], "correlation": float(corr[i, j])}
              for i in range(len(names)) for j in range(i + 1, len(names)) if abs(corr[i, j]) > 0.9]
    rejected = []
    for k in np.nonzero(result.ais_outlier)[0]:
        r = result.ais_residual_px[k]
        rejected.append({"frame": obs.frames[int(obs.a_frame[k])], "mmsi": int(obs.a_mmsi[k]),
                         "u": float(obs.a_q[k, 0]), "v": float(obs.a_q[k, 1]),
                         "range_m": float(obs.a_range_m[k]),
                         "residual_px": [float(x) if math.isfinite(x) else None for x in r],
                         "reason": ("does not project (beyond the horizon or outside the lens)"
                                    if not np.all(np.isfinite(r)) else
                                    f"residual {float(np.hypot(*r)):.1f} px, beyond {3:g}× the robust scale "
                                    "(a wrong vessel, or a bad AIS position)")})
    attitude = [{"frame": f, "ship_pitch_deg": math.degrees(float(result.attitude_rad[i, 0])),
                 "ship_roll_deg": math.degrees(float(result.attitude_rad[i, 1])),
                 "ship_pitch_sigma_deg": math.degrees(float(result.attitude_sigma_rad[i, 0])),
                 "ship_roll_sigma_deg": math.degrees(float(result.attitude_sigma_rad[i, 1]))}
                for i, f in enumerate(obs.frames)]
    return {"parameters": params, "residuals": result.stats, "strong_correlations": strong,
            "ais_rejected": rejected, "frames": attitude, "condition_number": result.condition_number,
            "stages": result.steps}


def covariance_block(result: FitResult) -> dict:
    return {"parameters": list(result.names), "matrix": np.asarray(result.covariance, float).tolist()}
