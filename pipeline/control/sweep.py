"""The collection mode's controller (thesis 5.1.2): flip when the ball reaches a distance
along the bat, swept over the bat from shot to shot.

:class:`SweepController` fires when the ball, predicted by the Kalman state with the
rolling-phase model (eqs 5.1-5.4), reaches a given distance along the flipper, at the exact
sub-frame instant (a delay after the next frame edge, Figure 5.6). Sweeping that distance
systematically over the bat (:func:`sweep_positions`) gives the even spread of shots over
the shot region the thesis collected.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pipeline.control.base import Controller, Decision
from pipeline.control.mpc import in_polygon
from pipeline.playfield import Playfield


def bat_axis(pf: Playfield, side: str = "left") -> tuple[tuple[float, float], tuple[float, float]]:
    """(pivot, unit vector along the bat at rest): the axis distances along the flipper use."""
    f = pf.flippers[side]
    a = math.radians(f.rest_deg)
    return tuple(f.pivot), (math.cos(a), math.sin(a))


def along_bat(pf: Playfield, xy, side: str = "left") -> float:
    """Distance of ``xy`` along the bat at rest from its pivot, m (the shot position)."""
    (px, py), (ux, uy) = bat_axis(pf, side)
    return (xy[0] - px) * ux + (xy[1] - py) * uy


def bat_reach(pf: Playfield, side: str = "left") -> float:
    """How far along the bat (m, from the pivot) the ball's centre can be and still touch
    it: the bat's length, its rounded tip and the ball's radius."""
    bat = pf.flippers[side]
    return bat.length + bat.tip_radius + pf.ball.radius


def check_on_bat(pf: Playfield, position: float, what: str) -> float:
    """``position`` (m along the left bat), or a ValueError naming ``what`` and the range
    the ball can be flipped from."""
    reach = bat_reach(pf)
    if not (math.isfinite(position) and 0.0 <= position <= reach):
        raise ValueError(
            f"{what} {position:g} m is off the bat: the left flipper of {pf.name} reaches "
            f"{reach:g} m from its pivot (allowed: 0 to {reach:g})"
        )
    return position


def sweep_positions(n: int, lo: float, hi: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` shot positions spread evenly over [lo, hi): one in each of n equal strata, at a
    random place inside it, in random order (a systematic sweep without a visible order)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not hi > lo:
        raise ValueError(f"the sweep range [{lo}, {hi}) is empty")
    strata = rng.permutation(n)
    return lo + (hi - lo) * (strata + rng.uniform(0.0, 1.0, n)) / n


class SweepController(Controller):
    """Fires ``side``'s flipper once, when the ball reaches ``target_m`` along the bat.

    Per frame, with the ball inside the playfield's control region and rolling along the
    bat, it solves s(t) = target_m for the first crossing with the constant-acceleration
    model of the Kalman state (eqs 5.1-5.2 projected on the bat's axis); a crossing inside
    the window the next frame edge opens (``lead_frames`` periods to one period more) fires
    with the matching delay. A crossing that is already too close fires at the next edge
    (reason ``late``); a ball already past the target fires at once (``passed``).
    """

    def __init__(
        self,
        pf: Playfield,
        target_m: float,
        side: str = "left",
        hold_s: float = 0.3,
        lead_frames: int = 1,
        min_speed: float = 0.02,
    ):
        self.pf = pf
        self.target_m = float(target_m)
        self.side = side
        self.hold_s = float(hold_s)
        self.lead_frames = int(lead_frames)
        self.min_speed = float(min_speed)
        (self.px, self.py), (self.ux, self.uy) = bat_axis(pf, side)
        self.region = pf.control_region.get(side)
        if not self.region:
            raise ValueError(f"playfield '{pf.name}' has no control_region for '{side}'")
        self.reset()

    def reset(self) -> None:
        self.done = False

    def decide(self, t_ns, frame, state, period_s) -> Decision | None:
        if self.done or state is None:
            return None
        t0 = time.perf_counter_ns()
        x, xd, xdd, y, yd, ydd = (float(v) for v in state)
        if not in_polygon(x, y, self.region):
            return None
        s0 = (x - self.px) * self.ux + (y - self.py) * self.uy
        sv = xd * self.ux + yd * self.uy
        sa = xdd * self.ux + ydd * self.uy
        lo = self.lead_frames * period_s
        if s0 >= self.target_m:
            return self._fire(0.0, "passed", t0)
        if sv < self.min_speed:
            return None  # not rolling towards the target (yet)
        tau = _first_crossing(0.5 * sa, sv, s0 - self.target_m)
        if tau is None or tau >= lo + period_s:
            return None
        if tau < lo:
            return self._fire(0.0, "late", t0)
        # The delay must stay inside the frame period, so never round it up to the period.
        return self._fire(min(tau - lo, math.nextafter(period_s, 0.0)), "on_target", t0)

    def _fire(self, delay: float, reason: str, t0: int) -> Decision:
        self.done = True
        us = (time.perf_counter_ns() - t0) * 1e-3
        return Decision(True, self.side, delay, self.hold_s, us, reason)


def _first_crossing(a: float, b: float, c: float) -> float | None:
    """Smallest t >= 0 with a t^2 + b t + c = 0 (c < 0: not yet there), or None."""
    if abs(a) < 1e-12:
        return -c / b if b > 0 else None
    disc = b * b - 4 * a * c
    if disc < 0:
        return None  # decelerates before reaching it
    r = math.sqrt(disc)
    roots = sorted(((-b - r) / (2 * a), (-b + r) / (2 * a)))
    for t in roots:
        if t >= 0:
            return t
    return None
