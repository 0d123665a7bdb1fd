"""Gated optimal assignment of predictions to detections (``scipy.optimize.linear_sum_assignment``).

d²_ij = (d_j − q_i)ᵀ W_i (d_j − q_i) with W_i the inverse pixel covariance of prediction i
(``associate.py``). Pairs beyond the gate are forbidden; leaving a candidate or a detection
unmatched costs the gate, so a poor pair is never forced; an assigned pair that a near-equal
alternative pairing could replace is reported as ambiguous instead (see ``assign``).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

BIG = 1e12


def quad_form(e, W):
    """eᵀ W e over the last axis of e (..., 2), W (n, 2, 2) broadcast on e's axis −3 … (n, M)."""
    e0, e1 = e[..., 0], e[..., 1]
    return W[:, 0, 0, None] * e0 * e0 + 2.0 * W[:, 0, 1, None] * e0 * e1 + W[:, 1, 1, None] * e1 * e1


def d2_matrix(q, W, det):
    """(N, M) Mahalanobis distances; BIG where the prediction is NaN."""
    e = det[None, :, :] - q[:, None, :]
    with np.errstate(invalid="ignore"):
        d2 = quad_form(e, W)
    d2[~np.isfinite(d2)] = BIG
    return d2


def _squared_up(d2, gate):
    """The (n + m) × (m + n) cost of the gated problem: pairs within ``gate`` at their d², every
    candidate and detection also "unassigned" at cost ``gate``."""
    n, m = d2.shape
    cost = np.full((n + m, m + n), BIG)
    cost[:n, :m] = np.where(d2 <= gate, d2, BIG)
    cost[np.arange(n), m + np.arange(n)] = gate     # candidate i unmatched
    cost[n + np.arange(m), np.arange(m)] = gate     # detection j unmatched
    cost[n:, m:] = 0.0
    return cost


def gated_pairs(d2, gate) -> list[tuple[int, int]]:
    """The (i, j) of the optimal gated assignment: minimum Σ d² with leaving a candidate or a
    detection unmatched costing ``gate`` (``linear_sum_assignment`` on the squared-up problem)."""
    n, m = d2.shape
    if n == 0 or m == 0:
        return []
    cost = _squared_up(d2, gate)
    rows, cols = linear_sum_assignment(cost)
    return [(int(i), int(j)) for i, j in zip(rows, cols) if i < n and j < m and cost[i, j] < BIG]


def assign(d2, gate, margin):
    """Optimal gated assignment (``gated_pairs``); returns (pairs, ambiguous).

    An assigned pair (i, j) is *ambiguous* when forbidding it yields an assignment less than
    ``margin`` worse in which i or j is paired with something else (not merely left unmatched).
    """
    n, m = d2.shape
    if n == 0 or m == 0:
        return [], []
    cost = _squared_up(d2, gate)
    rows, cols = linear_sum_assignment(cost)
    total = cost[rows, cols].sum()
    chosen = [(int(i), int(j)) for i, j in zip(rows, cols) if i < n and j < m and cost[i, j] < BIG]
    pairs, amb = [], []
    for i, j in chosen:
        alt = cost.copy()
        alt[i, j] = BIG
        r2, c2 = linear_sum_assignment(alt)
        worse = alt[r2, c2].sum() - total
        partner_i = next((int(c) for r, c in zip(r2, c2) if r == i), m)
        partner_j = next((int(r) for r, c in zip(r2, c2) if c == j), n)
        if worse < margin and (partner_i < m or partner_j < n):
            amb.append((i, j))
        else:
            pairs.append((i, j, float(d2[i, j])))
    return pairs, amb
