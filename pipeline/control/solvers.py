"""Solvers for the flip delay dt* with e_d(t + dt*) = 0 (eq 5.15, thesis 5.2.2).

Both search one window [lo, hi) of delays after the current state, normally the next frame
period, and return the delay of the first sign change of e_d in it, or None when e_d does not
change sign there (the ball reaches the aim later, or has passed it). A root exactly at ``hi``
belongs to the next frame's window, so that one crossing is found by one frame only.

- :func:`sampling`: e_d at N evenly spaced delays in ONE batched predictor call, then linear
  interpolation inside the first bracket; exact for a locally linear e_d.
- :func:`secant`: the iterative solver, one predictor call per step; safeguarded by the
  bracket (a step that leaves it bisects instead), so it converges on any continuous e_d.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from pipeline.control.engine import TrajectoryPredictionEngine

DEFAULT_SAMPLES = 20


class Root(NamedTuple):
    """A solver's answer: ``delay`` (s) of the first root in the window or None, and e_d at
    the window's start (m), which tells the controller on which side of the aim it is now."""

    delay: float | None
    e_lo: float


def _check_window(lo: float, hi: float) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo >= 0):
        raise ValueError(f"delay window must satisfy 0 <= lo < hi, got [{lo}, {hi})")


@functools.lru_cache(maxsize=64)
def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    # The same window every frame: build it once (linspace alone costs ~10 us).
    g = np.linspace(lo, hi, n)
    g.flags.writeable = False
    return g


def sampling(
    engine: TrajectoryPredictionEngine,
    m: np.ndarray,
    lo: float,
    hi: float,
    n: int = DEFAULT_SAMPLES,
) -> Root:
    """The sampling solver: first root of e_d over [lo, hi) from ``n`` samples (n >= 2)."""
    _check_window(lo, hi)
    if n < 2:
        raise ValueError(f"the sampling solver needs n >= 2 samples, got {n}")
    d = _grid(lo, hi, n)
    e = engine.errors(m, d)
    if not math.isfinite(float(e.sum())):  # NaN or inf anywhere (cheaper than isfinite.all)
        return Root(None, math.nan)
    s = np.sign(e)
    # Indices k with the bracket [d_k, d_k+1] holding a root (a zero sample counts once).
    k = np.flatnonzero((s[:-1] * s[1:] < 0) | (s[:-1] == 0))
    if k.size == 0:
        return Root(None, float(e[0]))
    k = int(k[0])
    e0, e1 = e[k], e[k + 1]
    root = d[k] if e0 == 0 else d[k] + (d[k + 1] - d[k]) * e0 / (e0 - e1)
    return Root(float(root) if root < hi else None, float(e[0]))


def secant(
    engine: TrajectoryPredictionEngine,
    m: np.ndarray,
    lo: float,
    hi: float,
    tol_s: float = 0.1e-6,
    max_iter: int = 30,
) -> Root:
    """The iterative (secant) solver on [lo, hi): no delay unless e_d changes sign in it."""
    _check_window(lo, hi)
    a, b = lo, hi
    fa, fb = engine.error(m, a), engine.error(m, b)
    if not (math.isfinite(fa) and math.isfinite(fb)):
        return Root(None, fa)
    e_lo = fa
    if fa == 0:
        return Root(a, e_lo)
    if fa * fb >= 0:
        # No crossing inside (a secant step would extrapolate out of the window), or one
        # exactly at hi, which is the next frame's.
        return Root(None, e_lo)
    x0, f0, x1, f1 = a, fa, b, fb
    for _ in range(max_iter):
        x2 = x1 - f1 * (x1 - x0) / (f1 - f0) if f1 != f0 else 0.5 * (a + b)
        if not a < x2 < b:
            x2 = 0.5 * (a + b)  # the secant left the bracket: bisect instead
        f2 = engine.error(m, x2)
        if f2 == 0 or b - a < tol_s:
            break
        if fa * f2 < 0:  # keep the bracket [a, b] around the root
            b, fb = x2, f2
        else:
            a, fa = x2, f2
        x0, f0, x1, f1 = x1, f1, x2, f2
        if abs(x1 - x0) < tol_s:
            break
    return Root(float(x2) if x2 < hi else None, e_lo)


SOLVERS = {"sampling": sampling, "secant": secant}
