"""A global pixel correction of the camera guess, estimated from the matches themselves.

A datasheet INIT camera (field of view, no distortion) predicts waterline pixels tens of pixels
from where a real lens puts them — on the thesis-SD simulation 19 px median — errors no per-frame
attitude can absorb, since they grow with the distance from the image centre. ``match`` is not the
calibration, but it needs predictions good enough to associate. So after a first, cautious pass it
fits, over all frames at once, the radial-and-scale map

    q' = c + S (q − c) (1 + k₁ ρ² + k₂ ρ⁴),    S = diag(s_x, s_y),  ρ = |q − c| / f

(c the principal point and f the focal length of the guess) jointly with each frame's attitude
increment, by Gauss–Newton with a Schur complement (per-frame 3×3 blocks), weighted by the
predictions' pixel covariances and trimmed at the association gate; and the association is rerun
with it. On that simulation it leaves 0.7 px median, 1.3 px p95. With a fitted camera it stays near
identity. It only moves predictions: matches.csv keeps the AIS range and bearing and the detected
pixel; ``pred_u``/``pred_v`` are the corrected predictions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Correction:
    cx: float
    cy: float
    f: float
    sx: float = 1.0
    sy: float = 1.0
    k1: float = 0.0
    k2: float = 0.0

    @staticmethod
    def identity(camera) -> "Correction":
        intr = np.asarray(camera.intrinsics, float)
        return Correction(float(intr[2]), float(intr[3]), float(0.5 * (intr[0] + intr[1])))

    def with_params(self, p) -> "Correction":
        return Correction(self.cx, self.cy, self.f, float(p[0]), float(p[1]), float(p[2]), float(p[3]))

    @property
    def params(self) -> np.ndarray:
        return np.array([self.sx, self.sy, self.k1, self.k2])

    def _parts(self, q):
        d = q - np.array([self.cx, self.cy])
        rho2 = (d ** 2).sum(-1) / self.f ** 2
        h = 1.0 + self.k1 * rho2 + self.k2 * rho2 ** 2
        return d, rho2, h

    def apply(self, q: np.ndarray) -> np.ndarray:
        """Corrected pixels (..., 2)."""
        d, _, h = self._parts(q)
        return np.array([self.cx, self.cy]) + np.array([self.sx, self.sy]) * d * h[..., None]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂q'/∂q (..., 2, 2)."""
        d, rho2, h = self._parts(q)
        dh = (self.k1 + 2.0 * self.k2 * rho2)[..., None] * 2.0 * d / self.f ** 2     # ∂h/∂d (..., 2)
        inner = h[..., None, None] * np.eye(2) + d[..., :, None] * dh[..., None, :]
        return np.array([self.sx, self.sy])[:, None] * inner

    def param_jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂q'/∂(s_x, s_y, k₁, k₂) (..., 2, 4)."""
        d, rho2, h = self._parts(q)
        out = np.zeros(q.shape[:-1] + (2, 4))
        out[..., 0, 0] = d[..., 0] * h
        out[..., 1, 1] = d[..., 1] * h
        s = np.array([self.sx, self.sy])
        out[..., :, 2] = s * d * rho2[..., None]
        out[..., :, 3] = s * d * (rho2 ** 2)[..., None]
        return out

    def describe(self) -> str:
        return (f"s_x {self.sx:.4f}, s_y {self.sy:.4f}, k1 {self.k1:+.4f}, k2 {self.k2:+.4f} "
                f"(about c = ({self.cx:.1f}, {self.cy:.1f}), f = {self.f:.1f} px)")


def fit_correction(corr: Correction, matches, *, sigma_schedule=(2.0,), prior_sigma=(0.3, 0.3, 0.5, 0.5),
                   theta_prior_rad=None, gate_chi2: float = 13.8, iterations: int = 6):
    """Gauss–Newton fit of the correction and per-frame attitude increments, robust by annealing.

    ``matches``: per frame a tuple (q_raw (n, 2), J_raw (n, 2, 3), C (n, 2, 2), d (n, 2)) — raw
    (uncorrected) predictions linearised at the frame's current attitude, their attitude Jacobians,
    their pixel covariance without the model term, and the matched detections. Each σ of
    ``sigma_schedule`` (the model term, px, decreasing) is a stage: weights (C + σ² I)⁻¹, matches
    whose d² exceeds ``gate_chi2`` set aside, re-solved — so that a minority of wrong matches from a
    cautious first association cannot pull the fit. ``theta_prior_rad``: σ of the attitude increments.
    Returns (correction, list of per-frame Δθ (3,), number of matches kept at the last stage).
    """
    theta_prior_rad = np.asarray(theta_prior_rad if theta_prior_rad is not None else np.radians([3.0, 5.0, 2.0]))
    Pg = np.diag(1.0 / np.asarray(prior_sigma, float) ** 2)
    g0 = np.array([1.0, 1.0, 0.0, 0.0])
    Pt = np.diag(1.0 / theta_prior_rad ** 2)
    dth = [np.zeros(3) for _ in matches]
    keep = [np.ones(len(m[0]), bool) for m in matches]
    c = corr
    for sigma in sigma_schedule:
        Ws = [np.linalg.inv(C + sigma ** 2 * np.eye(2)) if len(C) else C for (_, _, C, _) in matches]
        for it in range(iterations):
            U = Pg.copy()
            bg = -Pg @ (c.params - g0)
            blocks = []
            for k, (q, J, _C, d) in enumerate(matches):
                if len(q) == 0:
                    blocks.append(None)
                    continue
                W = Ws[k]
                qk = q + np.einsum("nij,j->ni", J, dth[k])
                r = d - c.apply(qk)
                e2 = np.einsum("ni,nij,nj->n", r, W, r)
                keep[k] = e2 <= gate_chi2
                Jt = np.einsum("nij,njk->nik", c.jacobian(qk), J)      # (n, 2, 3)
                Jg = c.param_jacobian(qk)                              # (n, 2, 4)
                w = W * keep[k][:, None, None]
                V = np.einsum("nki,nkl,nlj->ij", Jt, w, Jt) + Pt
                bt = np.einsum("nki,nkl,nl->i", Jt, w, r) - Pt @ dth[k]
                Wtg = np.einsum("nki,nkl,nlj->ij", Jt, w, Jg)
                U += np.einsum("nki,nkl,nlj->ij", Jg, w, Jg)
                bg += np.einsum("nki,nkl,nl->i", Jg, w, r)
                blocks.append((V, bt, Wtg))
            S, rhs = U.copy(), bg.copy()
            for blk in blocks:
                if blk is None:
                    continue
                V, bt, Wtg = blk
                Vi = np.linalg.inv(V)
                S -= Wtg.T @ Vi @ Wtg
                rhs -= Wtg.T @ Vi @ bt
            dg = np.linalg.solve(S, rhs)
            c = c.with_params(c.params + dg)
            for k, blk in enumerate(blocks):
                if blk is not None:
                    V, bt, Wtg = blk
                    dth[k] = dth[k] + np.linalg.solve(V, bt - Wtg @ dg)
            if np.max(np.abs(dg)) < 1e-7:
                break
    return c, dth, int(sum(int(x.sum()) for x in keep))
