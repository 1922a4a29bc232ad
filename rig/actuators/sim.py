"""The simulated actuator: presses the simulator's buttons as the thesis' synchroniser does.

The camera's sync pulse of frame k reaches the actuator as :meth:`SimActuator.sync`; a fire
for frame k is scheduled at that edge plus the delay, quantised to the firmware's Timer1
tick of 0.5 us (clk/8 at 16 MHz), never sooner after the edge than the firmware's minimum
delay (``min_delay_s``, :data:`rig.protocol.MIN_DELAY_S`: a delay of 0 fires 40 us after
the edge, as through the firmware), with an optional timing jitter (uniform in +-``jitter_s``,
seeded; the firmware's input capture latches an edge within one tick, so one tick is the
realistic figure). A fire for a frame whose edge has not come yet waits for that edge.

The game's clock moves in whole physics steps (1 ms by default), but a fire lands between
two steps. The press is applied at the start of the step that contains the fire instant,
with the coil's ramp timed from the exact instant and the first step's drive scaled by the
part of that step after the instant: the angular impulse the bat receives is then that of a
press at the exact instant, to first order, so a shot's outcome moves continuously with its
fire time (A-SAC's sub-frame delays are not rounded away to the physics grid).

Time only moves through :meth:`advance_to`, which the simulated camera calls before every
frame; everything scheduled before that instant happens in the game in time order.

Limits are the firmware's, read from ``firmware/src/config.h`` (:mod:`rig.limits`), and
applied as the firmware applies them: a hold outside [min hold, the longest any command may
ask] is refused, a hold over the output's longest press is cut to it (counted in
``clamped``), a press without a hold lasts that longest press, a delay over the longest
delay or a frame too far ahead is refused. The host-silence timeout is reported as the
firmware's; a simulated link is never silent (as the emulated host, which pings on its own),
so it never expires here.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from pipeline.sim.game import PinballGame
from rig.actuators.base import OUTPUTS, Actuator, ActuatorError
from rig.limits import FIRMWARE, FirmwareLimits
from rig.protocol import MIN_DELAY_S

TICK_S = 0.5e-6  # Timer1 at clk/8, 16 MHz
_EPS = 1e-9  # s: round-off guard when comparing simulation times


@dataclass(frozen=True)
class FireRecord:
    """One press that happened in the game: when it was asked for and when it was applied."""

    output: str
    frame: int | None  # the sync edge it was scheduled on (None: an immediate press)
    edge_s: float  # simulation time of that edge (or of the press call)
    delay_s: float  # commanded delay after the edge
    t_s: float  # the fire instant in the game: edge + quantised delay (+ jitter)
    hold_s: float | None


@dataclass(order=True)
class _Event:
    t: float
    seq: int
    kind: str = ""  # "press" | "release"
    output: str = ""
    record: FireRecord | None = None


class SimActuator(Actuator):
    """An :class:`Actuator` on a :class:`~pipeline.sim.game.PinballGame` ``world``.

    ``jitter_s`` is the half-width of a uniform timing error added to every scheduled fire
    (drawn from ``seed``'s generator); ``limits`` are the firmware's (by default those of
    firmware/src/config.h); ``max_hold_s`` (one value for every output, or per output)
    overrides the longest press, which cuts a longer one as the firmware does;
    ``clock_ppm`` is the actuator crystal's rate error, which only its reported clock shows
    (what :class:`rig.loop.ClockMap` measures as drift); ``min_delay_s`` is the shortest
    delay after a sync edge a fire keeps (a shorter one fires at edge + ``min_delay_s`` and
    is counted in ``delay_clamped``), by default the firmware's.
    """

    def __init__(
        self,
        world: PinballGame,
        tick_s: float = TICK_S,
        jitter_s: float = 0.0,
        seed: int | None = None,
        max_hold_s: float | dict[str, float] | None = None,
        clock_ppm: float = 0.0,
        min_delay_s: float = MIN_DELAY_S,
        limits: FirmwareLimits = FIRMWARE,
    ):
        if not tick_s > 0:
            raise ValueError(f"tick_s must be > 0, got {tick_s}")
        if not 0 <= min_delay_s < 1e-3:
            raise ValueError(f"min_delay_s must lie in [0, 1 ms), got {min_delay_s}")
        if not 0 <= jitter_s < 1e-3:
            raise ValueError(f"jitter_s must lie in [0, 1 ms), got {jitter_s}")
        self.game = world
        self.tick_s = float(tick_s)
        self.jitter_s = float(jitter_s)
        self.limits = limits
        if max_hold_s is None:
            max_hold_s = limits.max_hold_s
        elif not isinstance(max_hold_s, dict):
            max_hold_s = dict.fromkeys(OUTPUTS, max_hold_s)
        if set(max_hold_s) != set(OUTPUTS) or not all(
            limits.min_hold_s <= v <= limits.max_max_hold_s for v in max_hold_s.values()
        ):
            raise ValueError(
                f"max_hold_s must give each of {OUTPUTS} a value in [{limits.min_hold_s}, "
                f"{limits.max_max_hold_s}] s, got {max_hold_s}"
            )
        self.max_hold_s = {o: float(max_hold_s[o]) for o in OUTPUTS}
        self.clock_ppm = float(clock_ppm)
        self.min_delay_s = float(min_delay_s)
        self.delay_clamped = 0
        self.clamped = 0  # holds cut to the output's longest press (the firmware's counter)
        self.rng = np.random.default_rng(seed)
        self.edges: dict[int, float] = {}  # frame counter -> sync edge, simulation s
        self.last_frame: int | None = None
        self._waiting: dict[int, list[tuple[str, float, float]]] = {}  # frame -> fires
        self._queue: list[_Event] = []
        self._seq = 0
        self._partial: list[tuple[object, float]] = []  # (bat state, full strength)
        self.fired: list[FireRecord] = []
        self.refused = 0
        self.cancelled = 0
        self.closed = False

    # --- the sync pulse and the clock -----------------------------------------------------
    def sync(self, frame: int, t_s: float) -> None:
        """The camera's sync edge of ``frame`` at simulation time ``t_s``."""
        if self.last_frame is not None and frame <= self.last_frame:
            raise ValueError(f"sync edges must count up: frame {frame} after {self.last_frame}")
        self.edges[frame] = float(t_s)
        self.last_frame = frame
        # Keep a few seconds of edges: enough for any fire the contract allows.
        for old in [k for k in self.edges if k < frame - 1000]:
            del self.edges[old]
        for output, delay, hold in self._waiting.pop(frame, []):
            self._schedule(output, frame, delay, hold)

    def advance_to(self, t_s: float) -> None:
        """Run the game to simulation time ``t_s``, applying every scheduled press and
        release up to it at its own instant. The game stops at the last physics step at or
        before ``t_s`` (a press between that step and ``t_s`` is already applied)."""
        game = self.game
        target = int(math.floor(t_s / game.dt + 1e-6))
        while self._queue and self._queue[0].t <= t_s + _EPS:
            ev = heapq.heappop(self._queue)
            # The step that contains the instant starts at step k.
            k = int(math.floor(ev.t / game.dt + _EPS))
            self._run_to_step(max(k, game.steps))
            self._apply(ev)
        self._run_to_step(target)

    def _run_to_step(self, k: int) -> None:
        game = self.game
        if k <= game.steps:
            return
        if self._partial:  # the step with a partial press: run it alone, then restore
            game.advance(game.dt)
            for state, strength in self._partial:
                state.strength = strength
            self._partial = []
        if k > game.steps:
            game.advance((k - game.steps) * game.dt)

    def _apply(self, ev: _Event) -> None:
        game = self.game
        if ev.output == "start":
            if ev.kind == "press":
                game.pull_plunger()
            else:
                game.release_plunger()
        elif ev.kind == "press":
            bat = game.bats[ev.output]
            if not bat.pressed:
                game.press(ev.output)
                s = bat.s
                s.press_time = ev.t
                frac = ev.t / game.dt - game.steps  # part of the step before the instant
                if frac > 1e-6:
                    self._partial.append((s, s.strength))
                    s.strength = s.strength * (1.0 - frac)
        else:
            game.release(ev.output)
        if ev.kind == "press" and ev.record is not None:
            self.fired.append(ev.record)

    def _push(self, t: float, kind: str, output: str, record: FireRecord | None = None) -> None:
        self._seq += 1
        heapq.heappush(self._queue, _Event(t, self._seq, kind, output, record))

    # --- the Actuator interface -----------------------------------------------------------
    def _check(self, output: str, hold_s: float | None) -> None:
        if self.closed:
            raise ActuatorError("the simulated actuator is closed")
        if output not in OUTPUTS:
            raise ActuatorError(f"unknown output '{output}'; use one of {OUTPUTS}")
        lim = self.limits
        if hold_s is not None and not lim.min_hold_s <= hold_s <= lim.max_max_hold_s:
            raise ActuatorError(
                f"hold_s = {hold_s} s must lie in [{lim.min_hold_s}, {lim.max_max_hold_s}] s "
                "(the firmware's range)"
            )

    def _hold(self, output: str, hold_s: float | None) -> float:
        """The press the firmware would make of ``hold_s``: the output's longest press for
        None, a longer hold cut to it (counted in ``clamped``)."""
        longest = self.max_hold_s[output]
        if hold_s is None:
            return longest
        if hold_s > longest:
            self.clamped += 1
            return longest
        return float(hold_s)

    def fire(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        self._check(output, hold_s)
        if not delay_s >= 0:
            raise ActuatorError(f"delay_s must be >= 0, got {delay_s}")
        lim = self.limits
        ahead = None if self.last_frame is None else frame - self.last_frame
        if delay_s > lim.max_delay_s or (ahead is not None and ahead > lim.max_frames_ahead):
            self.refused += 1
            raise ActuatorError(
                f"fire for frame {frame} + {delay_s} s is too far: the firmware takes delays "
                f"up to {lim.max_delay_s:g} s and frames up to {lim.max_frames_ahead} ahead"
            )
        if self.last_frame is None or frame > self.last_frame:
            self._waiting.setdefault(frame, []).append((output, float(delay_s), float(hold_s)))
            return
        if frame not in self.edges:
            self.refused += 1
            raise ActuatorError(f"frame {frame} is too old: its sync edge is no longer known")
        self._schedule(output, frame, delay_s, hold_s)

    def _schedule(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        edge = self.edges[frame]
        if delay_s < self.min_delay_s:  # the firmware's floor (its ack flags it)
            self.delay_clamped += 1
        d = max(delay_s, self.min_delay_s) / (1.0 + self.clock_ppm * 1e-6)  # on its crystal
        if self.jitter_s:
            d += self.rng.uniform(-self.jitter_s, self.jitter_s)
        t = edge + max(0, round(d / self.tick_s)) * self.tick_s
        if t < self.game.t - _EPS:
            self.refused += 1
            raise ActuatorError(
                f"fire for frame {frame} + {delay_s * 1e3:.3f} ms is {1e3 * (self.game.t - t):.3f}"
                " ms in the past: refused, never fired late"
            )
        hold = self._hold(output, hold_s)
        rec = FireRecord(output, frame, edge, float(delay_s), t, hold)
        self._push(t, "press", output, rec)
        self._push(t + hold, "release", output)

    def press(self, output: str, hold_s: float | None = None) -> None:
        self._check(output, hold_s)
        hold = self._hold(output, hold_s)  # no hold: the longest press, as the firmware's HOLD
        t = self.game.t
        self._push(t, "press", output, FireRecord(output, None, t, 0.0, t, hold))
        self._push(t + hold, "release", output)
        self.advance_to(t)  # apply it now, without moving the clock

    def release(self, output: str | None = None) -> None:
        for out in OUTPUTS if output is None else (output,):
            if out not in OUTPUTS:
                raise ActuatorError(f"unknown output '{out}'; use one of {OUTPUTS}")
            # Releases pending for the output are moot now; its later presses stay.
            self._queue = [e for e in self._queue if not (e.output == out and e.kind == "release")]
            heapq.heapify(self._queue)
            if out == "start":
                if self.game._pull_start is not None:
                    self.game.release_plunger()
            else:
                self.game.release(out)

    def cancel(self, output: str | None = None) -> None:
        outs = OUTPUTS if output is None else (output,)
        before = len(self._queue) + sum(len(v) for v in self._waiting.values())
        self._queue = [e for e in self._queue if not (e.output in outs and e.kind == "press")]
        heapq.heapify(self._queue)
        for k in list(self._waiting):
            self._waiting[k] = [w for w in self._waiting[k] if w[0] not in outs]
            if not self._waiting[k]:
                del self._waiting[k]
        after = len(self._queue) + sum(len(v) for v in self._waiting.values())
        self.cancelled += before - after

    def status(self) -> dict:
        """Counters, and the last latched edge on the actuator's own clock (``frame``,
        ``edge_s``): what the firmware reports and :class:`rig.loop.ClockMap` reads."""
        edge = None if self.last_frame is None else self.edges[self.last_frame]
        return {
            "backend": "sim",
            "tick_s": self.tick_s,
            "jitter_s": self.jitter_s,
            # The limits, under the keys and in the units of the firmware's STATUS reply.
            "heartbeat_timeout_s": self.limits.heartbeat_timeout_s,
            "max_hold_s": dict(self.max_hold_s),
            "min_delay_s": self.min_delay_s,
            "delay_clamped": self.delay_clamped,
            "clamped": self.clamped,
            "frame": self.last_frame,
            "edge_s": None if edge is None else edge * (1.0 + self.clock_ppm * 1e-6),
            "fired": len(self.fired),
            "refused": self.refused,
            "cancelled": self.cancelled,
            "pending": len([e for e in self._queue if e.kind == "press"])
            + sum(len(v) for v in self._waiting.values()),
        }

    def close(self) -> None:
        if self.closed:
            return
        self._queue.clear()
        self._waiting.clear()
        for state, strength in self._partial:
            state.strength = strength
        self._partial = []
        self.release()
        self.closed = True
