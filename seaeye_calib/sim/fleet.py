"""Place the vessels of a scene around the own ship and give each its track.

Targets (``SimOptions.targets``) are placed in the camera's field of view at the middle of the run,
at ranges stratified over the evaluation bands (0–1, 1–2, 2–3, 3–5, 5–10, 10 km – horizon) and a
few beyond the horizon (hull-down: large ships whose upper works still show). Small craft go near,
large ships far, as they would be seen. A share of them (``no_ais_fraction``, mostly small craft)
carry no AIS. A few more AIS vessels (``out_of_view``) are placed outside the field of view, as in
every real log. About one vessel in eight lies at anchor; a few under way alter course during the
run. Placements that would bring two hulls, or a hull and the own ship, too close during the frames
are drawn again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geographiclib.geodesic import Geodesic

from seaeye_calib.errors import RefusedError
from seaeye_calib.sim.motion import KN, Track, integrate_track, smooth_turn
from seaeye_calib.sim.vessels import KINDS, SMALL_KINDS, Vessel, make_vessel

_GEOD = Geodesic.WGS84

# (low, high) as fractions of … : metres for the bands, horizon distance for the last two
_BANDS = [((300.0, 1000.0), 0.17, "near"), ((1000.0, 2000.0), 0.15, "mid"), ((2000.0, 3000.0), 0.14, "mid"),
          ((3000.0, 5000.0), 0.15, "mid"), ((5000.0, 10000.0), 0.17, "far"), ((10000.0, None), 0.12, "far"),
          ((None, None), 0.10, "hulldown")]
_KIND_WEIGHTS = {
    "near": {"pleasure": 3, "fishing": 3, "tug": 2, "coaster": 2, "cargo": 1, "ferry": 1},
    "mid": {"pleasure": 1, "fishing": 2, "tug": 1, "coaster": 3, "cargo": 3, "tanker": 2, "container": 2, "ferry": 2},
    "far": {"coaster": 1, "cargo": 3, "tanker": 3, "container": 3, "ferry": 2},
    "hulldown": {"tanker": 1, "container": 2, "ferry": 1},
    "out": {"pleasure": 1, "fishing": 2, "coaster": 2, "cargo": 3, "tanker": 2, "container": 2, "ferry": 2},
}


@dataclass
class Placed:
    """A vessel with its motion: track of the hull centre (heading = where the bow points)."""

    vessel: Vessel
    track: Track
    anchored: bool
    in_view: bool
    sog_kn: float
    turn_deg: float
    band: str


def _pick(rng, weights: dict) -> str:
    names = sorted(weights)
    p = np.array([weights[n] for n in names], float)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def _band_ranges(n: int, rng, horizon_m: float) -> list[tuple[float, str]]:
    """n (range, band) pairs: stratified over the bands by their weights, in random order."""
    w = np.array([b[1] for b in _BANDS])
    counts = np.floor(w / w.sum() * n).astype(int)
    rest = n - counts.sum()
    order = np.argsort(-(w / w.sum() * n - counts) + 1e-9 * rng.uniform(size=len(w)))
    counts[order[:rest]] += 1
    out = []
    for (lo_hi, _, tag), c in zip(_BANDS, counts):
        lo, hi = lo_hi
        if tag == "hulldown":
            lo, hi = 1.03 * horizon_m, 1.22 * horizon_m
        elif hi is None:
            hi = 0.93 * horizon_m
        if lo >= hi:
            lo, hi = 0.7 * hi, hi
        for _ in range(c):
            out.append((float(rng.uniform(lo, hi)), tag))
    rng.shuffle(out)
    return out


def place_fleet(rng: np.random.Generator, *, own: Track, t_frames: tuple[float, float], t_log: tuple[float, float],
                targets: int, out_of_view: int, no_ais_fraction: float, horizon_m: float, fov_half_deg: float,
                cam_yaw_deg: float, gps_rms_m: tuple[float, float], target_range_m: tuple[float, float] | None = None,
                dt: float = 0.5, max_tries: int = 60) -> list[Placed]:
    """Draw and place ``targets`` in-view vessels and ``out_of_view`` AIS vessels (see module doc).

    ``target_range_m`` (low, high) replaces the banded ranges of the in-view targets by log-uniform
    ranges in that interval (band "custom", kinds as for the middle bands).
    """
    t_mid = 0.5 * (t_frames[0] + t_frames[1])
    lat_o, lon_o, hdg_o, _, _ = own.at(t_mid)
    check_t = np.linspace(t_frames[0], t_frames[1], max(2, int((t_frames[1] - t_frames[0]) / 10.0) + 2))
    own_pos = [own.at(t)[:2] for t in check_t]
    if target_range_m is None:
        plans = [(r, tag, True) for r, tag in _band_ranges(targets, rng, horizon_m)]
    else:
        lo, hi = (float(x) for x in target_range_m)
        if hi < MIN_RANGE_M:
            raise RefusedError(f"--target-range {lo:g},{hi:g}: vessels keep {MIN_RANGE_M:g} m or more from the own "
                               "ship; give an interval reaching beyond that")
        tag = "near" if hi <= 1500.0 else "mid"
        plans = [(float(np.exp(rng.uniform(np.log(lo), np.log(hi)))), tag, True) for _ in range(targets)]
    plans += [(float(np.exp(rng.uniform(np.log(800.0), np.log(30000.0)))), "out", False) for _ in range(out_of_view)]
    n_noais = int(round(no_ais_fraction * targets))
    if no_ais_fraction > 0 and targets >= 4:
        n_noais = max(1, n_noais)
    # no-AIS vessels: preferably the small craft among the in-view targets
    kinds = [_pick(rng, _KIND_WEIGHTS[tag]) for _, tag, _ in plans]
    in_view_idx = [i for i, (_, _, iv) in enumerate(plans) if iv]
    small_first = sorted(in_view_idx, key=lambda i: (kinds[i] not in SMALL_KINDS, rng.uniform()))
    no_ais = set(small_first[:n_noais])
    used_mmsi: set = set()
    placed: list[Placed] = []
    for i, ((r0, tag, in_view), kind) in enumerate(zip(plans, kinds)):
        for attempt in range(max_tries):
            if attempt and attempt % 10 == 0:  # a crowded spot: try another ship type, a little farther out
                kind = _pick(rng, _KIND_WEIGHTS[tag])
            v = make_vessel(i + 1, kind, rng, has_ais=i not in no_ais, used_mmsi=used_mmsi, gps_rms_m=gps_rms_m)
            if target_range_m is not None and in_view:
                # the interval is the user's: a crowded spot retries another range in it, not a farther one
                r = r0 if attempt == 0 else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                r = max(r, MIN_RANGE_M, 2.5 * v.length_m)
                if r > hi:
                    continue   # (this kind is too long to lie that near: another one after 10 tries)
            else:
                r = r0 if attempt == 0 else float(r0 * rng.uniform(0.85, 1.2) * 1.03 ** attempt)
                r = max(r, MIN_RANGE_M, 2.5 * v.length_m)
            if in_view:
                b = cam_yaw_deg + rng.uniform(-1.0, 1.0) * max(fov_half_deg - 4.0, 1.0)
            else:
                side = rng.choice([-1.0, 1.0])
                b = side * rng.uniform(fov_half_deg + 8.0, 180.0)
            anchored = (tag != "hulldown") and rng.uniform() < 0.125 and v.kind not in ("pleasure", "tug")
            spd = 0.0 if anchored else float(rng.uniform(*KINDS[kind]["speed"]))
            cog0 = float(rng.uniform(0.0, 360.0))
            turn = 0.0
            if not anchored and rng.uniform() < 0.15:
                turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(20.0, 50.0))
            t_turn = float(rng.uniform(t_frames[0], t_mid))
            dur = abs(turn) / rng.uniform(8.0, 20.0) * 60.0  # 8–20 °/min
            drift = float(rng.normal(0.0, 1.0))
            g = _GEOD.Direct(lat_o, lon_o, (hdg_o + b) % 360.0, r)
            cog_fn = lambda t, c=cog0, ts=t_turn, d=dur, a=turn: c + smooth_turn(t, ts, d, a)
            hdg_fn = lambda t, c=cog0, ts=t_turn, d=dur, a=turn, dr=drift: c - dr + smooth_turn(t, ts, d, a)
            sog_fn = lambda t, s=spd: np.full_like(np.asarray(t, float), s * KN)
            tr = integrate_track(t_log[0], t_log[1], dt, t_mid, g["lat2"], g["lon2"], cog_fn, sog_fn, hdg_fn)
            if _clear(tr, v, check_t, own_pos, placed):
                placed.append(Placed(v, tr, anchored, in_view, spd, turn, tag))
                break
        else:
            raise RefusedError(f"could not place vessel {i + 1} ({kind}) clear of the others in {max_tries} tries: "
                               "too many targets for the range interval; use fewer or a wider --target-range")
    return placed


MIN_RANGE_M = 250.0   # no vessel is placed nearer the own ship (its clearance check: max(220 m, 2 L))


def _clear(tr: Track, v: Vessel, check_t, own_pos, placed: list[Placed]) -> bool:
    """No hull within (sum of half lengths + 60 m) of another, nor within max(220 m, 2 L) of the own ship."""
    for k, t in enumerate(check_t):
        lat, lon = tr.at(t)[:2]
        d_own = _GEOD.Inverse(own_pos[k][0], own_pos[k][1], float(lat), float(lon), Geodesic.DISTANCE)["s12"]
        if d_own < max(220.0, 2.0 * v.length_m):
            return False
        for p in placed:
            la, lo = p.track.at(t)[:2]
            d = _GEOD.Inverse(float(la), float(lo), float(lat), float(lon), Geodesic.DISTANCE)["s12"]
            if d < 0.5 * (v.length_m + p.vessel.length_m) + 60.0:
                return False
    return True

