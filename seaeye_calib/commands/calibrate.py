"""Fit the camera: height, pitch, roll, yaw and lens from horizons and AIS-matched points.

Residuals: horizon points (elevation of the pixel's ray plus the dip, in px) and AIS points
(projected sea point − detected waterline pixel), each weighted by its σ (an AIS range σ mapped to
pixels), with a robust Cauchy loss; per-frame ship pitch and roll are fitted with the globals.
Solved by Levenberg–Marquardt (optimistix's algorithm, written out on the problem's block-structured
Jacobian: fit/solve.py) on float64 JAX residuals; the parameter covariance
(from JᵀJ and the residual scale) is written into camera.json with residual statistics per kind,
rejected AIS points, per-frame attitude and conditioning. An ill-posed problem (no usable
observations, all AIS points on one image row without a horizon, too few points for the free
parameters, a rank-deficient Jacobian) is refused with the reason, and nothing is written.

With only DATASET (no --matches, no --horizon) it runs the chain itself: horizon points of every
frame, vessel detections (DATASET/detections.jsonl, or the built-in classical detector with the
INIT camera), match AIS with INIT, fit, re-match with the fitted camera, refit — until the matches
stop changing. Its intermediate files are kept in --work (default: OUTPUT's stem + .auto, e.g. camera.auto/).

Examples:
    seaeye calibrate DATASET --init DATASET/camera_init.json -o camera.json
    seaeye calibrate DATASET --init DATASET/camera_init.json --horizon horizon.csv --matches matches.csv -o camera.json
    seaeye calibrate shore/ --init init.json --matches matches.csv --free f,height,pitch,roll,yaw -o camera.json
    seaeye calibrate DATASET --init init.json --matches m.csv --horizon h.csv --prior height=29.5±0.1 -o camera.json
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

from seaeye_calib.commands.argtypes import output_file, output_folder

HELP = "fit height, attitude, yaw and lens from horizons and AIS points, with uncertainty"
AUTO_HEIGHT_PRIOR_M = 2.0


def _free(text: str) -> tuple[str, ...]:
    from seaeye_calib.geometry.parameters import PARAMETER_NAMES
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"no parameter given; choose some of {','.join(PARAMETER_NAMES)}")
    bad = [n for n in names if n not in PARAMETER_NAMES]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown parameter(s) {', '.join(bad)}; choose from "
                                         f"{','.join(PARAMETER_NAMES)}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"{', '.join(twice)} given twice")
    if "f" in names and {"fx", "fy"} & set(names):
        raise argparse.ArgumentTypeError("f (one focal length, fy = f · aspect) or fx,fy, not both")
    return names


def _prior(text: str):
    m = re.fullmatch(r"\s*(\w+)\s*=\s*([-+0-9.eE]+)\s*(?:±|\+-|:)\s*([0-9.eE+-]+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE±SIGMA (or NAME=VALUE:SIGMA), got {text!r}")
    try:
        mean, sig = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers in {text!r}") from None
    if not sig > 0:
        raise argparse.ArgumentTypeError(f"the prior's σ must be > 0 in {text!r}")
    from seaeye_calib.geometry.parameters import PARAMETER_NAMES
    if m.group(1) not in PARAMETER_NAMES:
        raise argparse.ArgumentTypeError(f"unknown parameter {m.group(1)!r} in {text!r}; choose from "
                                         f"{','.join(PARAMETER_NAMES)}")
    return m.group(1), (mean, sig)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", metavar="DATASET", help="commissioning dataset folder (frames.csv orders the frames)")
    p.add_argument("--init", metavar="INIT.json", required=True, help="what is known before the fit (INIT format)")
    p.add_argument("-o", "--output", metavar="camera.json", required=True, type=output_file, help="the fitted camera")
    p.add_argument("--matches", metavar="M.csv", help="AIS-matched waterline points (seaeye match)")
    p.add_argument("--horizon", metavar="H.csv", help="horizon points (seaeye horizon)")
    p.add_argument("--free", type=_free, default=None,
                   help="parameters to fit (default f,cx,cy,k1,k2,k3,height,pitch,roll,yaw; k3 when the lens "
                        "model has it); the others stay at INIT")
    p.add_argument("--prior", type=_prior, action="append", default=[], metavar="NAME=VALUE±SIGMA",
                   help="a prior on a parameter in file units, e.g. height=29.5±0.1 (repeatable)")
    p.add_argument("--prior-intrinsics", metavar="FILE.cameramodel",
                   help="chessboard calibration: priors on fx/f, cy, cx and distortion from its lens")
    p.add_argument("--prior-intrinsics-sigma-px", type=float, default=1.0,
                   help="σ of the --prior-intrinsics focal length and principal point (default 1 px)")
    p.add_argument("--horizon-sigma-px", type=float, default=0.3, help="σ of a horizon point of weight 1 (px; default 0.3)")
    p.add_argument("--horizon-bias-sigma-px", type=float, default=0.0,
                   help="fit the horizon detector's bias with this prior σ (px; needs ≥ 20 AIS points; default "
                        "0: not fitted). In haze the sea-sky edge is found ~0.1-0.2 px below the true horizon; "
                        "fitting it makes the AIS waterlines set the pitch, so use it only when they are exact "
                        "(hand-labelled), not with detector waterlines")
    p.add_argument("--detection-sigma-px", type=float, default=0.5, help="σ of a detected waterline pixel (px; default 0.5)")
    p.add_argument("--vessel-offset-sigma-m", type=float, default=10.0,
                   help="prior σ of each AIS vessel's constant position offset (m; default 10; 0: no offsets)")
    p.add_argument("--robust-scale", type=float, default=3.0, help="Cauchy loss scale, in σ (default 3)")
    p.add_argument("--no-frame-attitude", action="store_true",
                   help="do not fit a ship attitude per frame (a fixed shore camera)")
    p.add_argument("--report", metavar="DIR", type=output_folder, help="write an HTML report with plots into DIR")
    p.add_argument("--work", metavar="DIR", type=output_folder, help="automatic mode: folder for its intermediate files "
                   "(default: OUTPUT stem + .auto beside the output)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages")


def _frame_order(dataset: Path) -> list[str] | None:
    from seaeye_calib.nav.dataset import read_frames_csv
    f = dataset / "frames.csv"
    if not f.exists():
        return None
    frames, _ = read_frames_csv(f)
    return [fr.file for fr in frames]


def _intrinsic_priors(path, names, sigma_px):
    from seaeye_calib.camera_file import read_cameramodel
    from seaeye_calib.geometry.parameters import get_params
    lens = read_cameramodel(path)
    cam = lens.camera
    out = {}
    for n in names:
        if n in ("f", "fx", "fy", "cx", "cy"):
            out[n] = (float(get_params(cam, (n,))[0]), sigma_px)
        elif n[0] in "kp" and n in ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2"):
            try:
                out[n] = (float(get_params(cam, (n,))[0]), 0.005 if n[0] == "k" else 5e-4)
            except (IndexError, ValueError):
                pass
    return out, lens


def _lens_region(init_region, prior_lens, free):
    """The valid-intrinsics region (mrcal's polygon, px) that belongs to the fitted lens, and why
    another was not kept (None when nothing was dropped). The region is where the *source* of the
    lens is trusted: a chessboard calibration given as ``--prior-intrinsics`` (``prior_lens``, a
    CameraFile; the fit stays tied to it by its priors), else INIT's — but only while no lens
    parameter is free: a lens refitted from horizons and vessels is another estimate, and the
    chessboard's region says nothing about it."""
    if prior_lens is not None:
        return prior_lens.valid_intrinsics_region, None
    from seaeye_calib.geometry.parameters import LENS_NAMES
    refit = [n for n in LENS_NAMES if n in free]
    if init_region is not None and refit:
        return None, (f"INIT's valid_intrinsics_region is not kept: it belongs to INIT's lens, and the lens "
                      f"is refitted ({', '.join(refit)} free); give the chessboard .cameramodel as "
                      "--prior-intrinsics to keep its region")
    return init_region, None


def run(args) -> int:
    from seaeye_calib.camera_file import CameraFile, read_init, write_camera
    from seaeye_calib.errors import InputFileError, RefusedError
    from seaeye_calib.fit import Settings, fit_camera, observations_from_files
    from seaeye_calib.fit.summary import covariance_block, fit_block

    dataset = Path(args.dataset)
    if not dataset.is_dir():
        raise InputFileError(dataset, "not a folder (expected a commissioning DATASET)")
    init_cf = read_init(args.init)
    init = init_cf.camera
    if args.free is None:
        from seaeye_calib.fit.solve import default_free
        args.free = default_free(init.lensmodel)
    else:
        from seaeye_calib.geometry.parameters import check_names
        try:   # (the names the lens model has are known once INIT is read: still a bad argument)
            check_names(args.free, init.lensmodel)
        except ValueError as e:
            print(f"seaeye calibrate: error: argument --free: {e}", file=sys.stderr)
            return 2
    say = (lambda m: None) if args.quiet else (lambda m: print(f"calibrate: {m}", file=sys.stderr, flush=True))
    priors = dict(args.prior)
    prior_lens = None
    if args.prior_intrinsics:
        ip, prior_lens = _intrinsic_priors(args.prior_intrinsics, args.free, args.prior_intrinsics_sigma_px)
        pcam = prior_lens.camera
        if pcam.imagersize != init.imagersize or pcam.lensmodel != init.lensmodel:
            raise InputFileError(args.prior_intrinsics, f"is {pcam.lensmodel} {pcam.imagersize}, but INIT is "
                                                        f"{init.lensmodel} {init.imagersize}")
        priors = {**ip, **priors}
        # the lens calibration is the start of every intrinsic, not only a prior on the free ones:
        # the parameters left fixed (fy's aspect under `f`, p1, p2, …) are the chessboard's too
        # (INIT's stayed: fy 601 px against 543, height 12 σ off)
        import equinox as eqx
        init = eqx.tree_at(lambda c: c.intrinsics, init, pcam.intrinsics)
        init_cf = dataclasses.replace(init_cf, camera=init)
        say(f"lens from {args.prior_intrinsics}: every intrinsic starts there; priors on {', '.join(ip) or 'none'}")
    elif init_cf.aspect_from == "fovs" and not {"fx", "fy"} & set(args.free):
        say(f"note: INIT's pixel aspect fy/fx comes from hfov_deg and vfov_deg, and it stays fixed under f: for a "
            "distorted lens two datasheet FOVs give an aspect 6-12 % off, and the height then comes out metres "
            "off, with a small sigma (docs/model.md). Give pixel_aspect (the sensor's fy/fx) in the INIT, or a lens "
            "calibration (--prior-intrinsics); fx,fy free need a prior on fy (--prior fy=VALUE±SIGMA, SIGMA ~10 % of it)")
    fixed = [n for n in dict(args.prior) if n not in args.free]
    if fixed:
        # a measured value of a parameter the fit keeps fixed is its value (it was ignored: a measured
        # height left INIT's in camera.json)
        from seaeye_calib.geometry.parameters import with_params
        init = with_params(init, fixed, [float(priors[n][0]) for n in fixed])
        init_cf = dataclasses.replace(init_cf, camera=init)
        say("note: not free, so set to the prior's value (its σ unused): "
            + ", ".join(f"{n} = {priors[n][0]:g}" for n in fixed))
    priors = {k: v for k, v in priors.items() if k in args.free}
    region, dropped = _lens_region(init_cf.valid_intrinsics_region, prior_lens, args.free)
    if dropped:
        say(f"note: {dropped}")
    settings = Settings(detection_sigma_px=args.detection_sigma_px, cauchy_c=args.robust_scale,
                        vessel_offset_sigma_m=args.vessel_offset_sigma_m,
                        horizon_bias_sigma_px=args.horizon_bias_sigma_px)
    order = _frame_order(dataset)

    def one_fit(horizon_csv, matches_csv, names=None):
        names = tuple(names or args.free)
        obs = observations_from_files(horizon_csv, matches_csv, frame_order=order,
                                      horizon_sigma_px=args.horizon_sigma_px)
        say(f"{obs.n_frames} frames, {len(obs.h_frame)} horizon points, {len(obs.a_frame)} AIS points")
        if not len(obs.h_frame) and not len(obs.a_frame) and (horizon_csv or matches_csv):
            # (the fit's own refusal asked for --horizon and --matches, which were given)
            raise RefusedError("no observations: " + "; ".join(
                f"{p} has no rows" for p in (horizon_csv, matches_csv) if p)
                + " (seaeye horizon and seaeye match say why they found none)")
        try:
            res = fit_camera(init, obs, names, priors={k: v for k, v in priors.items() if k in names}, settings=settings,
                             fit_frames=False if args.no_frame_attitude else None, progress=say)
        except ValueError as e:
            raise RefusedError(str(e)) from None
        # the INIT's unknown top-level keys (a vessel, a serial) go on into camera.json
        # (docs/formats.md); seaeye's keys are the fit's, so an old covariance or fit is not kept
        return res, CameraFile(camera=res.camera, covariance=covariance_block(res),
                               fit=fit_block(res, init, res.obs, priors=priors),
                               valid_intrinsics_region=region,
                               extra=dict(init_cf.extra))

    auto_info = None
    if not args.matches and not args.horizon:
        from seaeye_calib.fit.auto import auto_calibrate
        out = Path(args.output)
        work = Path(args.work) if args.work else out.with_name(out.stem + ".auto")
        say(f"no --matches/--horizon: automatic chain (horizon → detect → match → fit → re-match), files in {work}")
        if "height" in args.free and "height" not in priors:
            # The first matches are often all far vessels (near ones land where a datasheet lens is
            # worst); far points hardly see the height, and a height drifted to 44 m then moved the
            # near vessels' predictions out of every later gate. The drawings' height, ±2 m, keeps
            # the loop on track; near matches then fix it far more tightly than the prior.
            h0 = float(init.height_m)
            priors["height"] = (h0, AUTO_HEIGHT_PRIOR_M)
            say(f"auto: prior height = {h0:g} ± {AUTO_HEIGHT_PRIOR_M:g} m from INIT (override with --prior height=M±S)")
        result, cf, auto_info = auto_calibrate(dataset, Path(args.init), init_cf, work, one_fit, free=tuple(args.free), say=say,
                                               progress=not args.quiet)
    else:
        result, cf = one_fit(args.horizon, args.matches)
    fit = cf.fit
    if auto_info is not None:
        fit["automatic"] = auto_info
    if args.report:
        from seaeye_calib.fit.report import write_report
        write_report(args.report, cf, result, dataset=dataset)
    write_camera(args.output, cf)
    st = result.stats
    say(f"residual scale {st['residual_scale']:.3f}, condition number {st['condition_number']:.3g}; "
        + ", ".join(f"{k}: {v['count']} points, rms {v['rms_px']:.3f} px, {v['outliers']} rejected"
                    for k, v in st.items() if isinstance(v, dict) and v.get("rms_px") is not None))
    if "horizon_bias_px" in st:
        say(f"horizon detector bias {st['horizon_bias_px']:+.3f} ± {st['horizon_bias_sigma_px']:.3f} px "
            "(> 0: the detected horizon lies below the geometric one)")
    for prm in fit["parameters"]:
        print(f"{prm['name']:>10s} = {prm['value']:14.6f} ± {prm['sigma']:.6f} {prm['unit']:<3s} "
              f"(INIT {prm['init']:.6f}, change {prm['change']:+.6f})")
    print(f"wrote {args.output}")
    return 0
