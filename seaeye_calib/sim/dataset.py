"""Write a simulated commissioning dataset (INTERFACES.md layout) with its ground truth.

::

    OUT/
      frames/frame_0000.jpg …   JPEG (thesis-sd) or PNG (fullhd)
      frames.csv                file,time_utc
      nmea.log                  TAG-block NMEA 0183: AIS + own ship (nmea_log)
      camera_init.json          what the commissioning engineer knows (perturbed datasheet / drawings)
      truth.json                the true camera, and per frame: attitude, horizon, every vessel
      truth_tracks.csv          per frame and vessel: positions, range, bearing (for match)
      truth_own_ship.csv        per frame: camera position, heading, speed, attitude
      truth_ais.csv             every AIS position report: fix / receive time, true and sent position
      preview.png               contact sheet (with ``preview=True``)

The dataset is written into a temporary folder beside OUT and renamed at the end, so OUT is either
complete or absent. Same seed and options → byte-identical files (fixed encoder settings, no wall
clock anywhere; on the same machine and library versions).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from seaeye_calib.atomic import atomic_open
from seaeye_calib.camera_file import FORMAT as CAMERA_FORMAT, camera_to_dict
from seaeye_calib.errors import SeaeyeError
from seaeye_calib.sim.frames import FrameRenderer, truth_pixels
from seaeye_calib.sim.motion import KN, body_offset_position
from seaeye_calib.sim.nmea_log import build_log
from seaeye_calib.sim.options import SimOptions, iso_utc
from seaeye_calib.sim.presets import Preset, fov_from_focal, get_preset
from seaeye_calib.sim.preview import contact_sheet, preview_indices
from seaeye_calib.sim.scenario import S_INIT, Scenario, build_scenario, rng_for
from seaeye_calib.sim.workers import default_workers, encode_image, render_frames

TRUTH_FORMAT = "seaeye-truth/1"
HORIZON_STEP_PX = 8
_DATASET_MARKERS = ("truth.json", "frames.csv", "nmea.log")


def simulate_dataset(out_dir, preset: str | Preset = "thesis-sd", *, frames: int = 100, targets: int = 12,
                     seed: int = 0, preview: bool = False, progress: bool | None = False, overwrite: bool = False,
                     workers: int = 1, **options) -> Path:
    """Simulate a commissioning run and write it to ``out_dir``; returns the folder.

    SYNOPSIS
        path = simulate_dataset("out/sd", "thesis-sd", frames=100, targets=12, seed=0, fog="haze")

    ``options`` are the fields of ``SimOptions`` (docs/simulate.md). ``out_dir`` must not exist, be
    empty, or (with ``overwrite``) hold a previous dataset. ``progress``: a tqdm bar on stderr (None:
    only when stderr is a terminal). ``workers``: processes rendering frames (0: two for runs of 12
    frames or more, else one); the files do not depend on it. Worker processes are started with
    ``spawn``, so a script calling this with workers ≠ 1 needs the ``if __name__ == "__main__":``
    guard. Raises ``SeaeyeError`` for a refused
    output folder, ``ValueError`` / ``TypeError`` for bad options.
    """
    pre = get_preset(preset) if isinstance(preset, str) else preset
    opt = SimOptions.from_kwargs(frames=frames, targets=targets, seed=seed, **options)
    out = Path(out_dir)
    if out.is_symlink():
        raise SeaeyeError(f"{out}: is a symbolic link; give the folder it points to "
                          f"({os.path.realpath(out)}) or a new one")
    # absolute: for OUT = ".", the parent of "." is "." itself, and the new dataset was made inside
    # the folder that then replaced it (a --force run deleted both)
    out = out.resolve()
    _check_out(out, overwrite)
    scn = build_scenario(pre, opt)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    # mkdtemp's folder is private (0700): the permissions a plain mkdir would give
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    try:
        _write_all(scn, tmp, preview=preview, progress=progress, workers=workers)
        _check_out(out, overwrite)
        cwd = Path.cwd()
        here = cwd == out or out in cwd.parents   # (run from inside OUT: its folder is replaced)
        if out.exists():
            if any(out.iterdir()):
                shutil.rmtree(out)
            else:
                out.rmdir()
        os.replace(tmp, out)
        if here:
            os.chdir(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _check_out(out: Path, overwrite: bool) -> None:
    if not out.exists():
        return
    if not out.is_dir():
        raise SeaeyeError(f"{out}: exists and is not a folder")
    entries = list(out.iterdir())
    if not entries:
        return
    if not overwrite:
        raise SeaeyeError(f"{out}: folder exists and is not empty (use --force to replace a dataset)")
    if not any((out / m).exists() for m in _DATASET_MARKERS):
        raise SeaeyeError(f"{out}: not a dataset folder (no {', '.join(_DATASET_MARKERS)}); refusing to replace it")


def _write_all(scn: Scenario, root: Path, *, preview: bool, progress: bool | None, workers: int) -> None:
    from tqdm import tqdm

    pre, opt = scn.preset, scn.options
    fmt = opt.image_format or pre.image_format
    (root / "frames").mkdir()
    fr_renderer = FrameRenderer(scn)
    n_v = len(scn.fleet)
    F = scn.n_frames
    ranges = np.full((F, n_v), np.nan)
    bearings = np.zeros((F, n_v))
    frames_truth, preview_imgs = [], {}
    want = set(preview_indices(F)) if preview else set()
    track_rows, own_rows = [], []
    per_frame = []
    n_workers = default_workers(F) if not workers else max(1, int(workers))
    bar = tqdm(total=F, desc="simulate", unit="frame", file=sys.stderr, leave=False,
               disable=None if progress is None else not progress)  # None: only on a terminal
    try:
        for i, data, rf in render_frames(fr_renderer, fmt, pre.jpeg_quality, want, n_workers):
            name = f"frames/frame_{i:04d}.{fmt}"
            with atomic_open(root / name, "wb") as f:
                f.write(data)
            if i in want:
                preview_imgs[i] = rf.image_bgr
            for k, v in enumerate(rf.views):
                ranges[i, k] = v.range_m
                bearings[i, k] = v.rel_bearing_deg
            per_frame.append((name, rf))
            bar.update(1)
    finally:
        bar.close()
    q = truth_pixels(scn, ranges, bearings)
    _check_consistency(q, per_frame)
    for i, (name, rf) in enumerate(per_frame):
        frames_truth.append(_frame_truth(scn, name, rf, q[i]))
        track_rows += _track_rows(scn, rf, frames_truth[-1])
        fr = rf.state
        own_rows.append([i, fr.time_utc, repr(fr.t_unix), repr(fr.lat), repr(fr.lon), repr(fr.heading_deg),
                         repr(fr.cog_deg), repr(fr.sog_mps / KN), repr(fr.pitch_deg), repr(fr.roll_deg)])
    lines, ais_truth = build_log(scn)

    with atomic_open(root / "frames.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["file", "time_utc"])
        for ft in frames_truth:
            w.writerow([ft["file"], ft["time_utc"]])
    with atomic_open(root / "nmea.log", "w", newline="") as f:
        f.write("\n".join(lines) + "\n")
    _write_json(root / "camera_init.json", camera_init(scn))
    _write_json(root / "truth.json", _truth(scn, frames_truth), indent=1)
    _write_csv(root / "truth_tracks.csv", ["frame", "time_utc", "vessel_id", "mmsi", "has_ais", "centre_lat",
                                           "centre_lon", "heading_deg", "cog_deg", "sog_kn", "antenna_lat",
                                           "antenna_lon", "waterline_lat", "waterline_lon", "range_m",
                                           "rel_bearing_deg", "centre_range_m", "centre_rel_bearing_deg",
                                           "visible"], track_rows)
    _write_csv(root / "truth_own_ship.csv", ["frame", "time_utc", "time_unix", "lat", "lon", "heading_deg",
                                             "cog_deg", "sog_kn", "pitch_deg", "roll_deg"], own_rows)
    _write_csv(root / "truth_ais.csv", ["vessel_id", "mmsi", "msg_type", "t_fix_unix", "t_rx_unix", "second",
                                        "antenna_lat", "antenna_lon", "reported_lat", "reported_lon",
                                        "centre_lat", "centre_lon", "heading_deg", "cog_deg", "sog_kn",
                                        "error_east_m", "error_north_m"],
               [[a.vessel_id, a.mmsi, a.msg_type, repr(a.t_fix_unix), repr(a.t_rx_unix), a.second,
                 repr(a.antenna_lat), repr(a.antenna_lon), repr(a.reported_lat), repr(a.reported_lon),
                 repr(a.centre_lat), repr(a.centre_lon), repr(a.heading_deg), repr(a.cog_deg), repr(a.sog_kn),
                 repr(a.error_east_m), repr(a.error_north_m)] for a in ais_truth])
    if preview and preview_imgs:
        idx = sorted(preview_imgs)
        sheet = contact_sheet([preview_imgs[i] for i in idx], [frames_truth[i] for i in idx])
        _write_image(root / "preview.png", sheet, "png", 0)


def _check_consistency(q: np.ndarray, per_frame) -> None:
    """The renderer's projection of each waterline point must equal the geometry core's."""
    for i, (_, rf) in enumerate(per_frame):
        for k, v in enumerate(rf.views):
            if v.w_px is None or not np.all(np.isfinite(q[i, k])) or not np.all(np.isfinite(v.w_px)):
                continue
            d = float(np.max(np.abs(q[i, k] - v.w_px)))
            # absolute 1e-6 px where it matters; relative for points projected far outside the
            # image (near 90° off axis the pixel is ~1e9 and float64 keeps only ~1e-7 of it)
            if d > 1e-6 * max(1.0, float(np.max(np.abs(q[i, k]))) / 1e3):
                raise RuntimeError(f"internal inconsistency: frame {i} vessel {v.vessel_id}: rendered "
                                   f"waterline {v.w_px} vs geometry core {q[i, k]} ({d:.2e} px)")


def _f(x):
    """JSON number or null (NaN/inf → null)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _per_vessel(values, k: int, digits: int):
    """Vessel ``k``'s entry of a per-vessel list for truth.json: null when the list or the entry is
    None (not computed, not drawn), else rounded and capped at 10⁶ (JSON has no ∞)."""
    x = None if values is None else values[k]
    return None if x is None else round(min(float(x), 1e6), digits)


