"""Ship tracks on the WGS84 ellipsoid and the own ship's sea-state motion.

A ``Track`` is a ship's reference point (own ship: the camera; other vessels: the hull centre at the
waterline) sampled every ``dt`` seconds by chaining GeographicLib geodesic steps along the course
over ground, and linearly interpolated between samples (with dt = 0.5 s and speeds below 30 kn the
interpolation error is below a millimetre, even in a turn). Times are seconds from the start of the
log. The ship's heading (where its bow points) may differ from its course over ground by a drift
angle, and the own ship's heading carries a small yaw oscillation.

The own ship's attitude (``Attitude``) is a sum of sinusoids per axis — roll periods 6–15 s,
pitch periods 4–9 s, as ship responses to a sea state — plus a little Ornstein–Uhlenbeck noise, so
every frame has its own pitch and roll (DESIGN §2: ships roll and pitch every second).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geographiclib.geodesic import Geodesic

KN = 1852.0 / 3600.0  # m/s per knot
_GEOD = Geodesic.WGS84


@dataclass
class Track:
    """A ship's reference point sampled on a uniform time grid (``t0 + k·dt``)."""

    t0: float
    dt: float
    lat: np.ndarray
    lon: np.ndarray
    heading_deg: np.ndarray  # unwrapped
    cog_deg: np.ndarray  # unwrapped
    sog_mps: np.ndarray

    def _interp(self, a, t):
        x = (np.asarray(t, float) - self.t0) / self.dt
        if np.any(x < -1e-9) or np.any(x > len(a) - 1 + 1e-9):
            raise ValueError(f"time {t} is outside the track ({self.t0} … {self.t0 + (len(a) - 1) * self.dt} s)")
        i = np.clip(np.floor(x).astype(int), 0, len(a) - 2)
        f = x - i
        return a[i] * (1.0 - f) + a[i + 1] * f

    def at(self, t):
        """(lat, lon, heading_deg, cog_deg, sog_mps) at time(s) t; angles in [0, 360)."""
        return (self._interp(self.lat, t), self._interp(self.lon, t), self._interp(self.heading_deg, t) % 360.0,
                self._interp(self.cog_deg, t) % 360.0, self._interp(self.sog_mps, t))


def integrate_track(t0: float, t1: float, dt: float, t_ref: float, lat_ref: float, lon_ref: float,
                    cog_deg_fn, sog_mps_fn, heading_deg_fn) -> Track:
    """Sample a track on [t0, t1] that passes through (lat_ref, lon_ref) at ``t_ref``.

    ``cog_deg_fn``, ``sog_mps_fn`` and ``heading_deg_fn`` map an array of times to the course over
    ground, speed and heading. Positions are chained geodesic steps along the course at the middle
    of each step, forwards and backwards from the sample nearest ``t_ref`` (which is placed exactly).
    """
    n = int(np.ceil((t1 - t0) / dt)) + 1
    t = t0 + dt * np.arange(n)
    k_ref = int(np.clip(round((t_ref - t0) / dt), 0, n - 1))
    lat, lon = np.empty(n), np.empty(n)
    # move the reference to the grid sample k_ref first
    tm = 0.5 * (t_ref + t[k_ref])
    d = float(sog_mps_fn(np.array([tm]))[0]) * (t[k_ref] - t_ref)
    g = _GEOD.Direct(lat_ref, lon_ref, float(cog_deg_fn(np.array([tm]))[0]), d)
    lat[k_ref], lon[k_ref] = g["lat2"], g["lon2"]
    mids = t[:-1] + 0.5 * dt
    cog_mid, sog_mid = cog_deg_fn(mids), sog_mps_fn(mids)
    for k in range(k_ref + 1, n):
        g = _GEOD.Direct(lat[k - 1], lon[k - 1], float(cog_mid[k - 1]), float(sog_mid[k - 1]) * dt)
        lat[k], lon[k] = g["lat2"], g["lon2"]
    for k in range(k_ref - 1, -1, -1):
        g = _GEOD.Direct(lat[k + 1], lon[k + 1], float(cog_mid[k]) + 180.0, float(sog_mid[k]) * dt)
        lat[k], lon[k] = g["lat2"], g["lon2"]
    return Track(t0=t0, dt=dt, lat=lat, lon=lon, heading_deg=np.unwrap(heading_deg_fn(t), period=360.0),
                 cog_deg=np.unwrap(cog_deg_fn(t), period=360.0), sog_mps=sog_mps_fn(t))


