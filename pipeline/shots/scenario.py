"""The rolling-shot scenario (RSS, thesis 5.1.1) and the collection sweep (thesis 5.1.2).

A shot starts with the ball released at the upper, middle or lower drop point of the left
ramp (the ramp's small seeded spread around each), or cradled on the held-up left flipper,
which is then let down; either way the ball rolls onto the left flipper and along it, and
the controller fires. The start names are :data:`pipeline.shots.schema.STARTS`.

A shot ends, with a reason, when the ball drains, leaves the camera's view (a ramp entrance
takes it off the playfield), the launch is over (``after_flip_s`` of track after the flip:
enough for the launch phase and its first collision), or after ``timeout_s``.

The collection mode's controller, which flips at swept distances along the bat, is
:mod:`pipeline.control.sweep`.
"""

from __future__ import annotations

from dataclasses import dataclass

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
