"""The calibration report: one self-contained HTML page (plots embedded as PNG) for a person.

Sections: the parameters with σ and change from INIT; residuals by kind against image position
and against range; the fitted horizon over a few frames; range rings on a frame; range σ against
distance; the rejected AIS points and why. How to read it: docs/report.md.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

import numpy as np

from seaeye_calib.atomic import atomic_open
from seaeye_calib.camera_file import CameraFile
from seaeye_calib.fit.observations import Observations
from seaeye_calib.fit.solve import FitResult
from seaeye_calib.geometry.camera import Camera


def _png(fig) -> str:
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _residual_plots(result: FitResult, obs: Observations, cam: Camera) -> list[tuple[str, str]]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = []
    w, h = cam.imagersize
    if len(obs.h_frame):
        fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
        ax[0].scatter(obs.h_q[:, 0], result.horizon_residual_px, s=3, alpha=0.5)
        ax[0].set_xlabel("u (px)")
        ax[0].set_ylabel("horizon residual (px)")
        ax[0].axhline(0, color="k", lw=0.5)
        ax[1].hist(result.horizon_residual_px, bins=60)
        ax[1].set_xlabel("horizon residual (px)")
        out.append(("Horizon residuals against image column, and their distribution", _png(fig)))
    if len(obs.a_frame):
        r = result.ais_residual_px
        good = ~result.ais_outlier
        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        # (angles="xy" draws in data coordinates: on the inverted v axis a +v residual points down
        # as it should; negated it was drawn upwards)
        ax[0].quiver(obs.a_q[good, 0], obs.a_q[good, 1], r[good, 0], r[good, 1], angles="xy", scale_units="xy",
                     scale=0.05, width=0.003)
        ax[0].scatter(obs.a_q[~good, 0], obs.a_q[~good, 1], c="r", marker="x", label="rejected")
        ax[0].set_xlim(0, w)
        ax[0].set_ylim(h, 0)
        ax[0].set_title("AIS residuals (arrows ×20)")
        ax[0].legend(loc="lower right")
        ax[1].semilogx(obs.a_range_m[good], r[good, 1], ".", label="v")
        ax[1].semilogx(obs.a_range_m[good], r[good, 0], ".", label="u")
        ax[1].set_xlabel("AIS range (m)")
        ax[1].set_ylabel("projected − detected (px)")
        ax[1].legend()
        out.append(("AIS residuals against image position and against range", _png(fig)))
    return out


def _sigma_plot(cf: CameraFile) -> tuple[str, str] | None:
    import matplotlib.pyplot as plt
    import jax.numpy as jnp
    from seaeye_calib.geometry import pixel_to_range_bearing
    from seaeye_calib.products import range_bearing_sigma
    cam = cf.camera
    w, h = cam.imagersize
    cx = float(cam.intrinsics[2])
    q = jnp.stack([jnp.full(h * 4, cx), jnp.linspace(0, h - 1, h * 4)], -1)
    s, _ = pixel_to_range_bearing(cam, q)
    sig, _ = range_bearing_sigma(cam, cf.covariance, q)
    s, sig = np.asarray(s), np.asarray(sig)
    ok = np.isfinite(s) & np.isfinite(sig)
    if ok.sum() < 2:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.loglog(s[ok], sig[ok] / s[ok] * 100)
    ax.set_xlabel("range (m), centre column")
    ax.set_ylabel("range σ (% of range)")
    ax.grid(True, which="both", alpha=0.3)
    return "Range uncertainty from the fit covariance, along the centre column", _png(fig)


def _horizon_overlays(result: FitResult, obs: Observations, dataset: Path | None, n: int = 3):
    import cv2
    import matplotlib.pyplot as plt
    import jax.numpy as jnp
    from seaeye_calib.geometry import horizon_v_at_u
    out = []
    if dataset is None or not len(obs.h_frame):
        return out
    frames = np.unique(obs.h_frame)
    for i in frames[np.round(np.linspace(0, len(frames) - 1, min(n, len(frames)))).astype(int)]:
        img = cv2.imread(str(dataset / obs.frames[i]), cv2.IMREAD_COLOR)
        if img is None:
            continue
        w = img.shape[1]
        u = np.linspace(0, w - 1, 200)
        v = np.asarray(horizon_v_at_u(result.camera, jnp.asarray(u), result.attitude_rad[i, 0], result.attitude_rad[i, 1]))
        pts = obs.h_q[obs.h_frame == i]
        fig, ax = plt.subplots(figsize=(7, 7 * img.shape[0] / w))
        ax.imshow(img[..., ::-1])
        ax.plot(u, v, "y-", lw=1, label="fitted horizon")
        ax.plot(pts[:, 0], pts[:, 1], "c.", ms=3, label="observed")
        ax.legend(loc="lower right")
        ax.set_title(f"{obs.frames[i]}: ship pitch {math.degrees(result.attitude_rad[i, 0]):+.3f}°, "
                     f"roll {math.degrees(result.attitude_rad[i, 1]):+.3f}°")
        out.append((f"Fitted horizon on {html.escape(obs.frames[i])}", _png(fig)))
    return out


def write_report(out_dir, cf: CameraFile, result: FitResult, *, dataset: Path | None = None) -> Path:
    """Write ``out_dir/report.html`` (and range_rings.png beside it); returns the HTML path."""
    obs = result.obs
    from seaeye_calib.products import compute_products
    from seaeye_calib.products.writers import write_range_rings_png
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fit = cf.fit
    rows = "".join(
        f"<tr><td>{p['name']}</td><td>{p['value']:.6g}</td><td>{p['sigma']:.3g}</td><td>{p['unit']}</td>"
        f"<td>{p['init']:.6g}</td><td>{p['change']:+.4g}</td></tr>" for p in fit["parameters"])
    res = fit["residuals"]
    kinds = "".join(f"<tr><td>{k}</td><td>{v['count']}</td><td>{v.get('rms_px') or float('nan'):.3f}</td>"
                    f"<td>{v['outliers']}</td></tr>" for k, v in res.items() if isinstance(v, dict))
    rej = "".join(f"<tr><td>{html.escape(r['frame'])}</td><td>{r['mmsi']}</td><td>{r['range_m']:.0f}</td>"
                  f"<td>{html.escape(r['reason'])}</td></tr>" for r in fit["ais_rejected"]) or \
        "<tr><td colspan=4>none</td></tr>"
    figs = _residual_plots(result, obs, cf.camera)
    sp = _sigma_plot(cf)
    if sp:
        figs.append(sp)
    figs += _horizon_overlays(result, obs, dataset)
    frame = None
    if dataset is not None and obs.frames:
        import cv2
        frame = cv2.imread(str(dataset / obs.frames[0]), cv2.IMREAD_COLOR)
    rings = out / "range_rings.png"
    write_range_rings_png(rings, cf, compute_products(cf.camera, None), frame)
    # embedded like every other picture (the page is self-contained; the file stays beside it)
    rings_src = "data:image/png;base64," + base64.b64encode(rings.read_bytes()).decode()
    body = "".join(f"<h3>{t}</h3><img src='{src}'>" for t, src in figs)
    corr = "".join(f"<li>{c['a']} ↔ {c['b']}: {c['correlation']:+.3f}</li>" for c in fit["strong_correlations"]) \
        or "<li>none above 0.9</li>"
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>seaeye calibration report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}td,th{{padding:2px 10px;text-align:right}}
table{{border-collapse:collapse}}tr:nth-child(even){{background:#f2f2f2}}img{{max-width:100%}}</style></head><body>
<h1>Calibration report</h1>
<p>√(χ²/dof) {math.sqrt(res['chi2'] / max(res['dof'], 1)):.3f} (1 = residuals as large as their stated σ; the
covariance is scaled by it when it is above 1: residual scale {res['residual_scale']:.3f}), χ² {res['chi2']:.1f} for
{res['dof']} degrees of freedom, condition number {res['condition_number']:.3g}.</p>
<h2>Parameters</h2><table><tr><th>name</th><th>value</th><th>σ</th><th>unit</th><th>INIT</th><th>change</th></tr>{rows}</table>
<h2>Strong correlations</h2><ul>{corr}</ul>
<h2>Residuals by kind</h2><table><tr><th>kind</th><th>points</th><th>rms (px)</th><th>rejected</th></tr>{kinds}</table>
<h2>Rejected AIS points</h2><table><tr><th>frame</th><th>MMSI</th><th>range (m)</th><th>why</th></tr>{rej}</table>
<h2>Plots</h2>{body}
<h3>Range rings</h3><img src="{rings_src}">
</body></html>"""
    path = out / "report.html"
    with atomic_open(path, "w") as f:
        f.write(page)
    return path
