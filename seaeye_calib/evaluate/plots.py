"""evaluate's figures (matplotlib, Agg), each written atomically as PNG.

* ``rel_error_by_band.png`` — |relative range error| per band: box = quartiles, whiskers = 10th and
  90th percentiles, line = median, triangle = mean, count under each band; the ±0.3 / ±1 px floors
  of the camera at the band's median range as short horizontal marks.
* ``range_error_vs_range.png`` — signed relative range error against true range (log x), with the
  near (−) and far (+) sides of the ±1 px and ±0.3 px floors drawn at the floor bearing, and the
  horizon distance.
* ``bearing_error_vs_u.png`` — bearing error against the detection's image column u, coloured by
  true range.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from seaeye_calib.atomic import atomic_path
from seaeye_calib.evaluate.associate import MATCHED
from seaeye_calib.evaluate.metrics import Metrics, wrap_deg

PLOT_FILES = ("rel_error_by_band.png", "range_error_vs_range.png", "bearing_error_vs_u.png")


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def _band_name(lo: float, hi: float) -> str:
    if not math.isfinite(hi):
        return f"{lo / 1000:g}+ km"
    return f"{lo / 1000:g}–{hi / 1000:g} km"


def _title(what: str, label: str | None) -> str:
    return f"{label}: {what}" if label else what


def _matched_arrays(metrics: Metrics):
    rows = []
    for p in metrics.pairs:
        if p.status != MATCHED:
            continue
        d, t = p.detection, p.truth
        rows.append((t.range_m, (d.range_m - t.range_m) / t.range_m, d.u,
                     float(wrap_deg(d.rel_bearing_deg - t.rel_bearing_deg)), t.rel_bearing_deg))
    a = np.asarray(rows, float).reshape(-1, 5)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4]


def plot_rel_error_by_band(metrics: Metrics, path, *, label=None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from seaeye_calib.evaluate.metrics import band_index
    s, e, _, _, _ = _matched_arrays(metrics)
    bands = [(b.range_min_m, b.range_max_m) for b in metrics.bands]
    groups = [[] for _ in bands]
    for si, ei in zip(s, e):
        i = band_index(si, bands)
        if i is not None and math.isfinite(ei):
            groups[i].append(abs(ei) * 100)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    pos = np.arange(1, len(bands) + 1)
    have = [i for i, g in enumerate(groups) if g]
    if have:
        ax.boxplot([groups[i] for i in have], positions=pos[have], whis=(10, 90), showfliers=False, showmeans=True,
                   widths=0.55, medianprops={"color": "C0", "lw": 2},
                   meanprops={"marker": "^", "markerfacecolor": "C1", "markeredgecolor": "C1", "markersize": 6})
    ymax = max([np.percentile(g, 90) for g in groups if g] + [1.0]) * 1.35
    styles = {0.3: ("tab:orange", "±0.3 px floor"), 1.0: ("tab:red", "±1 px floor")}
    shown = set()
    for i, b in enumerate(metrics.bands):
        for f in b.floors:
            col, name = styles.get(f.dv_px, ("tab:gray", f"±{f.dv_px:g} px floor"))
            y = f.abs_rel_error * 100
            if not (y <= ymax):  # off the scale, or unbounded (one step up reaches the horizon)
                text = "∞" if not math.isfinite(y) else f"{y:.0f}%"
                ax.annotate(f"{text}↑", (pos[i] + (0.2 if f.dv_px >= 1 else -0.2), ymax * 0.97), color=col,
                            ha="center", va="top", fontsize=8)
                continue
            ax.hlines(y, pos[i] - 0.33, pos[i] + 0.33, colors=col, linestyles="--", lw=1.5,
                      label=None if name in shown else name)
            shown.add(name)
    ax.set_xticks(pos, [f"{_band_name(lo, hi)}\nn={len(g)}" for (lo, hi), g in zip(bands, groups)])
    ax.set_xlim(0.4, len(bands) + 0.6)
    ax.set_ylim(0, ymax)
    ax.set_ylabel("|relative range error| (%)")
    ax.set_xlabel("true range band")
    ax.grid(True, axis="y", alpha=0.3)
    if shown:
        ax.legend(loc="upper left", fontsize=8)
    ax.set_title(_title("range error by band (box: quartiles, whiskers: 10–90 %, ▲ mean)", label), fontsize=10)
    return _save(fig, Path(path))


def plot_range_error_vs_range(metrics: Metrics, path, *, camera=None, label=None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s, e, _, _, _ = _matched_arrays(metrics)
    ok = np.isfinite(e) & (s > 0)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if ok.any():
        ax.scatter(s[ok], e[ok] * 100, s=8, alpha=0.6, color="C0", label=f"matched detections (n={ok.sum()})")
    lo = max(50.0, 0.5 * float(s[ok].min())) if ok.any() else 100.0
    hi = 2.0 * float(s[ok].max()) if ok.any() else 20000.0
    if camera is not None:
        from seaeye_calib.evaluate.floor import floor_relative_error
        from seaeye_calib.geometry.camera import horizon_distance_m
        sh = float(horizon_distance_m(camera))
        hi = max(hi, 1.05 * sh) if ok.any() else 1.05 * sh
        grid = np.geomspace(lo, sh * 0.9999, 300)
        b = metrics.floor_bearing_deg if metrics.floor_bearing_deg is not None else float(np.rad2deg(camera.yaw_rad))
        for dv, col in ((1.0, "tab:red"), (0.3, "tab:orange")):
            near, far = floor_relative_error(camera, grid, b, dv, sides=True)
            far = np.where(np.isfinite(far), far, np.nan)
            ax.plot(grid, far * 100, color=col, lw=1.2, label=f"±{dv:g} px floor (bearing {b:.1f}°)")
            ax.plot(grid, near * 100, color=col, lw=1.2)
        ax.axvline(sh, color="k", lw=0.8, ls=":", label=f"horizon {sh / 1000:.1f} km")
    if ok.any():
        q = np.percentile(np.abs(e[ok]) * 100, 98)
        ylim = max(5.0, 1.5 * q)
    else:
        ylim = 50.0
    ax.set_ylim(-ylim, ylim)
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    for b in metrics.bands[1:]:
        ax.axvline(b.range_min_m, color="0.8", lw=0.6, zorder=0)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("true range (m)")
    ax.set_ylabel("relative range error (%)")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(_title("range error against true range", label), fontsize=10)
    return _save(fig, Path(path))


def plot_bearing_error_vs_u(metrics: Metrics, path, *, camera=None, label=None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    s, _, u, be, _ = _matched_arrays(metrics)
    ok = np.isfinite(be) & np.isfinite(u)
    fig, ax = plt.subplots(figsize=(8, 4))
    if ok.any():
        sc = ax.scatter(u[ok], be[ok], c=s[ok], s=10, cmap="viridis",
                        norm=LogNorm(vmin=max(1.0, s[ok].min()), vmax=max(s[ok].max(), s[ok].min() * 1.01, 2.0)))
        fig.colorbar(sc, ax=ax, label="true range (m)")
        lim = max(0.5, 1.3 * float(np.percentile(np.abs(be[ok]), 98)))
        ax.set_ylim(-lim, lim)
    if camera is not None:
        ax.set_xlim(-0.5, camera.imagersize[0] - 0.5)
    ax.axhline(0, color="k", lw=0.5)
    mae = metrics.bearing_mae_deg
    ax.set_xlabel("image column u (px)")
    ax.set_ylabel("bearing error (°)")
    ax.grid(True, alpha=0.3)
    ax.set_title(_title("bearing error against image column" + (f" (MAE {mae:.3f}°)" if mae is not None else ""),
                        label), fontsize=10)
    return _save(fig, Path(path))


def write_plots(out_dir: str | os.PathLike, metrics: Metrics, *, camera=None, label: str | None = None) -> list[Path]:
    """Write the three figures (module docstring) into ``out_dir``; returns their paths."""
    from seaeye_calib.evaluate.floor import as_camera
    camera = as_camera(camera)
    out = Path(out_dir)
    label = label if label is not None else metrics.label
    return [plot_rel_error_by_band(metrics, out / PLOT_FILES[0], label=label),
            plot_range_error_vs_range(metrics, out / PLOT_FILES[1], camera=camera, label=label),
            plot_bearing_error_vs_u(metrics, out / PLOT_FILES[2], camera=camera, label=label)]