def _frame_truth(scn: Scenario, name: str, rf, q) -> dict:
    fr = rf.state
    w, h = scn.camera.imagersize
    us = list(range(0, w, HORIZON_STEP_PX)) + ([w - 1] if (w - 1) % HORIZON_STEP_PX else [])
    hz = [[float(u), float(rf.horizon_v[u])] for u in us
          if np.isfinite(rf.horizon_v[u]) and -0.5 <= rf.horizon_v[u] <= h - 0.5]
    targets = []
    for k, (v, d, occ) in enumerate(zip(rf.views, rf.draws, rf.occluded)):
        ves = scn.fleet[k].vessel
        u_, v_ = (float(q[k, 0]), float(q[k, 1])) if np.all(np.isfinite(q[k])) else (None, None)
        in_image = u_ is not None and -0.5 <= u_ <= w - 0.5 and -0.5 <= v_ <= h - 0.5
        below_horizon = v.range_m < scn.horizon_m
        visible = bool(in_image and below_horizon and not occ and d.box is not None)
        targets.append({
            "vessel_id": ves.vessel_id, "mmsi": ves.mmsi, "has_ais": ves.has_ais,
            "u": u_, "v": v_, "box": d.box, "range_m": float(v.range_m), "rel_bearing_deg": float(v.rel_bearing_deg),
            "visible": visible, "in_image": bool(in_image), "hull_down": bool(not below_horizon),
            "occluded": bool(occ), "centre_range_m": float(v.centre_range_m),
            "centre_rel_bearing_deg": float(v.rel_bearing_deg), "waterline_lat": float(v.wl_lat),
            "waterline_lon": float(v.wl_lon), "heading_deg": float(v.heading_deg), "aspect_deg": float(v.aspect_deg),
            "sog_kn": float(v.sog_mps / KN), "kind": ves.kind, "length_m": ves.length_m, "beam_m": ves.beam_m,
            "air_draft_m": round(float(ves.air_draft_m), 3), "transmittance": float(v.transmittance),
            "waterline_slope": None if v.wl_slope is None or not math.isfinite(v.wl_slope) else float(v.wl_slope),
            "contrast_snr": _per_vessel(rf.contrast_snr, k, 3),
            "unhidden_share": _per_vessel(rf.unhidden_share, k, 4),
        })
    return {"file": name, "time_utc": fr.time_utc, "time_unix": fr.t_unix, "pitch_deg": fr.pitch_deg,
            "roll_deg": fr.roll_deg, "heading_deg": fr.heading_deg, "lat": fr.lat, "lon": fr.lon,
            "sog_kn": fr.sog_mps / KN, "cog_deg": fr.cog_deg, "visibility_m": fr.visibility_m,
            "horizon_visible": rf.horizon_visible, "horizon_contrast": rf.horizon_contrast,
            "horizon": hz, "targets": targets}


