"""The closed loop through the emulated firmware: the simulated table pressed by the real
firmware binary running in simavr (issue 5, item 5).

:class:`EmulatedActuator` is the rig's :class:`~rig.actuators.base.Actuator` for the
simulator world with the firmware in the loop, a drop-in for
:class:`~rig.actuators.sim.SimActuator` under :class:`~rig.cameras.sim.SimCamera` and
:func:`rig.loop.run_lockstep`:

- every command (fire, press, release, cancel, heartbeat, status) goes to the firmware over
  the serial protocol, through :class:`~rig.actuators.simavr.SimavrActuator` (the pyserial
  driver on the harness's pty); nothing of the protocol is re-implemented here;
- each simulated camera frame instant (:meth:`EmulatedActuator.sync`) becomes the frame's
  sync pulse on ICP1 at the matching emulated CPU cycle;
- :meth:`EmulatedActuator.advance_to` first runs the emulated MCU to the same instant and
  then the game, and every output edge the firmware drove on its way presses or releases
  the simulated button at the edge's own cycle, with SimActuator's press application (the
  press at the start of the physics step that contains the instant, the step's drive scaled
  to the part after it), so a shot moves continuously with the firmware's fire instant.

The two clocks are the game's (simulation seconds) and the emulator's (CPU cycles since the
MCU's reset, 16 MHz): they are tied by a whole number of cycles fixed when the actuator is
made, so emulated cycle = round(t * 16 MHz) + offset, exactly, for the whole shot.

Coupling quantum: the harness raises ICP1 at the first instruction boundary at or after the
pulse's cycle (0 to 3 cycles late, measured, bounded here by :data:`COUPLING_QUANTUM_S` of 4
cycles) and the frame instant is rounded to a cycle (half a cycle). On top of that the
firmware's own fire-time error is +-1 Timer1 tick (0.5 us) after the latched edge, so a fire
reaches the game within ``TICK_S + COUPLING_QUANTUM_S + 0.5 cycle`` of (frame instant +
delay): :data:`FIRE_TOLERANCE_S`.

Commands cost emulated time, as on the real link (a FIRE and its acknowledgement take about
0.3 ms at 1 Mbaud): the emulator runs ahead of the game while the host waits for an
acknowledgement, and the edges it drives meanwhile are kept until the game reaches them. An
immediate :meth:`~EmulatedActuator.press` therefore lands in the game when the firmware
drives the pin, after the link's latency, never at the call.

The firmware fires no sooner after a frame's edge than its minimum delay
(:data:`rig.protocol.MIN_DELAY_S`, 40 us, reported by its status): a shorter delay, 0
included, fires at edge + that minimum, as :class:`~rig.actuators.sim.SimActuator` does, so
the two backends press at the same instants for delay-0 decisions too (SAC, a controller's
"fire at the next edge"). Only when another interrupt holds the firmware's capture
interrupt back (measured: 3 of 500 edges) does such an "as soon as possible" fire go a few
us later (its ``asap_late`` counter); a fire that asked for the minimum or more is never
fired late.
"""

from __future__ import annotations

from collections import deque

from pipeline.sim.game import PinballGame
from rig.actuators.base import OUTPUTS, ActuatorError
from rig.actuators.sim import TICK_S, FireRecord, SimActuator
from rig.actuators.simavr import CPU_HZ, SimavrActuator

COUPLING_QUANTUM_S = 4 / CPU_HZ  # a pulse rises at an instruction boundary: <= 4 cycles late
FIRE_TOLERANCE_S = TICK_S + COUPLING_QUANTUM_S + 0.5 / CPU_HZ
MATCH_WINDOW_S = 50e-6  # an output edge this close to a commanded fire instant is that fire


