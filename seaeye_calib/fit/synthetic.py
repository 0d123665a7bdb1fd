"""Observations of a synthetic commissioning scene with known truth (no images): the fit's test bed.

Horizon points are the exact dip curve of each frame (geometry.horizon_v_at_u) plus pixel noise;
AIS points are the exact projection of sea points plus detection noise, with the AIS range and
bearing perturbed by their stated σ. Optionally a fraction of AIS points is replaced by a wrong
vessel (another range and bearing), as a mismatch in the field would.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from seaeye_calib.fit.observations import Observations
from seaeye_calib.geometry import Camera, horizon_distance_m, horizon_v_at_u, in_image, range_bearing_to_pixel


@dataclass
class Scene:
    truth: Camera
    init: Camera
    attitude_rad: np.ndarray   # (F, 2) true ship pitch, roll
    obs: Observations
    wrong: np.ndarray          # (M,) True for AIS points replaced by a wrong vessel


def thesis_truth() -> Camera:
    return Camera.make("LENSMODEL_OPENCV5", [404.93, 404.93, 354.2, 290.8, -0.2, 0.03, 0.0, 0.0, 0.0], (704, 576),
                       height_m=30.0, pitch_deg=-15.0, roll_deg=0.3, yaw_deg=1.0)


def perturbed_init(truth: Camera, rng) -> Camera:
    """What an engineer knows: datasheet FOV ±3%, centred principal point, no distortion, height ±2 m,
    pitch ±1°, roll and yaw 0."""
    w, h = truth.imagersize
    f = float(truth.intrinsics[0]) * (1 + rng.uniform(-0.03, 0.03))
    intr = np.zeros(truth.intrinsics.shape[0])
    intr[:4] = f, f * float(truth.intrinsics[1] / truth.intrinsics[0]), (w - 1) / 2, (h - 1) / 2
    return Camera.make(truth.lensmodel, intr, truth.imagersize,
                       height_m=float(truth.height_m) + rng.uniform(-2, 2),
                       pitch_deg=np.degrees(float(truth.pitch_rad)) + rng.uniform(-1, 1), roll_deg=0.0, yaw_deg=0.0,
                       refraction_k=float(truth.refraction_k))


def make_scene(truth: Camera | None = None, *, frames: int = 40, ais_points: int = 200, seed: int = 0,
               horizon_sigma_px: float = 0.2, detection_sigma_px: float = 0.3, range_sigma_m: float = 8.0,
               wrong_fraction: float = 0.0, horizon_columns: int = 24, roll_amplitude_deg: float = 2.5,
               with_horizon: bool = True) -> Scene:
    rng = np.random.default_rng(seed)
    truth = truth or thesis_truth()
    w, h = truth.imagersize
    t = np.arange(frames) * 2.0
    att = np.c_[np.radians(0.6) * np.sin(2 * np.pi * t / 9.0 + rng.uniform(0, 6)),
                np.radians(roll_amplitude_deg) * np.sin(2 * np.pi * t / 12.0 + rng.uniform(0, 6))]
    att -= att.mean(axis=0)

    hf, hq = [], []
    if with_horizon:
        for i in range(frames):
            u = np.linspace(3.0, w - 4.0, horizon_columns)
            v = np.asarray(horizon_v_at_u(truth, jnp.asarray(u), att[i, 0], att[i, 1]))
            ok = np.isfinite(v) & (v > 1) & (v < h - 2)
            hf += [i] * int(ok.sum())
            hq.append(np.c_[u[ok], v[ok] + rng.normal(0, horizon_sigma_px, ok.sum())])
    s_h = float(horizon_distance_m(truth))
    af, aq, asr, ab, sig = [], [], [], [], []
    while len(af) < ais_points:
        i = int(rng.integers(frames))
        s = float(np.exp(rng.uniform(np.log(250.0), np.log(0.6 * s_h))))
        b = float(rng.uniform(-0.7, 0.7))
        q = np.asarray(range_bearing_to_pixel(truth, s, b, att[i, 0], att[i, 1]))
        if not np.all(np.isfinite(q)) or not bool(in_image(truth, jnp.asarray(q), -5.0)):
            continue
        af.append(i)
        aq.append(q + rng.normal(0, detection_sigma_px, 2))
        asr.append(s + rng.normal(0, range_sigma_m))
        ab.append(b + rng.normal(0, range_sigma_m / s))
        sig.append(range_sigma_m)
    asr, ab = np.array(asr), np.array(ab)
    wrong = rng.random(ais_points) < wrong_fraction
    # a wrong vessel: another ship's AIS range and bearing, attached to this detection
    asr[wrong] = np.exp(rng.uniform(np.log(250.0), np.log(0.6 * s_h), wrong.sum()))
    ab[wrong] = ab[wrong] + rng.choice([-1, 1], wrong.sum()) * rng.uniform(0.05, 0.3, wrong.sum())
    obs = Observations(frames=[f"frame{i:04d}.png" for i in range(frames)],
                       h_frame=np.array(hf, int), h_q=np.concatenate(hq) if hq else np.zeros((0, 2)),
                       h_sigma_px=np.full(len(hf), horizon_sigma_px),
                       a_frame=np.array(af, int), a_q=np.array(aq), a_range_m=asr, a_bearing_rad=ab,
                       a_range_sigma_m=np.array(sig), a_bearing_sigma_rad=np.array(sig) / asr,
                       a_mmsi=200_000_000 + np.arange(ais_points))
    return Scene(truth=truth, init=perturbed_init(truth, rng), attitude_rad=att, obs=obs, wrong=wrong)
