"""A simulated commissioning run, in memory: camera, timing, own ship, weather and vessels.

``build_scenario(preset, options)`` draws everything from the seed — one independent random stream
per subsystem, so that e.g. changing the number of frames does not change the camera, the weather or
the fleet — and ``Scenario.frame(i)`` / ``Scenario.views(frame)`` give the state of frame i. Nothing
here touches files (``dataset`` writes them).

Times are seconds from the start of the NMEA log (UNIX time ``t0_unix``); frames are rounded to the
millisecond as written in frames.csv, and everything about a frame is computed at that rounded time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from seaeye_calib.camera_file import camera_from_dict, camera_to_dict
from seaeye_calib.geometry import Camera, R_level_cam
from seaeye_calib.sim import npgeom
from seaeye_calib.sim.fleet import Placed, place_fleet
from seaeye_calib.sim.motion import KN, Sinusoids, Track, integrate_track, random_motion, smooth_turn
from seaeye_calib.sim.options import (FOG_BANK_VISIBILITY_KM, SimOptions, Weather, draw_weather, iso_utc,
                                      parse_utc)
from seaeye_calib.sim.presets import Preset, nominal_fov_deg, true_camera
from seaeye_calib.sim.scene import VesselView, project_faces, vessel_view

# random streams (numpy SeedSequence entropy [seed, stream])
S_CAMERA, S_ROUTE, S_ATTITUDE, S_WEATHER, S_FLEET, S_RENDER, S_AIS, S_OWN_NAV, S_INIT, S_TIMING = range(1, 11)
S_FRAME_NOISE = 1000


def rng_for(seed: int, stream: int, *extra: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(stream), *map(int, extra)])


@dataclass(frozen=True)
class OwnShip:
    """The camera ship's identity for its own AIS (!AIVDO). GNSS antenna = camera position."""

    mmsi: int
    name: str
    callsign: str
    length_m: int = 180
    beam_m: int = 28
    to_bow: int = 40
    to_port: int = 14


@dataclass
class FrameState:
    index: int
    t: float  # seconds from the log start
    t_unix: float
    time_utc: str
    lat: float
    lon: float
    heading_deg: float
    cog_deg: float
    sog_mps: float
    pitch_deg: float  # ship attitude offsets of this frame (truth.json)
    roll_deg: float
    R: np.ndarray  # R_level_cam of this frame
    visibility_m: float
    fog_bank: bool
    E_m: float  # own-ship position east/north of the log-start position (texture frame)
    N_m: float


@dataclass
class Scenario:
    preset: Preset
    options: SimOptions
    camera: Camera
    intrinsics: np.ndarray
    height_m: float
    r_eff_m: float
    dip_rad: float
    horizon_m: float
    t0_unix: float
    t_end: float
    frame_t: np.ndarray
    own: Track
    own_ship: OwnShip
    pitch: Sinusoids
    roll: Sinusoids
    weather: Weather
    fleet: list[Placed]
    fog_frames: frozenset
    R_frames: np.ndarray
    clip_r: float = 2.0
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.frame_t)

    def frame(self, i: int) -> FrameState:
        t = float(self.frame_t[i])
        lat, lon, hdg, cog, sog = (float(x) for x in self.own.at(t))
        lat0, lon0 = float(self.own.lat[0]), float(self.own.lon[0])
        N = np.radians(lat - lat0) * 6_371_000.0
        E = np.radians(lon - lon0) * 6_371_000.0 * np.cos(np.radians(lat0))
        fog = i in self.fog_frames
        vis = min(self.weather.visibility_m, 1000.0 * FOG_BANK_VISIBILITY_KM) if fog else self.weather.visibility_m
        return FrameState(index=i, t=t, t_unix=self.t0_unix + t, time_utc=iso_utc(self.t0_unix + t), lat=lat,
                          lon=lon, heading_deg=hdg, cog_deg=cog, sog_mps=sog,
                          pitch_deg=float(self.pitch(t)), roll_deg=float(self.roll(t)), R=self.R_frames[i],
                          visibility_m=vis, fog_bank=fog, E_m=float(E), N_m=float(N))

    def views(self, fr: FrameState, *, faces: bool = True) -> list[VesselView]:
        """Every vessel's truth geometry in frame ``fr`` (and its projected faces)."""
        out = []
        for p in self.fleet:
            v = vessel_view(p, fr.t, fr.lat, fr.lon, fr.heading_deg, self.horizon_m, fr.visibility_m)
            if faces:
                project_faces(v, fr.R, self.intrinsics, self.height_m, self.r_eff_m, self.clip_r)
            out.append(v)
        return out


