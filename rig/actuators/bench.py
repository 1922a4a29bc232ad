"""Benchmark of the actuator firmware: ``python -m rig.actuators.bench [--frames N]``.

Measures, on the real firmware binary in simavr:
- the fire-time error (output edge minus sync edge minus commanded delay, in Timer1 ticks of
  0.5 us) over ``frames`` camera frames in lockstep, each with one FIRE;
- the command round trip through the harness's pty with the pyserial driver, the emulator
  paced to the wall clock (what a host sees of a 1 Mbaud link; a USB adapter adds its own
  latency on a real rig), and the emulated time a FIRE and its acknowledgement take.

Writes ``reports/bench/firmware.json``. Speed is measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rig import protocol as P
from rig.actuators.serial import SerialActuator
from rig.actuators.simavr import CPU_HZ, CYCLES_PER_TICK, Harness, SimavrActuator, build_firmware

OUT = Path("reports/bench/firmware.json")


def _stats(values: np.ndarray) -> dict:
    return {
        "n": int(values.size),
        "min": float(values.min()),
        "max": float(values.max()),
        "mean": float(values.mean()),
        "p50": float(np.percentile(values, 50)),
        "p99": float(np.percentile(values, 99)),
    }


def fire_time_errors(frames: int = 1000, period_s: float = 0.008, seed: int = 0) -> dict:
    """Fire-time error distribution (ticks) over ``frames`` lockstep frames, one FIRE each
    (alternating flippers, delays 1-40 ms so that many cross Timer1's 32.768 ms wrap), the
    sync pulses at every phase of Timer1's prescaler in turn (frame k at k mod 8 cycles past a
    tick of the frame grid): ICR1 latches the tick an edge falls in, so the error is minus
    that phase plus simavr's report of the output edge; ``by_phase`` splits it up."""
    rng = np.random.default_rng(seed)
    wanted = {"left": [], "right": []}
    phases = {"left": [], "right": []}
    edges = []
    t_cmd = []
    with SimavrActuator(build=False) as act:
        t0 = 0.01
        for k in range(frames):
            t = t0 + k * period_s + (k % CYCLES_PER_TICK) / CPU_HZ
            act.frame_pulse(k, t)
            edges += act.advance_to(t + 0.0002)
            out = ("left", "right")[k % 2]
            # Room for the press and the 1 ms minimum gap before this output's next fire.
            delay = int(rng.integers(2000, 2 * round(period_s * P.TICKS_PER_S) - 6000))
            before = act.time_s
            act.fire(out, k, delay / P.TICKS_PER_S, 0.001)
            t_cmd.append(act.time_s - before)
            wanted[out].append(act.harness.pulses[k] + delay * CYCLES_PER_TICK)
            phases[out].append(k % CYCLES_PER_TICK)
        edges += act.advance_to(t0 + frames * period_s + 0.05)
    errors, phase = [], []
    for name, want in wanted.items():
        ups = [round(e[0] * CPU_HZ) for e in edges if e[1] == name and e[2]]
        if len(ups) != len(want):
            raise RuntimeError(f"{name}: {len(ups)} presses for {len(want)} fires")
        errors += [(u - w) / CYCLES_PER_TICK for u, w in zip(sorted(ups), want, strict=True)]
        phase += phases[name]
    errors_a, phase_a = np.asarray(errors), np.asarray(phase)
    return {
        "error_ticks": _stats(errors_a),
        "abs_error_within_1_tick": float(np.mean(np.abs(errors_a) <= 1.0)),
        "by_phase": {
            str(p): {
                "min": float(errors_a[phase_a == p].min()),
                "max": float(errors_a[phase_a == p].max()),
            }
            for p in range(CYCLES_PER_TICK)
        },
        "fire_command_emulated_s": _stats(np.asarray(t_cmd)),
    }


def pty_round_trip(n: int = 200) -> dict:
    """Wall-clock round trip of PING through the pty, the emulator paced to real time."""
    harness = Harness(realtime=True, build=False)
    try:
        with SerialActuator(harness.pty, heartbeat_s=None, first_seq=1) as act:
            act.heartbeat()  # warm up
            rtt = []
            for _ in range(n):
                start = time.perf_counter()
                act.heartbeat()
                rtt.append(time.perf_counter() - start)
            retransmits = act.retransmits
    finally:
        harness.close()
    return {"ping_rtt_s": _stats(np.asarray(rtt)), "retransmits": retransmits}


def bench(frames: int = 1000) -> dict:
    """Fire-time error from the emulator and the pty command round trip (module docstring)."""
    build_firmware()
    return {
        "fire_time": fire_time_errors(frames),
        "pty": pty_round_trip(),
        "tick_s": 1 / P.TICKS_PER_S,
    }


def main(argv: list[str] | None = None) -> None:
    from pipeline.io import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="lockstep frames (>= 1000)")
    args = parser.parse_args(argv)
    result = bench(args.frames)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, result)
    ft, rt = result["fire_time"]["error_ticks"], result["pty"]["ping_rtt_s"]
    print(
        f"fire-time error (ticks): min {ft['min']:.3f} max {ft['max']:.3f} "
        f"mean {ft['mean']:.3f} p99 {ft['p99']:.3f} over {ft['n']} frames\n"
        f"pty ping round trip: p50 {rt['p50'] * 1e3:.2f} ms p99 {rt['p99'] * 1e3:.2f} ms\n"
        f"wrote {OUT}"
    )


if __name__ == "__main__":
    main()
