"""Benchmark of the simulator's hot paths: ``python -m pipeline.bench [--quick]``.

Measures physics steps per second and the real-time factor (simulated seconds per wall
second spent in ``PinballGame.advance``; the factor with the scripted player's own time
included is reported beside it) on the full default table, in one process and in two at
once, and decision steps per second of the Gymnasium environment with feature and pixel
observations (random actions drawn beforehand). Writes
``reports/bench/sim.json`` and prints a table with the goals and whether they are met; then
the other hot paths (``SUITES``): ``vision.json`` (tracker, render), ``mpc.json`` (one MPC
decision, predictors) and ``rig.json`` (rig loop latency, firmware fire times, emulated loop).

Speed is measured here and only here, never asserted in a test: these machines are shared.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from pipeline.io import write_json
from pipeline.sim import events as ev
from pipeline.sim.game import PinballGame
from pipeline.sim.parallel import run_parallel
from pipeline.sim.realtime import run_headless
from pipeline.sim.scripted import ScriptedPlayer

OUT = Path("reports/bench/sim.json")
RL_OUT = Path("reports/bench/rl.json")
GOAL_REAL_TIME = 500.0  # x real time per core at 1 kHz physics
GOAL_FEATURES_STEPS = 10_000.0  # features-env decision steps per second per core
CHUNK_S = 0.2  # simulated seconds between checks of the wall clock and the workload
STUCK_S, STUCK_MOVE_M = 2.0, 0.005  # a ball that moved less than this for this long is stuck
WORKLOADS = {
    # The thesis' collection scenario: balls roll down the ramp onto the left flipper and the
    # scripted player flips at them; a drained ball is dropped again. The ball is always in
    # play and the flippers are used: the workload the goal is judged on.
    "ball_in_play": "ramp drops onto the left flipper, scripted flips, re-dropped on drain",
    # Whole scripted games: plunges, flips, drains, the ball waiting on the plunger.
    "game": "scripted games from the plunger, restarted at game over",
}


def measure_sim(
    seed: int, workload: str = "ball_in_play", playfield: str = "default", wall_s: float = 3.0
) -> dict:
    """Run ``workload`` for at least ``wall_s`` wall seconds; steps/s and x real time."""
    game = PinballGame(playfield, seed=seed)
    player = ScriptedPlayer(np.random.default_rng([seed, 1]))
    in_play = [0, 0]  # decisions with the ball in play, all decisions

    def policy(g: PinballGame) -> None:
        # A ball waiting on the plunger is on the table but not in play (and costs little).
        in_play[0] += g.ball_in_play and not _on_plunger(g)
        in_play[1] += 1
        player(g)

    def serve() -> None:
        if workload == "game":
            game.start()
        else:
            game.drop("left.upper")

    # The simulator's own time: inside game.advance (physics, rules, events). The scripted
    # player's thinking and this loop's bookkeeping are counted separately.
    phys_wall = [0.0]
    advance = game.advance

    def timed_advance(seconds: float):
        t = time.perf_counter()
        try:
            return advance(seconds)
        finally:
            phys_wall[0] += time.perf_counter() - t

    game.advance = timed_advance
    serve()
    steps = flips = drains = 0
    stuck: list[tuple[float, float]] = []  # where balls lodged, for the physics' owners
    still_since, last_pos = 0.0, (np.nan, np.nan)
    t0 = time.perf_counter()
    wall = 0.0
    while wall < wall_s:
        run = run_headless(game, CHUNK_S, policy, stop_on_game_over=False)
        steps += run.steps
        for e in run.events:
            flips += e.kind == ev.FLIPPER and e.detail == "pressed"
            drains += e.kind == ev.DRAIN
        # A ball lodged somewhere (a real machine would run its ball search) would turn the
        # rest of the run into a benchmark of a resting ball: serve a new one instead.
        x, y, _, _ = game.ball_state()
        if np.hypot(x - last_pos[0], y - last_pos[1]) < STUCK_MOVE_M:
            still_since += run.sim_s
        else:
            still_since, last_pos = 0.0, (x, y)
        lodged = still_since >= STUCK_S and not _on_plunger(game)
        if lodged:
            stuck.append((round(x, 3), round(y, 3)))
        if (
            lodged
            or (workload == "game" and game.game_over)
            or (workload == "ball_in_play" and any(e.kind == ev.DRAIN for e in run.events))
        ):
            serve()
            still_since, last_pos = 0.0, (np.nan, np.nan)
        wall = time.perf_counter() - t0
    sim_s = steps * game.dt
    return {
        "workload": workload,
        "steps": steps,
        "sim_s": sim_s,
        "wall_s": wall,
        "sim_wall_s": phys_wall[0],
        "steps_per_s": steps / phys_wall[0],
        "x_real_time": sim_s / phys_wall[0],
        "x_real_time_with_player": sim_s / wall,
        "ball_in_play_fraction": in_play[0] / max(1, in_play[1]),
        "flips_per_sim_min": 60 * flips / sim_s,
        "drains": drains,
        "stuck_balls_reserved": len(stuck),
        "stuck_at": stuck[:10],
        "dt": game.dt,
    }


def _on_plunger(game: PinballGame) -> bool:
    x, y, _, _ = game.ball_state()
    rx, ry = game.pf.plunger.ball_rest
    return bool(np.hypot(x - rx, y - ry) < 0.03)


def measure_env(obs: str, wall_s: float = 3.0) -> dict:
    """Decision steps per second of ``pinball/Pinball-v0`` with random actions."""
    try:
        import gymnasium as gym

        import pipeline.sim  # noqa: F401  (registers the environment)

        env = gym.make("pinball/Pinball-v0", obs=obs)
    except Exception as e:  # the env is optional here: report why it was skipped
        return {"obs": obs, "skipped": f"{type(e).__name__}: {e}"}
    try:
        env.reset(seed=0)
        # Random actions drawn beforehand: the sampler is the agent's cost, not the env's.
        actions = np.random.default_rng(0).integers(env.action_space.n, size=100).tolist()
        steps = episodes = 0
        t0 = time.perf_counter()
        wall = 0.0
        while wall < wall_s:
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                steps += 1
                if terminated or truncated:
                    env.reset()
                    episodes += 1
            wall = time.perf_counter() - t0
    finally:
        env.close()
    return {"obs": obs, "steps": steps, "episodes": episodes, "wall_s": wall,
            "steps_per_s": steps / wall}  # fmt: skip


def machine() -> dict:
    """What the numbers were measured on."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        model = platform.processor()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()

    def version(pkg: str) -> str | None:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    return {
        "cpu_model": model,
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "pymunk": version("pymunk"),
        "numpy": version("numpy"),
        "gymnasium": version("gymnasium"),
    }


