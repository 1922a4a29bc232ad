"""The rolling-shot scenario (RSS, thesis 5.1.1) and the collection sweep (thesis 5.1.2).

A shot starts with the ball released at the upper, middle or lower drop point of the left
ramp (the ramp's small seeded spread around each), or cradled on the held-up left flipper,
which is then let down; either way the ball rolls onto the left flipper and along it, and
the controller fires. The start names are :data:`pipeline.shots.schema.STARTS`.

A shot ends, with a reason, when the ball drains, leaves the camera's view (a ramp entrance
takes it off the playfield), the launch is over (``after_flip_s`` of track after the flip:
enough for the launch phase and its first collision), or after ``timeout_s``.

:class:`SweepController` is the collection mode's controller: it fires when the ball,
predicted by the Kalman state with the rolling-phase model (eqs 5.1-5.4), reaches a given
distance along the flipper, at the exact sub-frame instant (a delay after the next frame
edge, Figure 5.6). Sweeping that distance systematically over the bat
(:func:`sweep_positions`) gives the even spread of shots over the shot region the thesis
collected.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from pipeline.control.base import Controller, Decision
from pipeline.playfield import Playfield
from pipeline.shots.schema import STARTS
from pipeline.sim import events as ev
from pipeline.sim.game import PinballGame

# Start name -> ramp drop point (None: cradled on the flipper).
DROP_POINTS = {
    "ramp_upper": "left.upper",
    "ramp_middle": "left.middle",
    "ramp_lower": "left.lower",
    "cradled": None,
}
assert tuple(DROP_POINTS) == STARTS
END_REASONS = ("drain", "out_of_view", "launch_over", "timeout")


@dataclass(frozen=True)
class ScenarioParams:
    """How a shot starts and ends."""

    side: str = "left"
    drop_spread_m: float | None = None  # None: the ramp's own spread (playfield file)
    cradle_settle_s: float = 0.6  # ball settling in the held-up flipper's cradle
    after_flip_s: float = 0.4  # track kept after the flip: the launch and its first hit
    timeout_s: float = 4.0  # a shot that never ends otherwise (ball at rest, no flip)

    def __post_init__(self):
        if self.side != "left":
            raise ValueError(f"the rolling-shot scenario uses the left flipper, not {self.side}")
        if not self.after_flip_s > 0 or not self.timeout_s > 0:
            raise ValueError("after_flip_s and timeout_s must be > 0")


def start_shot(game: PinballGame, start: str, params: ScenarioParams | None = None) -> tuple:
    """Put the ball at ``start`` (one of STARTS) in ``game``; returns where it was placed.

    A cradled start holds the flipper up until the ball rests in the cradle, then lets the
    flipper down, so that the ball rolls along the bat as from the ramp.
    """
    p = params or ScenarioParams()
    if start not in DROP_POINTS:
        raise ValueError(f"unknown start '{start}'; allowed: {list(STARTS)}")
    point = DROP_POINTS[start]
    if point is None:
        pos = game.cradle(p.side, settle_s=p.cradle_settle_s)
        game.release(p.side)
        return pos
    return game.drop(point, spread=p.drop_spread_m)


class ShotEnd:
    """Decides per frame whether the shot in ``game`` is over (simulator truth: drains and
    ramps are game events; the camera's view is the frame's truth)."""

    def __init__(self, game: PinballGame, params: ScenarioParams | None = None):
        self.game = game
        self.p = params or ScenarioParams()
        self.t0 = game.t
        self.mark = len(game.events)
        self.flip_t: float | None = None

    def flipped(self, t: float) -> None:
        """The flip reached the coil at simulation time ``t``."""
        if self.flip_t is None:
            self.flip_t = t

    def reason(self, t: float, visible: bool) -> str | None:
        """Why the shot is over at frame time ``t`` (None: it goes on)."""
        for e in self.game.events[self.mark :]:
            if e.kind == ev.DRAIN:
                return "drain"
            if e.kind == ev.RAMP_ENTER:
                return "out_of_view"
        self.mark = len(self.game.events)
        if not self.game.ball_in_play:
            return "drain"
        if not visible:
            return "out_of_view"
        if self.flip_t is not None and t >= self.flip_t + self.p.after_flip_s - 1e-9:
            return "launch_over"
        if t - self.t0 >= self.p.timeout_s - 1e-9:
            return "timeout"
        return None


def in_polygon(xy, poly) -> bool:
    """True when point ``xy`` lies inside polygon ``poly`` (even-odd rule)."""
    x, y = xy
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def bat_axis(pf: Playfield, side: str = "left") -> tuple[tuple[float, float], tuple[float, float]]:
    """(pivot, unit vector along the bat at rest): the axis distances along the flipper use."""
    f = pf.flippers[side]
    a = math.radians(f.rest_deg)
    return tuple(f.pivot), (math.cos(a), math.sin(a))


def along_bat(pf: Playfield, xy, side: str = "left") -> float:
    """Distance of ``xy`` along the bat at rest from its pivot, m (the shot position)."""
    (px, py), (ux, uy) = bat_axis(pf, side)
    return (xy[0] - px) * ux + (xy[1] - py) * uy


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
        if not in_polygon((x, y), self.region):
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
