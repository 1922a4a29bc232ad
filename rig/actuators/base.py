"""The one actuator interface with a simulated, an emulated (simavr) and a serial backend.

Times are given relative to camera frames, as the thesis' hardware synchroniser does
(Figure 5.6): the camera's frame pulse latches a timestamp in the microcontroller, and an
actuation is scheduled at that edge plus a delay, so the host's own latency never moves a shot.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

OUTPUTS = ("left", "right", "start")


class ActuatorError(RuntimeError):
    """The actuator refused a command or stopped answering; the message says which and why."""


class Actuator(ABC):
    """Presses outputs ``left``, ``right`` (flippers) and ``start`` (plunger / start button).

    Every backend releases all outputs on :meth:`close`, which is idempotent and is called
    on ``with`` exit, so that a crash or Ctrl-C never leaves a coil powered.
    """

    @abstractmethod
    def fire(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        """Press ``output`` at the sync edge of camera frame ``frame`` plus ``delay_s``, for
        ``hold_s`` seconds. A frame whose edge has already passed by more than the delay is
        refused (ActuatorError), never fired late."""

    @abstractmethod
    def press(self, output: str, hold_s: float | None = None) -> None:
        """Press ``output`` now, for ``hold_s`` seconds or until released (None)."""

    @abstractmethod
    def release(self, output: str | None = None) -> None:
        """Release ``output`` now, or every output when None."""

    @abstractmethod
    def cancel(self, output: str | None = None) -> None:
        """Drop pending scheduled fires of ``output`` (all outputs when None)."""

    def heartbeat(self) -> None:  # noqa: B027 - backends without a watchdog need nothing
        """Tell the actuator the host is alive (the firmware releases all after a silence)."""

    def status(self) -> dict:
        """Backend facts: version, limits, counters."""
        return {}

    @abstractmethod
    def close(self) -> None:
        """Release every output and free the backend; safe to call twice."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