def build_scenario(preset: Preset, opt: SimOptions) -> Scenario:
    """Draw a whole run from ``opt.seed`` (see the module docstring)."""
    seed = opt.seed
    cam = true_camera(preset, rng_for(seed, S_CAMERA), refraction_k=opt.refraction_k)
    # the camera exactly as truth.json will state it (degrees in the file), so that file and frames agree
    cam = camera_from_dict(camera_to_dict(cam), source="simulated camera").camera
    intr = np.asarray(cam.intrinsics, float)
    h = float(cam.height_m)
    r_eff = float(cam.r_eff_m)
    s_h = npgeom.horizon_distance_m(h, r_eff)

    # timing: the log starts at start_utc; frames after the pre-roll, not aligned with anything
    rt = rng_for(seed, S_TIMING)
    t0_unix = parse_utc(opt.start_utc)
    dt_frame = opt.frame_interval_s if opt.frame_interval_s is not None else preset.frame_interval_s
    first = opt.log_preroll_s + rt.uniform(0.0, 1.0)
    # (clipped to a quarter of the interval too: frames stay in time order at video rates)
    lim = min(3 * opt.frame_jitter_s, 0.25 * dt_frame)
    jit = np.clip(rt.normal(0.0, opt.frame_jitter_s, size=opt.frames), -lim, lim)
    t_frames = first + dt_frame * np.arange(opt.frames) + (jit if opt.frames > 1 else 0.0)
    t_frames = np.round((t0_unix + t_frames) * 1000.0) / 1000.0 - t0_unix
    t_end = float(t_frames[-1] + opt.log_postroll_s)

    # own ship route and heading
    rr = rng_for(seed, S_ROUTE)
    u = rr.uniform(size=10)
    h0 = opt.heading_deg if opt.heading_deg is not None else 360.0 * u[0]
    spd = (opt.speed_kn if opt.speed_kn is not None else 15.0 + 5.0 * u[1]) * KN
    turn = opt.turn_deg if opt.turn_deg is not None else (0.0 if u[2] < 0.6 else (10.0 + 20.0 * u[3]) * (1 if u[4] < 0.5 else -1))
    t_turn = float(t_frames[0] + (t_frames[-1] - t_frames[0]) * 0.5 * u[5])
    dur = abs(turn) / (10.0 + 10.0 * u[6]) * 60.0
    drift = opt.drift_deg if opt.drift_deg is not None else -2.0 + 4.0 * u[7]
    yaw_a, yaw_p, yaw_f = 0.1 + 0.3 * u[8], 8.0 + 8.0 * u[9], 2 * np.pi * rr.uniform()
    cog_fn = lambda t: h0 + drift + smooth_turn(t, t_turn, dur, turn)
    hdg_fn = lambda t: h0 + smooth_turn(t, t_turn, dur, turn) + yaw_a * np.sin(2 * np.pi * np.asarray(t) / yaw_p + yaw_f)
    sog_fn = lambda t: np.full_like(np.asarray(t, float), spd)
    own = integrate_track(0.0, t_end, 0.5, 0.0, opt.start_lat_deg, opt.start_lon_deg, cog_fn, sog_fn, hdg_fn)
    own_ship = OwnShip(mmsi=230_000_000 + int(rr.integers(100000, 999999)), name="SEAEYE TRIAL",
                       callsign="OJ" + str(int(rr.integers(1000, 9999))))

    # attitude (ship pitch and roll offsets about the ship's axes)
    ra = rng_for(seed, S_ATTITUDE)
    roll_amp = opt.roll_amplitude_deg if opt.roll_amplitude_deg is not None else ra.uniform(0.8, 3.0)
    pitch_amp = opt.pitch_amplitude_deg if opt.pitch_amplitude_deg is not None else ra.uniform(0.3, 1.0)
    roll = random_motion(ra, 0.0, t_end, roll_amp, (6.0, 15.0), n=3)
    pitch = random_motion(ra, 0.0, t_end, pitch_amp, (4.0, 9.0), n=2)
    pr = np.radians(pitch(t_frames))
    rl = np.radians(roll(t_frames))
    R_frames = np.asarray(jax.jit(R_level_cam)(cam, jnp.asarray(pr), jnp.asarray(rl)), float).reshape(len(t_frames), 3, 3)

    weather = draw_weather(opt, rng_for(seed, S_WEATHER), h0)
    hfov, _ = nominal_fov_deg(preset)
    n_out = opt.out_of_view if opt.out_of_view is not None else opt.targets // 4
    fleet = place_fleet(rng_for(seed, S_FLEET), own=own, t_frames=(float(t_frames[0]), float(t_frames[-1])),
                        t_log=(0.0, t_end), targets=opt.targets, out_of_view=n_out,
                        no_ais_fraction=opt.no_ais_fraction, horizon_m=s_h, fov_half_deg=hfov / 2,
                        cam_yaw_deg=float(np.degrees(cam.yaw_rad)), gps_rms_m=opt.ais_gps_rms_m,
                        target_range_m=opt.target_range_m)
    k = opt.no_horizon_frames
    start = (opt.frames - k) // 2
    fog_frames = frozenset(range(start, start + k))
    return Scenario(preset=preset, options=opt, camera=cam, intrinsics=intr, height_m=h, r_eff_m=r_eff,
                    dip_rad=npgeom.dip_rad(h, r_eff), horizon_m=s_h, t0_unix=t0_unix, t_end=t_end,
                    frame_t=t_frames, own=own, own_ship=own_ship, pitch=pitch, roll=roll, weather=weather,
                    fleet=fleet, fog_frames=fog_frames, R_frames=R_frames,
                    meta=dict(own_speed_kn=spd / KN, own_turn_deg=turn, own_drift_deg=drift,
                              own_heading0_deg=h0 % 360.0, yaw_amplitude_deg=yaw_a, yaw_period_s=yaw_p,
                              roll_amplitude_deg=float(roll_amp), pitch_amplitude_deg=float(pitch_amp),
                              frame_interval_s=dt_frame))
