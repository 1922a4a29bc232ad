"""Game events with simulation timestamps, as the simulator reports them."""

from __future__ import annotations

from dataclasses import dataclass

# Event kinds. Contacts are reported for every element the ball starts touching.
CONTACT = "contact"
TARGET_HIT = "target_hit"
RAMP_ENTER = "ramp_enter"
RAMP_EXIT = "ramp_exit"
KICK = "kick"
FLIPPER = "flipper"  # detail: pressed | released | eos | up | rest
FLIPPER_HIT = "flipper_hit"  # a rising bat meets the ball (or is pressed under it)
PLUNGER = "plunger"  # detail: pull | release
DRAIN = "drain"
BALL_START = "ball_start"
GAME_OVER = "game_over"
SCORE = "score"

KINDS = (
    CONTACT,
    TARGET_HIT,
    RAMP_ENTER,
    RAMP_EXIT,
    KICK,
    FLIPPER,
    FLIPPER_HIT,
    PLUNGER,
    DRAIN,
    BALL_START,
    GAME_OVER,
    SCORE,
)


@dataclass(frozen=True, slots=True)
class Event:
    """One thing that happened at simulation time ``t`` (s) to ``element``.

    ``value`` carries the kind's number: the normal speed for contacts and hits (m/s), the
    points for score events, the launch speed for kicks and plunges.
    """

    t: float
    kind: str
    element: str
    value: float = 0.0
    detail: str = ""

    def as_dict(self) -> dict:
        return {
            "t": self.t,
            "kind": self.kind,
            "element": self.element,
            "value": self.value,
            "detail": self.detail,
        }
