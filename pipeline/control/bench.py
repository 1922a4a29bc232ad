"""Benchmark of one MPC decision: ``python -m pipeline.control.bench [--samples N]``.

One decision = the Kalman update with the frame's measurement + the A-SAC decision with the
sampling solver (N = 20 future states in one batched call) on the MLP predictor of
pipeline.models (the thesis' 16 tanh + 128 ReLU pair, whose predict is three numpy matrix
products: a torch call would cost ~40 us of framework overhead per net), on one core with
one torch thread. p50 / p99 over ``samples`` decisions, for the whole decision and for the
controller alone. The goal is p99 <= 0.2 ms; the thesis needed ~14 ms. Writes
``reports/bench/mpc.json``.

Speed is measured here and only here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from pipeline.control.mpc import MPCController
from pipeline.estimation.kalman import BallKalman
from pipeline.io import write_json
from pipeline.playfield import load_playfield

OUT = Path("reports/bench/mpc.json")
GOAL_P99_US = 200.0
PERIOD = 0.02


def thesis_mlp(seed: int = 0, epochs: int = 100):
    """An MLPPredictor of the thesis' shape fitted on 120 synthetic shots (its cost does not
    depend on what it learned)."""
    from pipeline.models import MLPPredictor

    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(120, 4)) * [0.02, 0.02, 0.3, 0.3] + [0.03, 0.0, 0.45, -0.3]
    Y = np.column_stack([1.2 - 15 * Z[:, 0] + 0.2 * Z[:, 2], 0.5 * Z[:, 0]])
    return MLPPredictor(epochs=epochs, seed=seed).fit(Z, Y)


def _rolling_frames(rng: np.random.Generator, frames: int = 8):
    """Noisy measurements of a ball rolling down the left flipper, 50 Hz."""
    p0, v0, a0 = np.array([-0.01, 0.03]), np.array([0.45, -0.30]), np.array([0.1, -0.3])
    t = 0.01 + PERIOD * np.arange(frames)
    pos = p0 + np.outer(t, v0) + 0.5 * np.outer(t * t, a0)
    return t, pos + 2e-4 * rng.standard_normal(pos.shape)


def time_decisions(predictor, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Wall time (us) of ``samples`` decisions, whole (Kalman update + decide) and decide
    alone, one per frame of synthetic rolling shots."""
    pf = load_playfield("default")
    ctrl = MPCController(predictor, "A", pf, mode="asac", solver="sampling", n=20, lead_frames=0)
    rng = np.random.default_rng(seed)
    whole: list[float] = []
    decide: list[float] = []
    while len(whole) < samples:
        kf = BallKalman()
        t, pos = _rolling_frames(rng)
        for k, (tk, xy) in enumerate(zip(t, pos, strict=True)):
            ctrl.reset()  # a fresh shot each frame: every frame computes a full decision
            t_ns = round(tk * 1e9)
            t0 = time.perf_counter_ns()
            m = kf.update(t_ns, (float(xy[0]), float(xy[1])))
            t1 = time.perf_counter_ns()
            d = ctrl.decide(t_ns, k, m, PERIOD)
            t2 = time.perf_counter_ns()
            if k >= 2 and d is not None:  # past the filter's start-up frames
                whole.append((t2 - t0) / 1e3)
                decide.append((t2 - t1) / 1e3)
    return np.asarray(whole[:samples]), np.asarray(decide[:samples])


def bench(samples: int = 3000, seed: int = 0) -> dict:
    """p50 / p99 (us) of one MPC decision (Kalman update + A-SAC sampling, N = 20, MLP)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if affinity:
        os.sched_setaffinity(0, {min(affinity)})  # one core: what the rig loop gets
    try:
        pred = thesis_mlp(seed)
        time_decisions(pred, 300, seed)  # warm-up
        # Rounds: on a shared machine another process's time slice lands in some rounds'
        # tails; the quietest round's p99 is the closest to the decision's own cost.
        rounds = [time_decisions(pred, max(samples // 5, 100), seed + r) for r in range(5)]
        whole = np.concatenate([w for w, _ in rounds])
        decide = np.concatenate([d for _, d in rounds])
        p50, p99 = (float(v) for v in np.percentile(whole, [50, 99]))
        c50, c99 = (float(v) for v in np.percentile(decide, [50, 99]))
        quiet = min(float(np.percentile(w, 99)) for w, _ in rounds)
        return {
            "what": "Kalman update + A-SAC sampling solver (N=20) with the MLP predictor "
            "(16 tanh + 128 ReLU per output), one core, one torch thread",
            "samples": samples,
            "p50_us": p50,
            "p99_us": p99,
            "p99_quietest_round_us": quiet,
            "controller_p50_us": c50,
            "controller_p99_us": c99,
            "goal_p99_us": GOAL_P99_US,
            "meets_goal": p99 <= GOAL_P99_US,
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "thesis_ms": 14.0,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "machine": platform.machine(),
        }
    finally:
        torch.set_num_threads(threads)
        if affinity:
            os.sched_setaffinity(0, affinity)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pipeline.control.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    r = bench(args.samples)
    write_json(args.out, r)
    ok = "meets" if r["meets_goal"] else "misses"
    print(f"mpc decision: p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us ({ok} the "
          f"{GOAL_P99_US:.0f} us goal; quietest round p99 {r['p99_quietest_round_us']:.0f} us, "
          f"load {r['load_average']}); controller alone p50 {r['controller_p50_us']:.0f} us, "
          f"p99 {r['controller_p99_us']:.0f} us")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
