"""Settings of a simulated dataset (``SimOptions``) and the weather drawn from them (``Weather``).

Every field left ``None`` is drawn from the dataset's seed, so a seed alone gives a varied but
reproducible scene; setting a field fixes it. Units are in the names; angles in degrees; times in
seconds from the start of the NMEA log (the log starts ``log_preroll_s`` before the first frame, so
that every vessel's static data and the 3-minute reports of anchored vessels are in it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

# meteorological visibility (km) of the --fog levels: "none" draws a clear day
FOG_VISIBILITY_KM = {"none": None, "haze": 35.0, "fog": 3.0, "dense": 0.6}
# visibility inside the fog bank of the frames listed by ``no_horizon_frames``
FOG_BANK_VISIBILITY_KM = 2.5


@dataclass(frozen=True)
class SimOptions:
    """What to simulate. See docs/simulate.md for the meaning and the defaults of each field."""

    frames: int = 100
    targets: int = 12
    seed: int = 0
    out_of_view: int | None = None  # AIS vessels outside the field of view; None: targets // 4
    no_ais_fraction: float = 0.15
    target_range_m: tuple[float, float] | None = None  # in-view targets' ranges (log-uniform); None: bands
    frame_interval_s: float | None = None  # None: the preset's (2 s)
    frame_jitter_s: float = 0.02
    start_utc: str = "2020-06-01T10:00:00Z"
    start_lat_deg: float = 59.80
    start_lon_deg: float = 24.30
    heading_deg: float | None = None
    speed_kn: float | None = None
    turn_deg: float | None = None  # own-ship course change during the frames (None: drawn, often 0)
    drift_deg: float | None = None  # course over ground − heading (current, leeway)
    roll_amplitude_deg: float | None = None  # sum of the roll sinusoids' amplitudes (≤ ~3°)
    pitch_amplitude_deg: float | None = None
    refraction_k: float | None = None  # None: the preset's (0.13)
    fog: str = "none"  # none | haze | fog | dense
    visibility_km: float | None = None  # overrides fog
    no_horizon_frames: int = 0  # frames inside a fog bank (no visible horizon), a block mid-run
    wind_mps: float | None = None
    sun_elevation_deg: float | None = None
    sun_relative_azimuth_deg: float | None = None  # sun azimuth from the own ship's mean heading
    cloud_cover: float | None = None
    sensor_noise: bool = True
    detectability: bool = False  # truth.json's per-target contrast_snr (d′; costs ~50 % more render time)
    image_format: str | None = None  # None: the preset's (jpg for thesis-sd, png for fullhd)
    log_preroll_s: float = 400.0
    log_postroll_s: float = 30.0
    ais_gps_rms_m: tuple[float, float] = (5.0, 10.0)  # per-vessel horizontal RMS GNSS error, drawn
    gps_tau_s: float = 60.0  # correlation time of GNSS errors
    ais_latency_s: tuple[float, float] = (0.2, 1.5)  # fix time → receiver time
    own_gps_sigma_m: float = 1.5  # per axis
    own_heading_sigma_deg: float = 0.05
    own_vdo: bool = True  # own ship's AIS (!AIVDO) in the log

    def __post_init__(self):
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.targets < 0:
            raise ValueError(f"targets must be >= 0, got {self.targets}")
        if self.fog not in FOG_VISIBILITY_KM:
            raise ValueError(f"fog must be one of {', '.join(FOG_VISIBILITY_KM)}, got {self.fog!r}")
        if not 0 <= self.no_horizon_frames <= self.frames:
            raise ValueError(f"no_horizon_frames must be in 0…{self.frames}, got {self.no_horizon_frames}")
        if self.visibility_km is not None and self.visibility_km <= 0:
            raise ValueError(f"visibility_km must be > 0, got {self.visibility_km}")
        if self.image_format not in (None, "jpg", "png"):
            raise ValueError(f"image_format must be 'jpg' or 'png', got {self.image_format!r}")
        if not 0.0 <= self.no_ais_fraction <= 1.0:
            raise ValueError(f"no_ais_fraction must be in [0, 1], got {self.no_ais_fraction}")
        if self.frame_interval_s is not None and not self.frame_interval_s > 0:
            raise ValueError(f"frame_interval_s must be > 0, got {self.frame_interval_s}")
        if self.target_range_m is not None:
            lo, hi = self.target_range_m
            if not 0 < lo < hi:
                raise ValueError(f"target_range_m must be (low, high) with 0 < low < high, got {self.target_range_m}")
        if self.out_of_view is not None and self.out_of_view < 0:
            raise ValueError(f"out_of_view must be >= 0, got {self.out_of_view}")

    @classmethod
    def from_kwargs(cls, **kw) -> "SimOptions":
        """Build from keyword arguments, with a clear error for unknown names."""
        known = {f.name for f in fields(cls)}
        bad = sorted(set(kw) - known)
        if bad:
            raise TypeError(f"unknown simulation option(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
        return cls(**kw)

    def with_(self, **kw) -> "SimOptions":
        return replace(self, **kw)


@dataclass(frozen=True)
class Weather:
    """Light and air of a dataset (constant over its few minutes)."""

    visibility_m: float
    sun_elevation_deg: float
    sun_azimuth_deg: float  # true azimuth
    cloud_cover: float  # 0 clear … 1 overcast
    wind_mps: float
    wind_from_deg: float
    overcast: float = field(default=0.0)  # grey-ness of the sky, from cloud cover

    @property
    def extinction_per_m(self) -> float:
        """Koschmieder: β = 3.912 / V (2% contrast threshold)."""
        return 3.912 / self.visibility_m


def draw_weather(opt: SimOptions, rng: np.random.Generator, mean_heading_deg: float) -> Weather:
    """Weather of a dataset: the options' values, the rest drawn from ``rng``."""
    vis_km = opt.visibility_km if opt.visibility_km is not None else FOG_VISIBILITY_KM[opt.fog]
    u = rng.uniform(size=6)  # always draw, so that fixing one field leaves the others unchanged
    if vis_km is None:
        vis_km = 60.0 + 90.0 * u[0]
    sun_el = opt.sun_elevation_deg if opt.sun_elevation_deg is not None else 12.0 + 33.0 * u[1]
    sun_rel = opt.sun_relative_azimuth_deg if opt.sun_relative_azimuth_deg is not None else -180.0 + 360.0 * u[2]
    cloud = opt.cloud_cover if opt.cloud_cover is not None else 0.6 * u[3]
    wind = opt.wind_mps if opt.wind_mps is not None else 3.0 + 7.0 * u[4]
    return Weather(visibility_m=1000.0 * vis_km, sun_elevation_deg=float(sun_el),
                   sun_azimuth_deg=float((mean_heading_deg + sun_rel) % 360.0), cloud_cover=float(cloud),
                   wind_mps=float(wind), wind_from_deg=float(360.0 * u[5]),
                   overcast=float(max(0.0, (cloud - 0.5) * 2.0)) if vis_km > 5 else 1.0)


def transmittance(range_m, visibility_m: float):
    """Fraction of an object's contrast left after ``range_m`` of air (Koschmieder)."""
    return np.exp(-3.912 * np.asarray(range_m, float) / visibility_m)


def parse_utc(s: str) -> float:
    """UNIX time of an ISO 8601 UTC string (``Z`` or ``+00:00``)."""
    from datetime import datetime, timezone
    d = datetime.fromisoformat(s.replace("Z", "+00:00"))
    if d.tzinfo is None:
        d = d.replace(tzinfo=timezone.utc)
    return d.timestamp()


def iso_utc(t_unix: float) -> str:
    """ISO 8601 UTC with milliseconds, e.g. 2020-06-01T10:00:00.040Z (rounded to the millisecond)."""
    from datetime import datetime, timezone
    ms = int(round(t_unix * 1000.0))
    d = datetime.fromtimestamp(ms // 1000, tz=timezone.utc)
    return d.strftime("%Y-%m-%dT%H:%M:%S") + f".{ms % 1000:03d}Z"


def round_ms(t: float) -> float:
    return math.floor(t * 1000.0 + 0.5) / 1000.0
