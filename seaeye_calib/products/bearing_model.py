"""A compact bearing model: relative bearing as a rational function of the pixel, with its max error.

For systems that want a formula instead of a W×H map. With normalised pixel coordinates
x = (u − cx) / W and y = (v − cy) / H (cx, cy: the lens's principal point),

    bearing_deg(u, v) = degrees(atan2(P(x, y), Q(x, y))),
    P = Σ_k p_k x^{i_k} y^{j_k}  (i + j ≤ degree),   Q = 1 + Σ_k q_k x^{i_k} y^{j_k}  (1 ≤ i + j ≤ degree).

Why rational: for a pinhole camera pitched by θ, tan(bearing) = x' / (cos θ − y' sin θ) exactly, a
ratio of polynomials; lens distortion adds smooth polynomial corrections. A plain polynomial of
the bearing needs far more terms for the same error (degree 7: 0.3° on the thesis camera, against
0.001° for this form). Fitted by linear least squares on P − tan(b)·(Q − 1) = tan(b) over the pixels
that see the sea (where a bearing is used with a range). The degree is the smallest, up to
``max_degree``, whose maximum error over those pixels is within ``tolerance_deg``; the model states
that maximum error (and the RMS), measured on every such pixel, so a user knows what the formula
costs against the map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _exponents(degree, *, constant=True):
    return tuple((i, t - i) for t in range(0 if constant else 1, degree + 1) for i in range(t, -1, -1))


def _monomials(x, y, exps):
    return np.stack([x ** i * y ** j for i, j in exps], axis=-1)


def _poly(x, y, exps, coef):
    """Σ c_k x^i y^j, accumulated from cached powers (no (N, K) matrix: fast on whole images)."""
    deg = max((i + j for i, j in exps), default=0)
    xp, yp = [np.ones_like(x)], [np.ones_like(y)]
    for _ in range(deg):
        xp.append(xp[-1] * x)
        yp.append(yp[-1] * y)
    out = np.zeros_like(x)
    for (i, j), c in zip(exps, coef):
        out += c * (xp[i] * yp[j])
    return out


def _poly_grid(xs, ys, exps, coef):
    """Σ c_k x^i y^j on the grid ys × xs (H×W): Σ_j y^j A_j(x), one matrix product.

    On a whole image x depends only on the column and y only on the row, so the polynomial is a
    (H, d+1) @ (d+1, W) product: ~50× fewer operations than evaluating every pixel's monomials.
    """
    deg = max((i + j for i, j in exps), default=0)
    X = np.vander(xs, deg + 1, increasing=True)  # (W, d+1)
    Y = np.vander(ys, deg + 1, increasing=True)  # (H, d+1)
    C = np.zeros((deg + 1, deg + 1))
    for (i, j), c in zip(exps, coef):
        C[j, i] += c
    return Y @ (C @ X.T)


@dataclass(frozen=True)
class BearingModel:
    degree: int
    p: tuple[float, ...]   # coefficients of P, exponents _exponents(degree)
    q: tuple[float, ...]   # coefficients of Q − 1, exponents _exponents(degree, constant=False)
    cx: float
    cy: float
    width: int
    height: int
    max_error_deg: float
    rms_error_deg: float

    def __call__(self, u, v):
        """Bearing (deg) at pixels u, v (arrays broadcast)."""
        x = (np.asarray(u, float) - self.cx) / self.width
        y = (np.asarray(v, float) - self.cy) / self.height
        P = _poly(x, y, _exponents(self.degree), self.p)
        Q = 1.0 + _poly(x, y, _exponents(self.degree, constant=False), self.q)
        return np.degrees(np.arctan2(P, Q))

    def on_grid(self) -> np.ndarray:
        """Bearing (deg) at every pixel of the W×H image (same values as ``self(u, v)``)."""
        xs = (np.arange(self.width, dtype=float) - self.cx) / self.width
        ys = (np.arange(self.height, dtype=float) - self.cy) / self.height
        P = _poly_grid(xs, ys, _exponents(self.degree), self.p)
        Q = 1.0 + _poly_grid(xs, ys, _exponents(self.degree, constant=False), self.q)
        return np.degrees(np.arctan2(P, Q))

    def to_dict(self) -> dict:
        return {"kind": "rational2d",
                "formula": "bearing_deg = degrees(atan2(P, Q)); x = (u - cx) / width, y = (v - cy) / height; "
                           "P = sum_k p[k] * x**i_k * y**j_k over p_exponents; "
                           "Q = 1 + sum_k q[k] * x**i_k * y**j_k over q_exponents",
                "degree": self.degree, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height,
                "p_exponents": [list(e) for e in _exponents(self.degree)], "p": list(self.p),
                "q_exponents": [list(e) for e in _exponents(self.degree, constant=False)], "q": list(self.q),
                "max_error_deg": self.max_error_deg, "rms_error_deg": self.rms_error_deg,
                "fitted_over": "pixels below the horizon (that see the sea)"}

    @staticmethod
    def from_dict(d: dict) -> "BearingModel":
        return BearingModel(degree=int(d["degree"]), p=tuple(float(c) for c in d["p"]),
                            q=tuple(float(c) for c in d["q"]), cx=float(d["cx"]), cy=float(d["cy"]),
                            width=int(d["width"]), height=int(d["height"]),
                            max_error_deg=float(d["max_error_deg"]), rms_error_deg=float(d["rms_error_deg"]))


def fit_bearing_model(bearing_deg: np.ndarray, mask: np.ndarray, cx: float, cy: float, *,
                      tolerance_deg: float = 0.01, max_degree: int = 7, max_samples: int = 6_000,
                      seed: int = 0) -> BearingModel:
    """Fit the rational model to ``bearing_deg`` (H×W) over ``mask`` (True = use the pixel).

    The fit uses at most ``max_samples`` pixels (a seeded random subset); the error is measured over
    every masked pixel, which also exposes a pole of Q inside the field (such a degree is not chosen).
    """
    h, w = bearing_deg.shape
    vv, uu = np.nonzero(mask & np.isfinite(bearing_deg) & (np.abs(bearing_deg) < 89.0))
    if uu.size < 100:
        raise ValueError("too few sea pixels to fit a bearing model")
    b_all = bearing_deg[vv, uu].astype(float)
    x_all, y_all = (uu - cx) / w, (vv - cy) / h
    rng = np.random.default_rng(seed)
    pick = rng.choice(uu.size, size=min(max_samples, uu.size), replace=False)
    # the degree is chosen on a check sample (every pixel would cost seconds per degree at 1080p);
    # the chosen model's stated errors are then measured on every sea pixel
    check = rng.choice(uu.size, size=min(4 * max_samples, uu.size), replace=False)
    t = np.tan(np.radians(b_all[pick]))

    def errors(model, idx):
        return np.abs(model(uu[idx], vv[idx]) - b_all[idx])

    best, best_err = None, np.inf
    for degree in range(1, max_degree + 1):
        ep, eq = _exponents(degree), _exponents(degree, constant=False)
        A = np.concatenate([_monomials(x_all[pick], y_all[pick], ep),
                            -t[:, None] * _monomials(x_all[pick], y_all[pick], eq)], axis=1)
        coef, *_ = np.linalg.lstsq(A, t, rcond=None)
        model = BearingModel(degree=degree, p=tuple(float(c) for c in coef[:len(ep)]),
                             q=tuple(float(c) for c in coef[len(ep):]), cx=float(cx), cy=float(cy),
                             width=int(w), height=int(h), max_error_deg=0.0, rms_error_deg=0.0)
        e = float(errors(model, check).max())
        if e < best_err:
            best, best_err = model, e
        if e <= tolerance_deg:
            break
    err = np.abs(best.on_grid()[vv, uu] - b_all)
    return BearingModel(**{**best.__dict__, "max_error_deg": float(err.max()),
                           "rms_error_deg": float(np.sqrt(np.mean(err ** 2)))})
