"""Benchmark of the closed loop through the emulated firmware (``make bench``).

:func:`bench` measures the wall time of a rolling shot through the rig loop with the firmware
in simavr pressing the flippers against the same shot with the simulated synchroniser, and
the fire-time error of the emulated path (the instant the game's flipper was pressed minus
the commanded sync edge plus delay) in Timer1 ticks, over scheduled fires and over shots.
:func:`fire_schedule` is the scripted fire sequence both the benchmark and the tests run.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.control.sweep import SweepController
from pipeline.playfield import load_playfield
from pipeline.sim.game import PinballGame
from rig.actuators.factory import make_actuator
from rig.actuators.sim import TICK_S, FireRecord
from rig.cameras.sim import SimCamera

# Shortest delay after its sync edge a fire for a coming frame gets in this schedule. The
# firmware clamps delays below its 40 us minimum (rig.protocol.MIN_DELAY_S) rather than
# dropping them; this bench measures fire-time error, so it stays clear of the clamp.
SCHEDULE_MIN_DELAY_S = 0.5e-3


def fire_schedule(
    spec: str,
    n_fires: int = 100,
    seed: int = 0,
    rate_hz: float = 118.0,
    hold_s: float = 1e-3,
    playfield: str = "default",
) -> tuple[list[FireRecord], list[tuple[int, str, float]], dict]:
    """Fire ``n_fires`` times through actuator ``spec`` (``sim`` without jitter, or
    ``simavr``) on a simulated table filmed at ``rate_hz``: every third frame k, alternately
    left and right, a fire for frame k + 1 (as the rig loop's decisions) or, every other
    time, for frame k itself, with a seeded random delay in [0.5 ms, period - hold) in whole ticks.

    Returns the presses the game received, the commands (frame, output, delay) and the
    actuator's final status. Each press is checked on the way against the game's bat (its
    press instant is the recorded one), so a press that never reached the game is missing
    from the first list, not misreported.
    """
    rng = np.random.default_rng(seed)
    game = PinballGame(playfield, seed=seed)
    game.drop("left.upper")
    act = make_actuator(spec, game)
    cam = SimCamera(game, act, rate_hz)
    period = cam.period_s
    commands: list[tuple[int, str, float]] = []
    seen: list[FireRecord] = []
    try:
        k = 0
        while len(commands) < n_fires:
            frame = cam.grab()
            for rec in act.fired[len(seen) :]:
                s = game.bats[rec.output].s
                if abs(s.press_time - rec.t_s) > 1e-12:
                    raise AssertionError(f"{rec} reached the game at {s.press_time}")
                seen.append(rec)
            if k % 3 == 0:
                out = "left" if (k // 3) % 2 == 0 else "right"
                target = frame.counter + 1 if (k // 3) % 4 < 2 else frame.counter
                lo = SCHEDULE_MIN_DELAY_S + (0.0 if target > frame.counter else 1e-3)
                # Whole ticks, as the protocol carries them (and the MPC quantises).
                delay = round(float(rng.uniform(lo, period - hold_s)) / TICK_S) * TICK_S
                act.fire(out, target, delay, hold_s)
                commands.append((target, out, delay))
            k += 1
        for _ in range(3):  # the last fire lands
            cam.grab()
        seen += act.fired[len(seen) :]
        status = act.status()
    finally:
        act.close()
    return seen, commands, status


def fire_errors_ticks(fired: list[FireRecord]) -> np.ndarray:
    """Each scheduled press's instant minus its commanded instant, in Timer1 ticks: the sync
    edge plus the delay as the protocol carries it (whole ticks, rounded)."""
    return np.array(
        [
            (r.t_s - r.edge_s) / TICK_S - round(r.delay_s / TICK_S)
            for r in fired
            if r.frame is not None
        ]
    )


def _dist(a: np.ndarray) -> dict:
    if a.size == 0:
        return {"n": 0}
    p50, p99 = np.percentile(a, [50, 99])
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "p50": float(p50),
        "p99": float(p99),
        "min": float(a.min()),
        "max": float(a.max()),
        "max_abs": float(np.abs(a).max()),
    }


def bench(shots: int = 8, n_fires: int = 200, start: str = "ramp_middle", seed: int = 0) -> dict:
    """Per-shot wall time through the emulated firmware vs the simulated actuator (same
    shots, same seeds: a sweep controller aimed mid-bat), and the emulated path's fire-time
    error in ticks over ``n_fires`` scheduled fires and over the shots' flips."""
    from pipeline.profile import load_profile
    from rig.bench import PARAMS
    from rig.session import SimRig

    pf = load_playfield("default")
    profile = load_profile(PARAMS).model_copy(update={"actuator_jitter_s": 0.0})
    wall: dict[str, list[float]] = {"sim": [], "simavr": []}
    flips: dict[str, list[FireRecord | None]] = {"sim": [], "simavr": []}
    for i in range(shots):
        for spec in ("sim", "simavr"):
            ctl = SweepController(pf, 0.035, hold_s=profile.hold_s)
            t0 = time.perf_counter()
            shot = SimRig(pf, profile, spec).shot(start, ctl, seed + i)
            wall[spec].append(time.perf_counter() - t0)
            flips[spec].append(shot.fire)
    both = [(a, b) for a, b in zip(flips["sim"], flips["simavr"], strict=True) if a and b]
    t0 = time.perf_counter()
    fired, commands, status = fire_schedule("simavr", n_fires, seed)
    schedule_s = time.perf_counter() - t0
    return {
        "shots": shots,
        "start": start,
        "shot_wall_s": {
            spec: {"mean": float(np.mean(w)), "max": float(np.max(w))} for spec, w in wall.items()
        },
        "slowdown": float(np.mean(wall["simavr"]) / np.mean(wall["sim"])),
        "flipped": {spec: sum(f is not None for f in v) for spec, v in flips.items()},
        "shot_fire_error_ticks": _dist(fire_errors_ticks([b for _, b in both])),
        "shot_fire_vs_sim_ticks": _dist(np.array([(b.t_s - a.t_s) / TICK_S for a, b in both])),
        "scheduled": {
            "commanded": len(commands),
            "landed": len(fired),
            "wall_s": schedule_s,
            "late_drops": status["counters"]["late_drops"],
            "fire_error_ticks": _dist(fire_errors_ticks(fired)),
        },
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench(), indent=2))