def _track_rows(scn: Scenario, rf, ft) -> list[list]:
    rows = []
    for k, (v, t) in enumerate(zip(rf.views, ft["targets"])):
        ves = scn.fleet[k].vessel
        alat, alon = body_offset_position(v.centre_lat, v.centre_lon, v.heading_deg, *ves.antenna_xy_m)
        rows.append([rf.index, rf.state.time_utc, ves.vessel_id, "" if ves.mmsi is None else ves.mmsi,
                     int(ves.has_ais), repr(v.centre_lat), repr(v.centre_lon), repr(v.heading_deg), repr(v.cog_deg),
                     repr(v.sog_mps / KN), repr(alat), repr(alon), repr(v.wl_lat), repr(v.wl_lon), repr(v.range_m),
                     repr(v.rel_bearing_deg), repr(v.centre_range_m), repr(v.rel_bearing_deg), int(t["visible"])])
    return rows


def camera_init(scn: Scenario) -> dict:
    """What the commissioning engineer knows: datasheet FOV and drawings, each off by a realistic amount.

    Height ±2 m, pitch ±1°, roll ±0.5°, FOV ±3 % (both axes by the same factor, as a datasheet is
    wrong by its lens), yaw 0 (the drawings' intent); all uniform, from the seed; rounded as written
    by hand (0.1 m, 0.1°). The sensor's pixel aspect fy/fx is written too (4 decimals), as its
    datasheet gives it: the aspect the two FOVs imply through a pinhole is 6–12 % off for these
    distorted lenses, and with it fixed the fitted height came out 10–15 σ off (docs/model.md).
    """
    rng = rng_for(scn.options.seed, S_INIT)
    cam = scn.camera
    d = camera_to_dict(cam)
    w, h = cam.imagersize
    fx, fy, cx, cy, k1, k2, _, _, k3 = (float(x) for x in scn.intrinsics)
    hfov = fov_from_focal(w / 2, fx, k1, k2, k3)
    vfov = fov_from_focal(h / 2, fy, k1, k2, k3)
    fov_err = 1.0 + rng.uniform(-0.03, 0.03)
    m = d["mount"]
    return {
        "format": CAMERA_FORMAT,
        "imagersize": [w, h],
        "lensmodel": cam.lensmodel,
        "hfov_deg": round(hfov * fov_err, 1),
        "vfov_deg": round(vfov * fov_err, 1),
        "pixel_aspect": round(fy / fx, 4),
        "mount": {"height_m": round(m["height_m"] + rng.uniform(-2.0, 2.0), 1),
                  "pitch_deg": round(m["pitch_deg"] + rng.uniform(-1.0, 1.0), 1),
                  "roll_deg": round(m["roll_deg"] + rng.uniform(-0.5, 0.5), 1),
                  "yaw_deg": 0.0},
        "earth": {"radius_m": d["earth"]["radius_m"], "refraction_k": 0.13},
        # (a key a calibrated camera.json keeps, docs/formats.md: so it says where the camera is, not
        # what the INIT's values are, which calibrate replaces)
        "dataset": f"seaeye simulate, preset {scn.preset.name}, seed {scn.options.seed}",
    }


