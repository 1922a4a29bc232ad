"""The oracle: the floor that no learned controller can beat.

It knows the true flip time of the coming shot: before the shot, :func:`search_flip_time`
simulates forks of it, each flipped at one candidate time and measured on the simulator's
true ball positions, and finds the time whose true launch line passes through the target.
The forks run with the nominal coil (no per-shot strength spread), so the oracle knows the
physics but not this shot's noise draw; the real shot then runs with the same physics noise
as every other controller's. Given that time it fires exactly, on the actuator's tick grid.

The forks are whatever ``outcome(t_flip) -> e (m)`` the caller builds: the evaluation runs
each through the same rig loop (see pipeline.control.evaluation), so that the oracle's flip
reaches the coil by the same path as every other controller's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pipeline.control.base import Controller, Decision
from pipeline.control.mpc import TICK_S

NS = 1e-9


def search_flip_time(
    outcome: Callable[[float], float],
    grid,
    tol_s: float = TICK_S,
    tol_m: float = 1e-5,
    max_iter: int = 40,
) -> float | None:
    """The first flip time whose true error ``outcome(t)`` (m) crosses zero.

    A coarse scan over the increasing flip times ``grid`` brackets the first sign change
    (e_d need not be monotone over the whole window, and a flip that gives no launch line,
    NaN, breaks a bracket); the Illinois variant of regula falsi then narrows it until the
    bracket is under ``tol_s`` or |e| under ``tol_m``: each evaluation is a whole simulated
    shot, so the few steps of a superlinear method matter. None when no flip in the grid's
    span reaches the aim."""
    grid = np.asarray(grid, float)
    if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0):
        raise ValueError("the flip-time grid must be 1-D, increasing, with at least 2 times")
    a, fa = None, math.nan
    for t in grid:
        f = outcome(float(t))
        if not math.isfinite(f):
            a, fa = None, math.nan
            continue
        if abs(f) <= tol_m:
            return float(t)
        if a is not None and fa * f < 0:
            b, fb = float(t), f
            break
        a, fa = float(t), f
    else:
        return None
    side = 0
    for _ in range(max_iter):
        if b - a <= tol_s:
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not a < c < b:
            c = 0.5 * (a + b)
        fc = outcome(c)
        if not math.isfinite(fc):
            return None
        if abs(fc) <= tol_m:
            return c
        if fa * fc < 0:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5  # Illinois: the end that stays put loses weight
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)


class FixedTimeController(Controller):
    """Fires once at a known simulation time ``t_flip`` (s), on the actuator's tick grid.

    A decision on frame k fires ``lead_frames`` edges later plus its delay (rig.loop), so
    frame k takes the flip when t_flip lies in [t_k + lead T, t_k + (lead + 1) T). Frame
    timestamps are simulation time in ns (``time_of`` converts otherwise). A frame too late
    for ``t_flip`` fires at its earliest instant: the moment has passed, the nearest is now.
    """

    def __init__(
        self,
        t_flip: float | None,
        output: str = "left",
        hold_s: float = 0.3,
        tick_s: float = TICK_S,
        lead_frames: int = 1,
        time_of: Callable[[int], float] = lambda t_ns: t_ns * NS,
    ):
        self.t_flip, self.output, self.hold_s = t_flip, output, hold_s
        self.lead_frames = int(lead_frames)
        self.tick_s, self.time_of = tick_s, time_of
        self.fired = False

    def reset(self) -> None:
        self.fired = False

    def decide(
        self, t_ns: int, frame: int, state: np.ndarray | None, period_s: float
    ) -> Decision | None:
        if self.fired or self.t_flip is None:
            return None
        delay = self.t_flip - self.time_of(t_ns) - self.lead_frames * period_s
        if delay >= period_s:
            return None  # a later frame's
        ticks = max(0, int(math.floor(delay / self.tick_s + 0.5)))
        ticks = min(ticks, int(math.ceil(period_s / self.tick_s)) - 1)
        self.fired = True
        why = "oracle" if delay >= 0 else f"oracle: {-delay * 1e6:.0f} us late"
        return Decision(True, self.output, ticks * self.tick_s, self.hold_s, 0.0, why)


class OracleController(FixedTimeController):
    """:class:`FixedTimeController` at the flip time found by :func:`search_flip_time`.

    ``plan(outcome, grid)`` is called before each shot with that shot's forks."""

    def __init__(self, **kw):
        super().__init__(None, **kw)
        self.forks = 0

    def plan(self, outcome: Callable[[float], float], grid) -> float | None:
        """Find and remember the coming shot's flip time; returns it (None: no hit possible)."""

        def counted(t: float) -> float:
            self.forks += 1
            return outcome(t)

        self.t_flip = search_flip_time(counted, grid, self.tick_s)
        self.fired = False
        return self.t_flip
