"""Range uncertainty of an AIS-derived target point: ``range_sigma_m`` of matches.csv.

A model, stated so that the fit's weights can be argued about (all terms 1σ, metres, independent):

    σ² = σ_gps,target² + σ_gps,own² + (v·σ_t)² + σ_motion² + σ_hull²

* σ_gps,target — ``gps_accurate_m`` (4 m) when the report's position-accuracy flag says < 10 m (DGPS),
  else ``gps_default_m`` (10 m); CSV rows (no flag) use the default;
* σ_gps,own — ``gps_own_m`` (3 m), or 2.5 m × HDOP when the GGA gives one (the larger);
* v·σ_t — the target's speed times the fix-time uncertainty ``timing_s`` (0.3 s: the AIS second is
  a whole second; receive-time rounding);
* σ_motion — what happened since the nearest report: ``interp_rate`` (5%) of the distance run since
  it when interpolated (turns and speed changes), ``extrap_rate`` (15%) when extrapolated, and
  ``held_rate_m_s`` (0.05 m/s, capped at ``held_cap_m``) for a held (anchored, moored) position;
* σ_hull — where on the hull the detected waterline pixel is: the hull's depth along the line of
  sight / √12 (uniform) × ``hull_fraction`` (0.5: the reference point is modelled, the detector
  still picks some waterline point), or ``unknown_length_m`` (100 m) / √12 when the dimensions or
  the heading are unknown and no shift was made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

KN = 1852.0 / 3600.0


@dataclass(frozen=True)
class SigmaModel:
    gps_accurate_m: float = 4.0
    gps_default_m: float = 10.0
    gps_own_m: float = 3.0
    timing_s: float = 0.3
    interp_rate: float = 0.05
    extrap_rate: float = 0.15
    held_rate_m_s: float = 0.05
    held_cap_m: float = 50.0
    hull_fraction: float = 0.5
    unknown_length_m: float = 100.0


def range_sigma_m(model: SigmaModel, *, mode: str, age_s: float, sog_kn: float, accurate: bool,
                  own_hdop: float, shifted: bool, extent_m: float) -> float:
    """1σ range uncertainty (m) of one target point (see the module docstring)."""
    v = sog_kn * KN if math.isfinite(sog_kn) else 0.0
    g_t = model.gps_accurate_m if accurate else model.gps_default_m
    g_o = max(model.gps_own_m, 2.5 * own_hdop) if math.isfinite(own_hdop) else model.gps_own_m
    if mode == "interpolated":
        motion = model.interp_rate * v * age_s
    elif mode == "extrapolated":
        motion = model.extrap_rate * v * age_s
    elif mode == "held":
        motion = min(model.held_rate_m_s * age_s, model.held_cap_m)
    else:
        motion = 0.0
    if shifted and math.isfinite(extent_m):
        hull = model.hull_fraction * extent_m / math.sqrt(12.0)
    elif math.isfinite(extent_m):
        hull = extent_m / math.sqrt(12.0)
    else:
        hull = model.unknown_length_m / math.sqrt(12.0)
    return math.sqrt(g_t ** 2 + g_o ** 2 + (v * model.timing_s) ** 2 + motion ** 2 + hull ** 2)


#: σ of the own heading by its source (degrees): gyro (HDT/THS/AIS), course over ground, given.
HEADING_SIGMA_DEG = {"heading": 0.2, "cog": 3.0, "fixed": 0.1}


def bearing_sigma_deg(model: SigmaModel, *, range_m: float, mode: str, age_s: float, sog_kn: float,
                      accurate: bool, own_hdop: float, heading_source: str, beam_m: float) -> float:
    """1σ relative-bearing uncertainty (degrees): the target's position σ across the line of sight
    (GPS of both ships, motion, a quarter beam for where the box centre falls) over the range, and
    the own heading's σ by source (``HEADING_SIGMA_DEG``)."""
    v = sog_kn * KN if math.isfinite(sog_kn) else 0.0
    g_t = model.gps_accurate_m if accurate else model.gps_default_m
    g_o = max(model.gps_own_m, 2.5 * own_hdop) if math.isfinite(own_hdop) else model.gps_own_m
    rate = {"interpolated": model.interp_rate, "extrapolated": model.extrap_rate}.get(mode, 0.0)
    motion = rate * v * age_s + v * model.timing_s
    side = 0.25 * (beam_m if math.isfinite(beam_m) else 0.15 * model.unknown_length_m)
    lateral = math.sqrt(g_t ** 2 + g_o ** 2 + motion ** 2 + side ** 2)
    hdg = HEADING_SIGMA_DEG.get(heading_source, 3.0)
    return math.hypot(math.degrees(lateral / max(range_m, 1.0)), hdg)
