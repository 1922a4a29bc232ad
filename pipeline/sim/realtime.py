"""Running a game against a clock: in step with the wall clock, or as fast as the CPU allows.

The game's clock only moves in whole physics steps (:meth:`PinballGame.advance`). A real-time
loop owes the game ``elapsed wall time x speed`` of simulation on every tick; it pays that in
whole steps and carries the remainder to the next tick, so over many ticks the simulation
keeps exactly in step with the wall clock however the frame times jitter.

The clock is injected (any callable returning seconds) so that tests drive it by hand and
never depend on how fast a shared machine happens to be.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pipeline.sim.events import Event
from pipeline.sim.game import PinballGame

Clock = Callable[[], float]
Policy = Callable[[PinballGame], None]

# Round-off guard: 0.003 / 0.001 is 2.9999999999999996 in floating point, which is 3 steps.
_STEP_EPS = 1e-9


class RealTimeRunner:
    """Advances ``game`` in step with ``clock`` times ``speed``.

    ``speed`` is simulated seconds per wall-clock second (2.0 runs the table twice as fast
    as life). ``max_lag_s`` caps the wall time one tick may owe: after a stall (a window being
    dragged, a debugger, a swapped-out process) the simulation slows down for a moment
    instead of jumping ahead by seconds the player never saw.
    """

    def __init__(
        self,
        game: PinballGame,
        speed: float = 1.0,
        clock: Clock = time.perf_counter,
        max_lag_s: float = 0.25,
    ):
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.game = game
        self.speed = float(speed)
        self.clock = clock
        self.max_lag_s = float(max_lag_s)
        self.steps = 0  # physics steps this runner has advanced, over all games
        self.dropped_s = 0.0  # wall time given up to the max_lag_s cap
        self._owed = 0.0  # simulated seconds owed to the game, less than one step after a tick
        self._last: float | None = None

    @property
    def sim_time(self) -> float:
        """Simulated seconds this runner has advanced (the game's own clock restarts with
        every new game; this one does not)."""
        return self.steps * self.game.dt

    def sync(self) -> None:
        """Take the current clock reading as the reference: time before it is not owed.

        Call it after a pause so that the pause is not simulated on the next tick.
        """
        self._last = self.clock()
        self._owed = 0.0

    def tick(self, limit_s: float | None = None) -> list[Event]:
        """Advance the game by the wall time elapsed since the last tick times ``speed``.

        The advance is a whole number of physics steps; the remainder is carried over.
        ``limit_s`` bounds this tick's advance in simulated seconds (to stop exactly at a
        deadline). The first tick only starts the clock. Returns the events that happened.
        """
        now = self.clock()
        if self._last is None:
            self._last = now
            return []
        elapsed = now - self._last
        self._last = now
        if elapsed > self.max_lag_s:
            self.dropped_s += elapsed - self.max_lag_s
            elapsed = self.max_lag_s
        self._owed += max(0.0, elapsed) * self.speed
        dt = self.game.dt
        n = int(self._owed / dt + _STEP_EPS)
        if limit_s is not None:
            n = min(n, max(0, int(limit_s / dt + _STEP_EPS)))
        self._owed = max(0.0, self._owed - n * dt)
        if n == 0:
            return []
        self.steps += n
        return self.game.advance(n * dt)


@dataclass
class HeadlessRun:
    """What :func:`run_headless` did: the events, and how much simulated and wall time."""

    events: list[Event] = field(default_factory=list)
    steps: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0
    decisions: int = 0

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


def run_headless(
    game: PinballGame,
    seconds: float,
    policy: Policy | None = None,
    decision_hz: float = 50.0,
    stop_on_game_over: bool = True,
    clock: Clock = time.perf_counter,
) -> HeadlessRun:
    """Run ``game`` for ``seconds`` of simulated time as fast as the CPU allows.

    ``policy(game)`` is called every ``1 / decision_hz`` simulated seconds, before the
    physics runs on, and works the controls (flippers, plunger) itself. The run ends early
    when the game is over, unless ``stop_on_game_over`` is False. ``clock`` only measures
    the wall time spent; it never paces the run.
    """
    dt = game.dt
    per_decision = max(1, int(round(1.0 / (decision_hz * dt))))
    total = int(seconds / dt + _STEP_EPS)
    run = HeadlessRun()
    t0 = clock()
    while run.steps < total:
        if stop_on_game_over and game.game_over:
            break
        # Read the game's own log rather than advance()'s return: the policy's presses and
        # plunges are events too, and they happen between advances.
        mark = len(game.events)
        if policy is not None:
            policy(game)
            run.decisions += 1
        n = min(per_decision, total - run.steps)
        game.advance(n * dt)
        run.events += game.events[mark:]
        run.steps += n
    run.wall_s = clock() - t0
    run.sim_s = run.steps * dt
    return run