def smooth_turn(t, t_start, duration, angle_deg):
    """Course change of ``angle_deg`` spread smoothly (smoothstep) over [t_start, t_start + duration]."""
    if duration <= 0 or angle_deg == 0:
        return np.zeros_like(np.asarray(t, float))
    x = np.clip((np.asarray(t, float) - t_start) / duration, 0.0, 1.0)
    return angle_deg * x * x * (3.0 - 2.0 * x)


@dataclass
class Sinusoids:
    """Σ a_i sin(2π t / T_i + φ_i) plus an OU process sampled on a grid (degrees)."""

    amplitude: np.ndarray
    period_s: np.ndarray
    phase: np.ndarray
    noise_t0: float
    noise_dt: float
    noise: np.ndarray

    def __call__(self, t):
        t = np.asarray(t, float)
        s = np.zeros_like(t)
        for a, p, f in zip(self.amplitude, self.period_s, self.phase):
            s = s + a * np.sin(2.0 * np.pi * t / p + f)
        x = np.clip((t - self.noise_t0) / self.noise_dt, 0, len(self.noise) - 1)
        return s + np.interp(x, np.arange(len(self.noise)), self.noise)


def random_motion(rng: np.random.Generator, t0: float, t1: float, total_amplitude_deg: float,
                  periods_s: tuple[float, float], n: int = 3, noise_sigma_deg: float = 0.04,
                  noise_tau_s: float = 2.0, dt: float = 0.25) -> Sinusoids:
    """A sum of ``n`` sinusoids whose amplitudes add up to ``total_amplitude_deg``, plus OU noise."""
    w = rng.uniform(0.3, 1.0, size=n)
    amp = total_amplitude_deg * w / w.sum()
    per = rng.uniform(*periods_s, size=n)
    ph = rng.uniform(0.0, 2.0 * np.pi, size=n)
    m = int(np.ceil((t1 - t0) / dt)) + 2
    a = np.exp(-dt / noise_tau_s)
    e = rng.normal(0.0, noise_sigma_deg * np.sqrt(1.0 - a * a), size=m)
    x = np.empty(m)
    x[0] = rng.normal(0.0, noise_sigma_deg)
    for k in range(1, m):
        x[k] = a * x[k - 1] + e[k]
    return Sinusoids(amp, per, ph, t0, dt, x)


def gauss_markov_2d(rng: np.random.Generator, times: np.ndarray, sigma_m: float, tau_s: float) -> np.ndarray:
    """(east, north) errors (m) at increasing ``times`` of a first-order Gauss–Markov process.

    Stationary: each axis has standard deviation ``sigma_m`` and correlation exp(−Δt/τ). This is how
    GNSS position errors behave over minutes (not white noise).
    """
    times = np.asarray(times, float)
    out = np.empty((len(times), 2))
    if len(times) == 0:
        return out
    out[0] = rng.normal(0.0, sigma_m, size=2)
    for k in range(1, len(times)):
        a = np.exp(-(times[k] - times[k - 1]) / tau_s)
        out[k] = a * out[k - 1] + rng.normal(0.0, sigma_m * np.sqrt(max(1.0 - a * a, 0.0)), size=2)
    return out


def offset_position(lat, lon, east_m, north_m):
    """Position moved by (east, north) metres (geodesic Direct)."""
    d = float(np.hypot(east_m, north_m))
    if d == 0.0:
        return float(lat), float(lon)
    g = _GEOD.Direct(float(lat), float(lon), float(np.degrees(np.arctan2(east_m, north_m))), d)
    return g["lat2"], g["lon2"]


def body_offset_position(lat, lon, heading_deg, fwd_m, stbd_m):
    """Position of a point ``fwd_m`` ahead and ``stbd_m`` to starboard of (lat, lon) on a ship."""
    h = np.radians(heading_deg)
    east = fwd_m * np.sin(h) + stbd_m * np.cos(h)
    north = fwd_m * np.cos(h) - stbd_m * np.sin(h)
    return offset_position(lat, lon, east, north)