def run_bench(quick: bool = False, playfield: str = "default") -> dict:
    """All measurements; ``quick`` shortens each to a fraction of a second (smoke test)."""
    wall = 0.3 if quick else 3.0
    single = {w: measure_sim(0, w, playfield, wall) for w in WORKLOADS}
    pair = run_parallel(measure_sim, [1, 2], processes=2, workload="ball_in_play",
                        playfield=playfield, wall_s=wall)  # fmt: skip
    envs = {obs: measure_env(obs, wall) for obs in ("features", "pixels")}
    head = single["ball_in_play"]
    per_proc = [p["x_real_time"] for p in pair]
    feat = envs["features"].get("steps_per_s")
    goals = {
        "x_real_time_per_core": {
            "goal": GOAL_REAL_TIME,
            "single_process": head["x_real_time"],
            "two_processes_min": min(per_proc),
            "met": head["x_real_time"] >= GOAL_REAL_TIME and min(per_proc) >= GOAL_REAL_TIME,
        },
        "features_env_steps_per_s_per_core": {
            "goal": GOAL_FEATURES_STEPS,
            "measured": feat,
            "met": None if feat is None else feat >= GOAL_FEATURES_STEPS,
        },
    }
    return {
        "quick": quick,
        "playfield": playfield,
        "workloads": WORKLOADS,
        "machine": machine(),
        "sim_one_process": single,
        "sim_two_processes": {
            "per_process": pair,
            "aggregate_steps_per_s": sum(p["steps_per_s"] for p in pair),
            "aggregate_x_real_time": sum(per_proc),
        },
        "env": envs,
        "goals": goals,
    }


def table(result: dict) -> str:
    """The result as a plain-text table."""
    rows = [("measurement", "steps/s", "x real time", "notes")]
    for w, m in result["sim_one_process"].items():
        rows.append((f"sim {w}, 1 process", f"{m['steps_per_s']:,.0f}", f"{m['x_real_time']:.0f}",
                     f"{m['x_real_time_with_player']:.0f}x with the scripted player; "
                     f"ball in play {m['ball_in_play_fraction']:.0%}, "
                     f"{m['flips_per_sim_min']:.0f} flips/min, "
                     f"{m['stuck_balls_reserved']} stuck"))  # fmt: skip
    two = result["sim_two_processes"]
    rows.append(("sim ball_in_play, 2 processes", f"{two['aggregate_steps_per_s']:,.0f}",
                 f"{two['aggregate_x_real_time']:.0f}", "aggregate"))  # fmt: skip
    for i, p in enumerate(two["per_process"]):
        rows.append((f"  process {i}", f"{p['steps_per_s']:,.0f}", f"{p['x_real_time']:.0f}", ""))
    for obs, m in result["env"].items():
        if "skipped" in m:
            rows.append((f"env {obs}", "-", "-", f"skipped: {m['skipped'][:60]}"))
        else:
            rows.append((f"env {obs}", f"{m['steps_per_s']:,.0f}", "-", "decision steps"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) if i in (0, 3) else c.rjust(w)
                       for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()
             for r in rows]  # fmt: skip
    g = result["goals"]
    rt, fe = g["x_real_time_per_core"], g["features_env_steps_per_s_per_core"]
    lines.append("")
    lines.append(f"goal >= {rt['goal']:.0f}x real time per core at 1 kHz: "
                 f"{'met' if rt['met'] else 'NOT met'} "
                 f"({rt['single_process']:.0f}x alone, {rt['two_processes_min']:.0f}x "
                 "per process of two)")  # fmt: skip
    met = {True: "met", False: "NOT met", None: "not measured (env unavailable)"}[fe["met"]]
    lines.append(f"goal >= {fe['goal']:,.0f} features-env steps/s per core: {met}")
    m = result["machine"]
    lines.append(f"machine: {m['cpu_model']} ({m['cpus_usable']} usable CPUs), "
                 f"Python {m['python']}, pymunk {m['pymunk']}")  # fmt: skip
    return "\n".join(lines)


