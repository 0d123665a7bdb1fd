"""Write a synthetic commissioning dataset with exact ground truth.

The frames are rendered by inverse mapping through the true lens (the horizon lies on the projected
dip cone of each frame's attitude, vessels are drawn at their true range and bearing, hull-down
beyond the horizon), the NMEA log holds AIS (types 1/2/3, 5, 18, 24 at their real reporting
intervals, GNSS noise, antenna offsets, reception latency) and own-ship GGA/RMC/VTG/HDT, and
truth.json gives the true camera, every frame's attitude and horizon, and every vessel's waterline
pixel, box, range and bearing. camera_init.json is what a commissioning engineer would know.

Same seed and options give byte-identical files. See docs/simulate.md.

examples:
  seaeye simulate out/sd                       thesis camera, 100 frames, 12 targets
  seaeye simulate out/hd --preset fullhd --frames 40 --seed 3 --preview
  seaeye simulate out/fog --fog dense          no visible horizon (for refusal tests)
  seaeye simulate out/bank --no-horizon-frames 10
"""

from __future__ import annotations

import argparse

from seaeye_calib.commands.argtypes import int_at_least, output_folder

HELP = "write a synthetic commissioning dataset (frames, NMEA log, camera_init.json, truth.json)"


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers 'LOW,HIGH', got {text!r}") from None
    if not 0 < a < b:
        raise argparse.ArgumentTypeError(f"expected 0 < LOW < HIGH, got {text!r}")
    return a, b


_nonneg_int, _pos_int = int_at_least(0), int_at_least(1)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from seaeye_calib.sim.options import FOG_VISIBILITY_KM
    from seaeye_calib.sim.presets import PRESETS

    p.add_argument("out", metavar="OUT", type=output_folder, help="dataset folder to write (must not exist, or be empty)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="thesis-sd",
                   help="camera installation (default: thesis-sd, 704×576 82°×60° 30 m −15°, JPEG)")
    p.add_argument("--frames", type=_pos_int, default=100, help="number of frames (default 100, one per ~2 s)")
    p.add_argument("--targets", type=_nonneg_int, default=12, help="vessels in the field of view (default 12)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--preview", action="store_true", help="also write OUT/preview.png, a contact sheet with the truth drawn")
    p.add_argument("--force", action="store_true", help="replace OUT if it holds a previous dataset")
    g = p.add_argument_group("scene")
    g.add_argument("--out-of-view", type=_nonneg_int, default=None, metavar="N",
                   help="AIS vessels outside the field of view (default targets/4)")
    g.add_argument("--no-ais-fraction", type=float, default=0.15, metavar="F",
                   help="share of the targets without AIS (default 0.15)")
    g.add_argument("--target-range", type=_pair, default=None, metavar="LOW,HIGH",
                   help="place the targets at ranges between LOW and HIGH metres instead of the range bands")
    g.add_argument("--fog", choices=list(FOG_VISIBILITY_KM), default="none",
                   help="visibility: none (clear, 60–150 km), haze (35 km), fog (3 km), dense (0.6 km: no horizon)")
    g.add_argument("--visibility-km", type=float, default=None, metavar="KM", help="meteorological visibility (overrides --fog)")
    g.add_argument("--no-horizon-frames", type=_nonneg_int, default=0, metavar="N",
                   help="N consecutive frames mid-run inside a fog bank (horizon not visible)")
    g.add_argument("--refraction-k", type=float, default=None, metavar="K", help="refraction coefficient (default 0.13)")
    g.add_argument("--wind", type=float, default=None, metavar="M_S", help="wind speed, m/s (sea state); default drawn 3–10")
    g.add_argument("--roll-amplitude", type=float, default=None, metavar="DEG", help="own-ship roll amplitude (default drawn 0.8–3°)")
    g.add_argument("--pitch-amplitude", type=float, default=None, metavar="DEG", help="own-ship pitch amplitude (default drawn 0.3–1°)")
    g.add_argument("--frame-interval", type=float, default=None, metavar="S", help="seconds between frames (default 2)")
    g.add_argument("--start-utc", default="2020-06-01T10:00:00Z", metavar="ISO", help="UTC time the log starts")
    g.add_argument("--image-format", choices=["jpg", "png"], default=None, help="frame format (default: the preset's)")
    g.add_argument("--no-sensor-noise", action="store_true", help="noise-free frames (optics blur and JPEG still apply)")
    g.add_argument("--detectability", action="store_true",
                   help="write each target's contrast_snr into truth.json: how far it stands out from the sea "
                        "(an ideal observer's d'; Rose: seen reliably at >= 5); ~50%% more render time")
    g.add_argument("--workers", type=_nonneg_int, default=1, metavar="N",
                   help="processes rendering frames (default 1; 0: two for 12 frames or more — faster on an idle "
                        "machine, slower on a busy one); the output does not depend on it")
    g.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import sys

    from seaeye_calib.sim import simulate_dataset

    opts = dict(out_of_view=args.out_of_view, no_ais_fraction=args.no_ais_fraction, target_range_m=args.target_range,
                fog=args.fog, visibility_km=args.visibility_km, no_horizon_frames=args.no_horizon_frames,
                refraction_k=args.refraction_k, wind_mps=args.wind, roll_amplitude_deg=args.roll_amplitude,
                pitch_amplitude_deg=args.pitch_amplitude, frame_interval_s=args.frame_interval,
                start_utc=args.start_utc, image_format=args.image_format, sensor_noise=not args.no_sensor_noise,
                detectability=args.detectability)
    try:
        out = simulate_dataset(args.out, args.preset, frames=args.frames, targets=args.targets, seed=args.seed,
                               preview=args.preview, progress=False if args.quiet else None, overwrite=args.force,
                               workers=args.workers, **opts)
    except (ValueError, TypeError) as e:
        print(f"seaeye simulate: error: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0