def _truth(scn: Scenario, frames_truth: list[dict]) -> dict:
    o, opt, pre = scn.own_ship, scn.options, scn.preset
    vessels = []
    for p in scn.fleet:
        v = p.vessel
        vessels.append({"vessel_id": v.vessel_id, "mmsi": v.mmsi, "has_ais": v.has_ais, "ais_class": v.ais_class,
                        "name": v.name, "callsign": v.callsign, "kind": v.kind, "ship_type": v.ship_type,
                        "length_m": v.length_m, "beam_m": v.beam_m, "freeboard_m": round(v.freeboard_m, 3),
                        "air_draft_m": round(float(v.air_draft_m), 3), "to_bow": v.to_bow, "to_stern": v.to_stern,
                        "to_port": v.to_port, "to_starboard": v.to_starboard,
                        "antenna_fwd_m": v.antenna_xy_m[0], "antenna_stbd_m": v.antenna_xy_m[1],
                        "gps_rms_m": v.gps_rms_m, "anchored": p.anchored, "in_view": p.in_view,
                        "sog_kn": p.sog_kn, "turn_deg": p.turn_deg, "range_band": p.band})
    wx = scn.weather
    sim = {
        "generator": "seaeye_calib.sim", "preset": pre.name, "seed": opt.seed,
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opt.__dict__.items()},
        "log_start_utc": iso_utc(scn.t0_unix), "log_start_unix": scn.t0_unix, "log_end_unix": scn.t0_unix + scn.t_end,
        "horizon_distance_m": scn.horizon_m, "dip_deg": math.degrees(scn.dip_rad),
        "weather": {"visibility_m": wx.visibility_m, "sun_elevation_deg": wx.sun_elevation_deg,
                    "sun_azimuth_deg": wx.sun_azimuth_deg, "cloud_cover": wx.cloud_cover, "wind_mps": wx.wind_mps,
                    "wind_from_deg": wx.wind_from_deg},
        "fog_bank_frames": sorted(scn.fog_frames),
        "sensor": {"gamma": pre.gamma, "blur_sigma_px": pre.blur_sigma_px, "read_noise": pre.read_noise,
                   "shot_noise": pre.shot_noise, "vignetting": pre.vignetting, "noise": opt.sensor_noise,
                   "image_format": opt.image_format or pre.image_format, "jpeg_quality": pre.jpeg_quality},
        "own_motion": scn.meta,
        "conventions": {
            "range_m": "WGS84 geodesic distance from the camera to the waterline point W, used as the surface "
                       "distance on the camera model's effective sphere",
            "waterline": "W = where the line of sight through the hull centre meets the near-side waterline; "
                         "u, v = its pixel (geometry core); null when beyond the horizon or behind the camera",
            "mmsi": "null for vessels without AIS; vessel_id is unique for every vessel",
            "box": "[u0, v0, u1, v1] extent of the drawn (unoccluded by the Earth) silhouette, pixel coordinates "
                   "(centres at integers), clipped to [-0.5, W-0.5] x [-0.5, H-0.5]; null when nothing is drawn",
            "visible": "W in the image, nearer than the horizon, not behind a nearer vessel, and the vessel drawn",
            "contrast_snr": "how far the drawn vessel stands out from the sea behind it: the SNR d' of an ideal "
                            "matched filter knowing its signature (sim.frames.detectability); Rose's criterion "
                            "for a reliably seen object is d' >= 5; null unless simulated with detectability (--detectability)",
            "unhidden_share": "share of the drawn silhouette (coverage-weighted) that no nearer vessel hides: "
                              "1 in the open, 0.1 for a ship nine tenths behind a nearer one; null when nothing is drawn",
            "attitude": "pitch_deg, roll_deg: the ship's attitude about its own axes on top of the camera mount",
        },
    }
    return {"format": TRUTH_FORMAT, "camera": camera_to_dict(scn.camera), "frames": frames_truth,
            "own_ship": {"mmsi": o.mmsi, "name": o.name, "callsign": o.callsign, "length_m": o.length_m,
                         "beam_m": o.beam_m, "to_bow": o.to_bow, "to_stern": o.length_m - o.to_bow,
                         "to_port": o.to_port, "to_starboard": o.beam_m - o.to_port,
                         "gnss_antenna": "at the camera"},
            "vessels": vessels, "simulation": sim}


def _write_image(path: Path, img: np.ndarray, fmt: str, jpeg_quality: int) -> None:
    with atomic_open(path, "wb") as f:
        f.write(encode_image(img, fmt, jpeg_quality))


def _write_json(path: Path, obj, indent=2) -> None:
    with atomic_open(path, "w") as f:
        json.dump(obj, f, indent=indent, allow_nan=False)
        f.write("\n")


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    with atomic_open(path, "w", newline="") as f:
        f.write(buf.getvalue())