def run_rl_bench(quick: bool = False) -> dict:
    """Env + learner throughput of our DQN (samples/s), features and pixels, 1 and 4 envs."""
    from pipeline.rl.dqn import benchmark

    n = 1_000 if quick else 6_000
    cases = [("features", 1, "sync"), ("features", 4, "sync"), ("features", 4, "async"),
             ("pixels", 1, "sync")]  # fmt: skip
    rows = []
    for obs, envs, mode in cases:
        samples = n if obs == "features" else n // 4
        rows.append(benchmark(obs, envs, samples, vectorization=mode))
    return {"quick": quick, "machine": machine(), "dqn": rows}


# The other hot paths, one JSON report each: (file, [(key, "module:function", full kwargs,
# --quick kwargs)]). Each function returns its figures beside their goals; imported lazily so
# that the simulator bench runs even where a part (e.g. the AVR toolchain) is missing.
SUITES: list[tuple[str, list[tuple[str, str, dict, dict]]]] = [
    ("vision.json", [
        ("tracker", "pipeline.vision.bench:bench", {},
         {"frames": 10, "background_frames": 20, "passes": 2}),
        ("render", "pipeline.camera.synthetic:bench", {"frames": 200}, {"frames": 20}),
        # The learned peer (stage learned_tracker): whether it fits the loop's budget.
        ("learned", "pipeline.vision.learned:bench", {}, {"frames": 10}),
    ]),
    ("mpc.json", [
        ("decision", "pipeline.control.bench:bench", {}, {"samples": 300}),
        ("predictors", "pipeline.models.bench:bench", {}, {"repeats": 200}),
    ]),
    ("rig.json", [
        ("loop", "rig.bench:bench", {}, {"seconds": 5.0, "frames": 16, "passes": 2}),
        ("firmware", "rig.actuators.bench:bench", {}, {}),
        ("emulated", "rig.actuators.emulated_bench:bench", {}, {}),
    ]),
]  # fmt: skip


def run_suites(out_dir: Path, quick: bool = False, only: set[str] | None = None) -> dict[str, Path]:
    """Run the suites of ``SUITES`` (those named in ``only``, e.g. ``{"mpc.json"}``, or all);
    a part that fails is reported with its error, not lost."""
    import importlib
    import traceback

    written = {}
    for name, parts in SUITES:
        if only is not None and name not in only:
            continue
        result: dict = {"quick": quick, "machine": machine()}
        for key, target, full, short in parts:
            module, func = target.split(":")
            try:
                result[key] = getattr(importlib.import_module(module), func)(
                    **(short if quick else full)
                )
            except Exception as e:  # noqa: BLE001 - one broken part must not hide the others
                result[key] = {"error": f"{type(e).__name__}: {e}"}
                traceback.print_exc()
            print(f"{name}: {key} done")
        write_json(out_dir / name, result)
        written[name] = out_dir / name
    return written


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m pipeline.bench [--quick] [--out FILE] [--playfield NAME]``."""
    ap = argparse.ArgumentParser(prog="pipeline.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a fraction of a second per measurement")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--playfield", default="default")
    ap.add_argument(
        "--suites",
        default="all",
        help="comma-separated reports besides sim/rl: "
        + ",".join(n for n, _ in SUITES)
        + " (default all; 'none' for the simulator only)",
    )
    args = ap.parse_args(argv)
    names = {n for n, _ in SUITES}
    only = (
        names
        if args.suites == "all"
        else set()
        if args.suites == "none"
        else set(args.suites.split(","))
    )
    if only - names:
        ap.error(f"--suites: unknown {sorted(only - names)}; choose from {sorted(names)}")
    result = run_bench(args.quick, args.playfield)
    write_json(args.out, result)
    print(table(result))
    print(f"written: {args.out}")
    rl = run_rl_bench(args.quick)
    out = args.out.with_name(RL_OUT.name)
    write_json(out, rl)
    print("\nDQN (acting + env + learning), samples/s:")
    for r in rl["dqn"]:
        print(
            f"  {r['obs']:8} {r['num_envs']} env(s) {r['vectorization']:5}  "
            f"{r['samples_per_s']:8,.0f}"
        )
    print(f"written: {out}")
    for path in run_suites(args.out.parent, args.quick, only).values():
        print(f"written: {path}")
    return 0


if __name__ == "__main__":
    from pipeline.cli import exit_code

    sys.exit(exit_code("bench", main))
