"""Writers of the export products (INTERFACES.md, "export products"): files other systems read
without seaeye_calib. Every file is written atomically; nothing is written before every product has
been computed, so a failed export leaves no partial set.

* ``range.npz`` — float32 H×W arrays range_m, range_near_m, range_far_m, range_sigma_m, bearing_deg
* ``range_m.tif``, ``bearing_deg.tif`` — float32 single-channel TIFF (OpenCV writer)
* ``range_m.csv`` — one image row per line, metres with 3 decimals, ``nan`` above the horizon
* ``products.json`` — units, NaN/inf conventions, the source camera, the compact bearing model
* ``camera.cameramodel`` — mrcal format
* ``range_rings.png`` — range rings and bearing ticks over a frame, with a colour bar
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from seaeye_calib.atomic import atomic_open, atomic_path
from seaeye_calib.camera_file import CameraFile, camera_to_dict, write_cameramodel
from seaeye_calib.errors import InputFileError
from seaeye_calib.products.bearing_model import BearingModel
from seaeye_calib.products.heatmap import Products

FORMATS = ("npz", "tiff", "csv", "cameramodel", "png")
RING_RANGES_M = (500.0, 1000.0, 2000.0, 3000.0, 5000.0, 10000.0)

CONVENTIONS = {
    "pixel": "(u, v): u right, v down, (0, 0) = centre of the top-left pixel; arrays indexed [v, u]",
    "range_m": "surface range (m) of the sea point seen by the pixel centre; NaN at/above the horizon "
               "and outside the lens's valid region",
    "range_near_m": "min range over the pixel's four corners (m); NaN where range_m is NaN",
    "range_far_m": "max range over the pixel's four corners (m); +inf where the footprint reaches the "
                   "horizon; NaN where range_m is NaN",
    "range_sigma_m": "1-sigma range uncertainty from the fit covariance (m); NaN where unknown",
    "bearing_deg": "relative bearing (deg), clockwise from the bow, in (-180, 180]",
    "attitude": "camera at its nominal attitude (ship level); per-frame pitch/roll are applied by `estimate`",
}


def write_npz(path, products: Products) -> None:
    with atomic_path(path) as tmp:
        np.savez(tmp, **products.arrays())


def write_tiff(path, image: np.ndarray) -> None:
    import cv2
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image, np.float32)):
            raise InputFileError(path, "OpenCV could not write the float32 TIFF")


def write_csv(path, image: np.ndarray) -> None:
    with atomic_open(path, "w") as f:
        np.savetxt(f, image, fmt="%.3f", delimiter=",")


def products_metadata(cf: CameraFile, products: Products, bearing_model: BearingModel | None,
                      files: list[str], model_name: str = "seaeye") -> dict:
    w, h = cf.camera.imagersize
    return {"format": "seaeye-products/1", "model": model_name, "shape": [h, w],
            "arrays": list(products.arrays()), "dtype": "float32",
            "units": {"range_m": "m", "range_near_m": "m", "range_far_m": "m", "range_sigma_m": "m",
                      "bearing_deg": "deg"},
            "conventions": CONVENTIONS, "notes": list(products.notes), "files": files,
            "bearing_model": None if bearing_model is None else bearing_model.to_dict(), "camera": camera_to_dict(cf)}


def write_range_rings_png(path, cf: CameraFile, products: Products, frame: np.ndarray | None) -> None:
    """Range rings (0.5, 1, 2, 3, 5, 10 km) and bearing ticks over ``frame`` (or the heatmap)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    w, h = cf.camera.imagersize
    rng = products.range_m
    fig, ax = plt.subplots(figsize=(10, 10 * h / w + 0.6), dpi=100)
    if frame is not None:
        ax.imshow(frame[..., ::-1] if frame.ndim == 3 else frame, cmap="gray", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
        alpha = 0.35
    else:
        alpha = 1.0
    finite = np.isfinite(rng)
    lo = max(float(np.nanmin(rng)) if finite.any() else 10.0, 1.0)
    hi = float(np.nanmax(rng)) if finite.any() else 1e4
    im = ax.imshow(np.where(finite, rng, np.nan), cmap="viridis_r", norm=LogNorm(lo, hi), alpha=alpha,
                   extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="nearest")
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    levels = [r for r in RING_RANGES_M if lo < r < hi]
    if levels:
        cs = ax.contour(uu, vv, np.where(finite, rng, np.inf), levels=levels, colors="white", linewidths=1.2)
        # a label overlapping a nearer ring's is left out (near the horizon the far rings crowd
        # into a few rows, and their labels overlapped): placed once to measure, then for good
        label = lambda r: f"{r / 1000:g} km"
        level_of = {label(r): r for r in levels}   # (clabel's texts do not say their level)
        trial = ax.clabel(cs, fmt=label, fontsize=9, inline=False)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        boxes = sorted(((level_of[t.get_text()], t.get_window_extent(renderer)) for t in trial), key=lambda x: x[0])
        for t in trial:
            t.remove()
        shown, taken = [], []
        for r, bb in boxes:   # nearest first
            if r not in shown and not any(bb.overlaps(k) for k in taken):
                shown.append(r)
                taken.append(bb)
        if shown:
            ax.clabel(cs, levels=shown, fmt=label, fontsize=9, inline=True)
        unlabelled = [r for r in levels if r not in shown]
        if unlabelled:
            ax.text(0.99, 0.01, "unlabelled rings (near the horizon): "
                    + ", ".join(f"{r / 1000:g}" for r in unlabelled) + " km", transform=ax.transAxes,
                    ha="right", va="bottom", color="white", fontsize=8)
    # bearing ticks: short marks every 10° along a row just below the horizon, labelled
    b = products.bearing_deg
    sea_rows = np.nonzero(finite.any(axis=1))[0]
    if sea_rows.size:
        row = int(min(sea_rows[0] + 0.1 * (h - sea_rows[0]), h - 1))
        br = b[row]
        for deg in np.arange(np.ceil(np.nanmin(br) / 10) * 10, np.nanmax(br) + 1e-9, 10.0):
            u_t = np.interp(deg, br, np.arange(w)) if np.all(np.diff(br) > 0) else None
            if u_t is None:
                continue
            ax.plot([u_t, u_t], [row - 8, row + 8], color="yellow", lw=1.5)
            # (a label at the frame's side is set inside it: centred, ±40° was cut in half)
            ha = "left" if u_t < 0.03 * w else "right" if u_t > 0.97 * w else "center"
            ax.text(u_t, row + 22, f"{deg:+.0f}°", color="yellow", ha=ha, fontsize=8)
    cb = fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01)
    cb.set_label("range (m)")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    c = cf.camera
    ax.set_title(f"range rings — h {float(c.height_m):.2f} m, pitch {np.degrees(float(c.pitch_rad)):.2f}°, "
                 f"roll {np.degrees(float(c.roll_rad)):.2f}°, yaw {np.degrees(float(c.yaw_rad)):.2f}°")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def read_frame(path) -> np.ndarray:
    """A frame for the range-rings picture, read as the runner reads frames (``horizon_io``: no
    OpenCV warning on stderr before the error) and made 8-bit BGR as its pictures are."""
    from seaeye_calib.vision.horizon_io import read_image, to_bgr8
    img, problem = read_image(Path(path))
    if img is None:
        raise InputFileError(path, problem)
    return to_bgr8(img)


def write_products(out_dir, cf: CameraFile, products: Products, bearing_model: BearingModel | None, *,
                   formats=("npz", "tiff", "csv", "cameramodel"), frame: np.ndarray | None = None,
                   model_name: str = "seaeye") -> list[Path]:
    """Write the chosen product files into ``out_dir``; returns the paths written (products.json last)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if "npz" in formats:
        write_npz(out / "range.npz", products)
        written.append(out / "range.npz")
    if "tiff" in formats:
        write_tiff(out / "range_m.tif", products.range_m)
        write_tiff(out / "bearing_deg.tif", products.bearing_deg)
        written += [out / "range_m.tif", out / "bearing_deg.tif"]
    if "csv" in formats:
        write_csv(out / "range_m.csv", products.range_m)
        written.append(out / "range_m.csv")
    if "cameramodel" in formats:
        write_cameramodel(out / "camera.cameramodel", cf)
        written.append(out / "camera.cameramodel")
    if "png" in formats:
        write_range_rings_png(out / "range_rings.png", cf, products, frame)
        written.append(out / "range_rings.png")
    meta = products_metadata(cf, products, bearing_model, [p.name for p in written], model_name)
    with atomic_open(out / "products.json", "w") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    written.append(out / "products.json")
    return written
