"""The model predictive shot-aiming controller of thesis 5.2 (TPE + SAC or A-SAC).

Each camera frame k the rig loop hands over the Kalman state m at the frame's capture
instant t_k. A decision on frame k fires at the sync edge of frame k + ``lead_frames`` plus
its delay (the thesis' synchroniser, Figure 5.6; rig.loop's default lead is 1), so the
frame period this decision can still act on is [t_k + lead * T, t_k + (lead + 1) * T). While
the ball is in the flipper's control region and approaching (not moving up the playfield:
ydot <= ``approach_ydot_max``, 5 cm/s, above the jitter of a ball creeping out of the
cradle and far below a launched or rebounding ball), the controller asks a solver for the
flip instant in that period at which the predicted launch line passes through the target
(e_d = 0, eq 5.15), and fires once per shot:

- ``asac`` (asynchronous SAC, thesis 5.5.2): at that instant, its delay after the edge
  quantised to the actuator's 0.5 us Timer1 tick;
- ``sac`` (the synchronous SAC of the thesis' reference [22]): only at frame edges (delay
  0), at the edge nearest the root: this decision's edge when the root lies in the first
  half of the period, else the following one (the next frame's decision fires it).

When e_d has changed sign since the previous frame without a root having been found (the new
measurement moved the crossing into the past), the controller fires at its earliest edge
(delay 0): the aim is behind, and the earliest shot is the closest one. Every computed
decision carries its latency; one that finishes after its deadline (by default the next
frame edge, ``lead_frames`` periods) is not fired, and the log says why. The lockstep
simulator turns that check off (``enforce_deadline``), as the rig loop does, so that wall
time never changes a simulated result; the latency is recorded all the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.control.base import Controller, Decision
from pipeline.control.engine import Predictor, TrajectoryPredictionEngine, future_states
from pipeline.control.solvers import DEFAULT_SAMPLES, SOLVERS, Root
from pipeline.playfield import Playfield

MODES = ("asac", "sac")
TICK_S = 0.5e-6  # ATmega328P Timer1 at clk/8 (firmware): the actuator's time resolution


def in_polygon(x: float, y: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule point-in-polygon test (a few us for the control region's 5 corners)."""
    x, y = float(x), float(y)  # numpy scalars would make each comparison ~10x slower
    inside = False
    n = len(poly)
    xj, yj = poly[-1]
    for i in range(n):
        xi, yi = poly[i]
        if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
            inside = not inside
        xj, yj = xi, yi
    return inside


def target_point(target: str | tuple[float, float], playfield: Playfield) -> tuple[float, float]:
    """The aim point: a target's centre by name (A-D), or an (x, y) point in metres."""
    if isinstance(target, str):
        try:
            return tuple(map(float, playfield.targets[target].center))  # type: ignore[return-value]
        except KeyError:
            raise ValueError(
                f"target '{target}' is not on playfield {playfield.name}; it has "
                f"{sorted(playfield.targets)}"
            ) from None
    x, y = target
    return (float(x), float(y))


@dataclass(frozen=True)
class LogEntry:
    """One computed decision, for the evaluation's latency figures and debugging."""

    frame: int
    t_ns: int
    fire: bool
    delay_s: float
    latency_us: float
    e_d: float  # e_d (m) of a flip at the earliest instant this decision can act on
    reason: str


