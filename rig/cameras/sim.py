"""Simulated cameras: frames of a running simulator, and a paced replay of stored frames.

:class:`SimCamera` is the overhead camera over a :class:`~pipeline.sim.game.PinballGame`. It
owns the simulation clock in the lockstep runner: each :meth:`SimCamera.grab` sends frame
k's sync pulse to the actuator (as the real camera's GPIO line does), lets the actuator run
the game to the frame's instant (applying any press scheduled before it), and captures.
Frame instants are exact (frame k at t0 + k / rate_hz), as a real camera's are, while the
game's clock moves in physics steps (1 ms by default): the game runs to the last step at or
before the edge, and the truth of a truth-only frame is carried forward from there to the
edge with the ball's velocity (a fraction of a millisecond: well under a pixel). A rendered
frame shows the game at that step; pick a rate whose period is a whole number of steps
(e.g. 125 or 100 Hz at 1 ms) to make rendered edges exact too.

Two capture paths: ``renderer`` (an object with ``capture(game) -> Frame``, the synthetic
overhead camera of :mod:`pipeline.camera.synthetic`) renders pixels for the tracker; without
one the frame is truth-only (an empty image, no pixels rendered), for the truth-plus-noise
perception path.

:class:`ReplayCamera` hands out pre-rendered frames at a fixed rate against the wall clock,
for the threaded runner's benchmark and tests.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from pipeline.camera.frame import Frame, FrameTruth
from pipeline.sim.game import SIDES, PinballGame
from rig.actuators.sim import SimActuator

EMPTY_IMAGE = np.zeros((0, 0, 3), np.uint8)  # a truth-only frame carries no pixels
NS_PER_S = 1_000_000_000


def truth_of(
    game: PinballGame,
    view: tuple[float, float, float, float] | None = None,
    ahead_s: float = 0.0,
) -> FrameTruth:
    """The game's state as a :class:`FrameTruth`, the ball carried ``ahead_s`` seconds past
    the game's clock at its velocity; ``view`` (x0, x1, y0, y1) is the part of the playfield
    the camera sees (None: the whole cabinet)."""
    x, y, vx, vy = game.ball_state()
    in_play = game.ball_in_play and math.isfinite(x)
    if in_play and ahead_s:
        x, y = x + vx * ahead_s, y + vy * ahead_s
    if view is None:
        tb = game.pf.table
        view = (tb.x_min, tb.x_max, tb.y_min, tb.y_max)
    visible = in_play and view[0] <= x <= view[1] and view[2] <= y <= view[3]
    return FrameTruth(
        ball_visible=bool(visible),
        ball_xy=(x, y) if in_play else None,
        ball_uv=None,
        ball_velocity=(vx, vy) if in_play else None,
        flippers_up={s: game.flipper_up(s) for s in SIDES},
        flipper_angles={s: game.flipper_angle(s) for s in SIDES},
    )


class SimCamera:
    """Frames of ``game`` at ``rate_hz``, synchronised with ``actuator``.

    ``renderer`` renders pixels (``capture(game) -> Frame`` with truth); None gives
    truth-only frames. ``view`` limits where a truth-only camera sees the ball (x0, x1, y0,
    y1 in metres; None: the cabinet). ``first_counter`` is the frame counter of the first
    frame (a real camera's counter does not start at 0).
    """

    def __init__(
        self,
        game: PinballGame,
        actuator: SimActuator,
        rate_hz: float = 118.0,
        renderer=None,
        view: tuple[float, float, float, float] | None = None,
        first_counter: int = 0,
    ):
        if not 0 < rate_hz <= 1.0 / game.dt:
            raise ValueError(
                f"rate_hz = {rate_hz} must lie in (0, {1.0 / game.dt:g}] Hz: a frame every "
                "physics step at most"
            )
        if actuator.game is not game:
            raise ValueError("the actuator drives another game than the camera films")
        self.game = game
        self.actuator = actuator
        self.rate_hz = float(rate_hz)
        self.renderer = renderer
        self.view = view
        self.counter = int(first_counter)
        self._k = 0  # frames since the start
        self._t0_ns = round(game.t * NS_PER_S)  # the first edge is now
        self.last: Frame | None = None  # the frame grabbed last

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def next_edge_s(self) -> float:
        """Simulation time of the next frame's sync edge (a whole number of ns, as the
        frame's timestamp)."""
        return self.next_edge_ns() / NS_PER_S

    def next_edge_ns(self) -> int:
        return self._t0_ns + round(self._k * NS_PER_S / self.rate_hz)

    def grab(self) -> Frame:
        """Run the game to the next frame instant and capture it."""
        t_ns = self.next_edge_ns()
        t = t_ns / NS_PER_S
        if self.game.t > t + 1e-9:
            raise RuntimeError(
                f"the game ({self.game.t:.4f} s) ran past the camera's next frame ({t:.4f} s): "
                "only the camera may advance a filmed game"
            )
        self.actuator.sync(self.counter, t)
        self.actuator.advance_to(t)
        if self.renderer is not None:
            frame = self.renderer.capture(self.game)
            frame = dataclasses.replace(frame, t_ns=t_ns, counter=self.counter)
        else:
            truth = truth_of(self.game, self.view, t - self.game.t)
            frame = Frame(EMPTY_IMAGE, t_ns, self.counter, truth)
        self.counter += 1
        self._k += 1
        self.last = frame
        return frame

    def close(self) -> None:
        """Nothing to free; here for the camera-backend interface."""


class ReplayCamera:
    """Replays ``frames`` (cycled) at ``rate_hz`` against ``clock``, as a free-running camera:
    frame k is due at start + k / rate_hz, and ``grab`` blocks until it is due.

    Counters and timestamps are rewritten (counter k, t_ns of its due time), so a slow
    consumer sees real gaps. ``count`` bounds the stream (None: endless until :meth:`close`).
    """

    def __init__(
        self,
        frames: Sequence[Frame],
        rate_hz: float,
        count: int | None = None,
        clock: Callable[[], int] = time.perf_counter_ns,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if not frames:
            raise ValueError("ReplayCamera needs at least one frame")
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.frames = list(frames)
        self.rate_hz = float(rate_hz)
        self.count = count
        self.clock = clock
        self.sleep = sleep
        self.k = 0
        self._start: int | None = None
        self._closed = threading.Event()

    def grab(self) -> Frame | None:
        """The next frame when it is due; None at the end of the stream or after close."""
        if self._closed.is_set() or (self.count is not None and self.k >= self.count):
            return None
        if self._start is None:
            self._start = self.clock()
        due = self._start + round(self.k * NS_PER_S / self.rate_hz)
        # Sleep most of the wait, then spin on sleep(0): sleep() alone overshoots by ~0.1 ms,
        # and sleep(0) hands the GIL to the processing thread while spinning.
        while (left := due - self.clock()) > 0:
            self.sleep((left - 200_000) / NS_PER_S if left > 300_000 else 0.0)
        src = self.frames[self.k % len(self.frames)]
        frame = dataclasses.replace(src, t_ns=due, counter=self.k)
        self.k += 1
        return frame

    def close(self) -> None:
        self._closed.set()
