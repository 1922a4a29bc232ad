"""Closed-form Deming regression: the launch line x = beta1 * y + beta0 of eq 5.5.

The launch positions carry measurement noise in both coordinates, so ordinary least squares
(noise in the response only) is biased towards a flat line; Deming regression [thesis ref
64] allows for errors in both. ``delta`` is the ratio of the error variances,
var(errors of the response x) / var(errors of the regressor y); 1 (the default, equal noise
in x and y as from the tracker) makes it the orthogonal (total least squares) fit.
scipy.odr would do this iteratively but is deprecated (see NOTES.md); the closed form is exact.
"""

from __future__ import annotations

import math

import numpy as np


def deming(q, r, delta: float = 1.0) -> tuple[float, float]:
    """Slope b and intercept a of the Deming line r = b * q + a through points (q, r).

    ``delta`` = var(errors in r) / var(errors in q), > 0. Returns ``(inf, nan)`` when the
    points lie on a line q = const (no finite slope). Raises ValueError for fewer than two
    distinct points, mismatched lengths, non-finite values or a bad ``delta``.
    """
    q = np.asarray(q, float).ravel()
    r = np.asarray(r, float).ravel()
    if q.shape != r.shape:
        raise ValueError(f"deming: q and r must have the same length, got {q.size} and {r.size}")
    if not (math.isfinite(delta) and delta > 0):
        raise ValueError(f"deming: delta must be a finite number > 0, got {delta}")
    if q.size < 2:
        raise ValueError(f"deming: need at least 2 points, got {q.size}")
    if not (np.isfinite(q).all() and np.isfinite(r).all()):
        raise ValueError("deming: points must be finite (drop NaN frames before fitting)")
    # Exactly rounded sums (math.fsum), not BLAS dot products: a dot product's summation
    # order depends on the CPU's kernel, and the labels must be the same on every machine.
    qm, rm = math.fsum(q) / q.size, math.fsum(r) / r.size
    dq, dr = q - qm, r - rm
    sqq, srr, sqr = math.fsum(dq * dq), math.fsum(dr * dr), math.fsum(dq * dr)
    if sqq == 0.0 and srr == 0.0:
        raise ValueError("deming: all points coincide; a line needs two distinct points")
    # The slope is the root of  sqr b^2 + (delta sqq - srr) b - delta sqr = 0  that
    # minimises the weighted residuals; each branch avoids the cancellation of the other.
    big = srr - delta * sqq
    disc = math.sqrt(big * big + 4.0 * delta * sqr * sqr)
    if big >= 0.0:
        if sqr == 0.0:
            return math.inf, math.nan  # spread only in r: the line is q = const
        b = (big + disc) / (2.0 * sqr)
    else:
        b = 2.0 * delta * sqr / (disc - big)
    return b, rm - b * qm


def launch_line(x, y, delta: float = 1.0) -> tuple[float, float]:
    """(beta1, beta0) of eq 5.5, x = beta1 * y + beta0, fitted to launch positions (m).

    ``delta`` = var(x errors) / var(y errors). beta1 is inf for a launch parallel to the
    x axis (y constant), which eq 5.5 cannot represent.
    """
    return deming(y, x, delta)