class MPCController(Controller):
    """Aims the ``output`` flipper at ``target`` with ``predictor`` (see the module doc).

    ``solver`` is ``sampling`` (``n`` samples, one batched call) or ``secant``. ``clock``
    returns ns (``time.perf_counter_ns``); a test passes a fake one. ``deadline_s`` is the
    time a decision may take (None: ``lead_frames`` frame periods).
    """

    def __init__(
        self,
        predictor: Predictor,
        target: str | tuple[float, float],
        playfield: Playfield,
        mode: str = "asac",
        solver: str = "sampling",
        n: int = DEFAULT_SAMPLES,
        tick_s: float = TICK_S,
        output: str = "left",
        hold_s: float = 0.3,
        deadline_s: float | None = None,
        enforce_deadline: bool = True,
        lead_frames: int = 1,
        approach_ydot_max: float = 0.05,
        clock: Callable[[], int] = time.perf_counter_ns,
    ):
        if mode not in MODES:
            raise ValueError(f"mode '{mode}' unknown; use one of {MODES}")
        if solver not in SOLVERS:
            raise ValueError(f"solver '{solver}' unknown; use one of {sorted(SOLVERS)}")
        if solver == "sampling" and n < 2:
            raise ValueError(f"the sampling solver needs n >= 2 samples, got {n}")
        if lead_frames < 0:
            raise ValueError(f"lead_frames must be >= 0, got {lead_frames}")
        if not tick_s > 0:
            raise ValueError(f"tick_s must be > 0 (the actuator's resolution), got {tick_s}")
        region = playfield.control_region.get(output)  # type: ignore[call-overload]
        if not region:
            raise ValueError(
                f"playfield {playfield.name} has no control_region for the '{output}' "
                "flipper; add control_region.{output} to its YAML"
            )
        self.engine = TrajectoryPredictionEngine(predictor, target_point(target, playfield))
        self.mode, self.solver, self.n, self.tick_s = mode, solver, int(n), float(tick_s)
        self.output, self.hold_s, self.deadline_s = output, float(hold_s), deadline_s
        self.enforce_deadline, self.lead_frames = bool(enforce_deadline), int(lead_frames)
        self.approach_ydot_max = float(approach_ydot_max)
        self.region = [tuple(map(float, p)) for p in region]
        self.clock = clock
        self.log: list[LogEntry] = []
        self.reset()

    def reset(self) -> None:
        self.fired = False
        self._pending = False  # SAC: the root lay in the second half of the last period
        self._last_e: float | None = None  # e_d at the previous frame's capture instant

    def active(self, state: np.ndarray) -> bool:
        """Whether the ball is in the control region and approaching (not moving up)."""
        return state[4] <= self.approach_ydot_max and in_polygon(state[0], state[3], self.region)

    def _solve(self, m: np.ndarray, period_s: float) -> Root:
        """The root in the period this decision acts on, as a delay after its edge."""
        lo = self.lead_frames * period_s
        if self.solver == "sampling":
            r = SOLVERS["sampling"](self.engine, m, lo, lo + period_s, self.n)
        else:
            r = SOLVERS["secant"](self.engine, m, lo, lo + period_s)
        return r if r.delay is None else Root(r.delay - lo, r.e_lo)

    def decide(
        self, t_ns: int, frame: int, state: np.ndarray | None, period_s: float
    ) -> Decision | None:
        if self.fired or state is None:
            return None
        t0 = self.clock()
        m = np.asarray(state, dtype=float)
        if not self.active(m):
            self._last_e, self._pending = None, False
            return None
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        fire, delay, why = self._choose(m, period_s)
        latency_us = (self.clock() - t0) / 1e3
        lead = max(self.lead_frames, 1) * period_s
        deadline_us = 1e6 * (lead if self.deadline_s is None else self.deadline_s)
        if fire and self.enforce_deadline and latency_us > deadline_us:
            # Too late to act on: the actuator would get the command after its moment (or the
            # next frame is already due). Not fired; the next frame catches up if it can.
            fire, why = False, f"late: decision took {latency_us:.0f} us > {deadline_us:.0f} us"
        e_now = self._last_e if self._last_e is not None else math.nan
        self.log.append(LogEntry(frame, t_ns, fire, delay, latency_us, e_now, why))
        if fire:
            self.fired = True
            return Decision(True, self.output, delay, self.hold_s, latency_us, why)
        return Decision(False, self.output, 0.0, self.hold_s, latency_us, why)

    def _choose(self, m: np.ndarray, period_s: float) -> tuple[bool, float, str]:
        """(fire, delay, reason) for the state m at this frame's capture instant."""
        root = self._solve(m, period_s)
        prev, self._last_e = self._last_e, root.e_lo
        if self._pending:
            self._pending = False
            return True, 0.0, "sac: nearest frame to the root"
        if root.delay is None:
            if prev is not None and math.isfinite(root.e_lo) and prev * root.e_lo < 0:
                return True, 0.0, "catch-up: e_d changed sign since the last frame"
            return False, 0.0, "no root in this frame period"
        if not self._aim_in_region(m, root.delay, period_s):
            return False, 0.0, "root outside the control region"
        if self.mode == "sac":
            if root.delay < 0.5 * period_s:
                return True, 0.0, "sac: nearest frame to the root"
            self._pending = True
            return False, 0.0, "sac: root nearer the next frame"
        return True, self.quantise(root.delay, period_s), "asac"

    def _aim_in_region(self, m: np.ndarray, delay: float, period_s: float) -> bool:
        # The predictors learned the flip from states in the region only: beyond it they
        # extrapolate, and the flipper no longer meets the ball there.
        z = future_states(m, self.lead_frames * period_s + delay)[0]
        return in_polygon(z[0], z[1], self.region)

    def quantise(self, delay: float, period_s: float) -> float:
        """``delay`` on the actuator's tick grid, kept inside [0, period)."""
        ticks = int(math.floor(delay / self.tick_s + 0.5))
        last = int(math.ceil(period_s / self.tick_s)) - 1
        return min(max(ticks, 0), last) * self.tick_s