class EmulatedActuator(SimActuator):
    """Presses the buttons of ``world`` (a :class:`~pipeline.sim.game.PinballGame`) from the
    output pins of the firmware in simavr (module docstring).

    ``emulator`` is a lockstep :class:`SimavrActuator` to use (None: a new one, with the
    firmware built first when ``build``); this actuator owns it and shuts it down on
    :meth:`close`. ``heartbeat_s`` is the emulated silence after which the emulator pings
    the firmware on its own. ``fired`` lists the presses as the game received them, each
    matched to the command that asked for it (``frame`` None: an immediate press, or an
    edge no command explains, counted in ``unmatched``).
    """

    def __init__(
        self,
        world: PinballGame,
        *,
        emulator: SimavrActuator | None = None,
        build: bool = True,
        heartbeat_s: float | None = 0.25,
    ):
        # The limits are config.h's, which the firmware was built from: the local check
        # refuses what the firmware refuses, and the firmware cuts long holds itself.
        super().__init__(world, tick_s=TICK_S, jitter_s=0.0)
        self.mcu = emulator or SimavrActuator(build=build, heartbeat_s=heartbeat_s, first_seq=1)
        # Emulated cycle of game time t: round(t * CPU_HZ) + offset (the MCU has booted).
        self.offset_cycles = self.mcu.harness.cycle - round(world.t * CPU_HZ)
        self._commanded: dict[str, list[tuple[int, float, float]]] = {o: [] for o in OUTPUTS}
        self._presses: dict[str, deque[tuple[float, float | None]]] = {o: deque() for o in OUTPUTS}
        self.unmatched = 0

    # --- the two clocks -------------------------------------------------------------------
    def emu_cycle(self, t_s: float) -> int:
        """The emulated CPU cycle of game time ``t_s``."""
        return round(t_s * CPU_HZ) + self.offset_cycles

    def game_time(self, cycle: int) -> float:
        """The game time of emulated CPU cycle ``cycle``."""
        return (cycle - self.offset_cycles) / CPU_HZ

    # --- the sync pulse and the clock -----------------------------------------------------
    def sync(self, frame: int, t_s: float) -> None:
        """The camera's sync edge of ``frame`` at game time ``t_s``: a pulse on ICP1."""
        if self.closed:
            raise ActuatorError("the emulated actuator is closed")
        if self.last_frame is not None and frame <= self.last_frame:
            raise ValueError(f"sync edges must count up: frame {frame} after {self.last_frame}")
        self.mcu.frame_pulse(frame, self.emu_cycle(t_s) / CPU_HZ)
        self.edges[frame] = float(t_s)
        self.last_frame = frame
        for old in [k for k in self.edges if k < frame - 1000]:
            del self.edges[old]

    def advance_to(self, t_s: float) -> None:
        """Run the emulated MCU, then the game, to game time ``t_s``; every output edge of
        the firmware up to then presses or releases the game's button at its own cycle."""
        if not self.closed:
            for t_emu, output, pressed in self.mcu.advance_to(self.emu_cycle(t_s) / CPU_HZ):
                self._edge(self.game_time(round(t_emu * CPU_HZ)), output, pressed)
        super().advance_to(t_s)

    def _edge(self, t: float, output: str, pressed: bool) -> None:
        if not pressed:
            self._push(t, "release", output)
            return
        self._push(t, "press", output, self._explain(t, output))

    def _explain(self, t: float, output: str) -> FireRecord:
        """The command behind a rising edge at game time ``t``: the commanded fire whose
        instant (sync edge + delay) is nearest, else the oldest immediate press."""
        best, best_err = None, MATCH_WINDOW_S
        for i, (frame, delay, _hold) in enumerate(self._commanded[output]):
            edge = self.edges.get(frame)
            want = None if edge is None else edge + max(delay, self.min_delay_s)
            if want is not None and abs(want - t) <= best_err:
                best, best_err = i, abs(want - t)
        if best is not None:
            frame, delay, hold = self._commanded[output].pop(best)
            return FireRecord(output, frame, self.edges[frame], delay, t, hold)
        if self._presses[output]:
            t_call, hold = self._presses[output].popleft()
            return FireRecord(output, None, t_call, 0.0, t, hold)
        self.unmatched += 1
        return FireRecord(output, None, t, 0.0, t, None)

    # --- the Actuator interface -----------------------------------------------------------
    def fire(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        self._check(output, hold_s)
        if not delay_s >= 0:
            raise ActuatorError(f"delay_s must be >= 0, got {delay_s}")
        if self.last_frame is None:
            raise ActuatorError(
                f"fire for frame {frame} before any sync edge: the firmware's frame counter "
                "is tied to the camera's at the first frame"
            )
        try:
            self.mcu.fire(output, frame, delay_s, hold_s)
        except ValueError as e:  # the driver's argument checks
            self.refused += 1
            raise ActuatorError(f"fire {output} frame {frame}: {e}") from e
        except ActuatorError:
            self.refused += 1  # the firmware said no (late, frame gone, ...): never fired
            raise
        self._commanded[output].append((int(frame), float(delay_s), float(hold_s)))
        # Fires the firmware dropped are forgotten once their frame's edge is stale.
        self._commanded[output] = [c for c in self._commanded[output] if c[0] > frame - 1000]

    def press(self, output: str, hold_s: float | None = None) -> None:
        """Press ``output`` through the firmware now: the game sees it when the pin rises."""
        self._check(output, hold_s)
        self.mcu.press(output, hold_s)
        self._presses[output].append((self.game.t, hold_s))

    def release(self, output: str | None = None) -> None:
        """Release through the firmware: the game sees it when the pin falls."""
        if output is not None and output not in OUTPUTS:
            raise ActuatorError(f"unknown output '{output}'; use one of {OUTPUTS}")
        if self.closed:
            raise ActuatorError("the emulated actuator is closed")
        self.mcu.release(output)

    def cancel(self, output: str | None = None) -> None:
        if output is not None and output not in OUTPUTS:
            raise ActuatorError(f"unknown output '{output}'; use one of {OUTPUTS}")
        if self.closed:
            raise ActuatorError("the emulated actuator is closed")
        self.mcu.cancel(output)
        for out in OUTPUTS if output is None else (output,):
            self.cancelled += len(self._commanded[out])
            self._commanded[out] = []

    def heartbeat(self) -> None:
        self.mcu.heartbeat()

    def status(self) -> dict:
        """The firmware's status, plus its last latched sync edge as ``frame`` (camera
        counter) and ``edge_s`` (the pulse's rise on the emulated MCU clock), which
        :class:`rig.loop.ClockMap` reads, and this side's counters."""
        facts = self.mcu.status()
        mcu_frame = facts.get("mcu_frame")
        pulses = self.mcu.harness.pulses
        frame = edge = None
        if mcu_frame and mcu_frame <= len(pulses):  # the firmware counts edges from 1
            frame = mcu_frame - self.mcu.frame_offset
            edge = pulses[mcu_frame - 1] / CPU_HZ
        facts.update(
            backend="emulated",
            frame=frame,
            edge_s=edge,
            offset_cycles=self.offset_cycles,
            fired=len(self.fired),
            refused=self.refused,
            cancelled=self.cancelled,
            unmatched=self.unmatched,
        )
        return facts

    def close(self) -> None:
        """Cancel and release everything in the firmware, stop the emulator, and release
        every button of the game; safe to call twice."""
        if self.closed:
            return
        try:
            self.mcu.close()
        finally:
            # SimActuator.close, with the game's own release (the firmware is gone).
            self._queue.clear()
            for state, strength in self._partial:
                state.strength = strength
            self._partial = []
            SimActuator.release(self)
            self.closed = True
