"""The controller interface the rig loop calls once per camera frame.

The loop hands the controller the Kalman state m = [x, xdot, xddot, y, ydot, yddot] (eq 4.10's
order, playfield frame, SI) filtered up to the frame's timestamp; the controller answers
whether to fire, which output, and the delay after that frame's capture instant (the thesis'
synchroniser, Figure 5.6). SAC answers only delay 0; A-SAC any delay within the frame period.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Decision:
    """What to do at this frame. ``latency_us`` is the time the decision itself took."""

    fire: bool
    output: str = "left"
    delay_s: float = 0.0  # after the frame's capture instant; 0 <= delay < frame period
    hold_s: float = 0.3  # how long the button stays pressed
    latency_us: float = 0.0
    reason: str = ""  # why not (or extra facts), for the decision log


class Controller(ABC):
    """Decides per frame; stateful over one shot, :meth:`reset` between shots."""

    @abstractmethod
    def reset(self) -> None:
        """Forget the previous shot (called before each new ball)."""

    @abstractmethod
    def decide(
        self, t_ns: int, frame: int, state: np.ndarray | None, period_s: float
    ) -> Decision | None:
        """The decision at frame ``frame`` captured at ``t_ns``; ``state`` is None while the
        ball is not tracked. None means nothing to do (not even a logged refusal)."""
