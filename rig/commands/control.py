"""``rig control``: the thesis' real-time control mode. The MPC of a controller bundle (the
train stage's MLP by default) aims each shot at ``--target``, with the loop profile the bundle
was trained under. On the simulator each shot is the evaluate stage's: the same seed gives
the same shot (``--trial`` and ``--seed`` name the evaluate stage's seed stream), judged by
its measured launch line (e_d, eq 5.9) and a hit within the target's tolerance."""

from __future__ import annotations

import math

from rig.commands.common import (
    CommandError,
    load_controller,
    make_controller,
    perception_kind,
    sim_rig,
    starts_of,
    target_of,
    with_perception,
)
from rig.commands.shots import run_live_session, run_sim_session, shot_line


def run(args) -> int:
    """Aim ``--shots`` shots at ``--target``; prints each shot and the hit count."""
    from pipeline.shots.schema import STARTS
    from rig.session import ControlTask, control_shot, shot_seed

    if args.controller != "mpc":
        raise CommandError("control aims with the MPC (--controller mpc); sweeps are collect's")
    bundle, pf = load_controller(args)
    target = target_of(args, pf)
    profile = bundle.profile
    if args.camera != "sim":
        return _hardware(args, bundle, with_perception(profile, perception_kind(args, profile)), pf)
    starts = starts_of(args, STARTS)
    seed = 0 if args.seed is None else args.seed
    tasks = []
    for i in range(args.shots):
        start, index = starts[i % len(starts)], i // len(starts)
        s = shot_seed(seed, args.trial, target, start, index)
        tasks.append(ControlTask(args.trial, bundle.name, args.mode, target, start, index, s,
                                 str(args.predictor or "datasets/models/mlp.npz")))  # fmt: skip
    rig = sim_rig(args, profile, pf, args.actuator)

    def shoot(task, wrap, sink):
        return control_shot(rig, task, wrap=wrap, sink=sink)

    def line(task, out):
        r = out["row"]
        return shot_line(tasks.index(task), task.start, r["fired"], r["flip_time"],
                         r["delay_s"], out["end"], len(out["records"]), r["error_in"],
                         r["hit"])  # fmt: skip

    facts = run_sim_session(args, rig, "control", tasks, shoot, line)
    rows = [r["row"] for r in facts["results"]]
    fired = sum(r["fired"] for r in rows)
    hits = sum(r["hit"] for r in rows)
    scored = [abs(r["error_in"]) for r in rows if math.isfinite(r["error_in"])]
    mean_in = sum(scored) / len(scored) if scored else float("nan")
    print(
        f"rig control: target {target}, {len(rows)} shots, {fired} fired, {hits} hits, "
        f"mean |e_d| {mean_in:.2f} in over {len(scored)} scored"
    )
    return 0


def _hardware(args, bundle, profile, pf) -> int:
    """``--shots`` aimed shots on a live camera and actuator, recorded for the evaluate
    stage to judge (``evaluate.sessions``)."""
    from pipeline.shots.schema import STARTS
    from rig.commands.shots import control_track

    starts = starts_of(args, STARTS) if args.starts else [""]
    controller = make_controller(args, pf, profile, bundle)
    plan = [(starts[i % len(starts)], args.target) for i in range(args.shots)]

    def row_for(i, shot, records, fire_t, delay):
        lat = [e.latency_us for e in getattr(controller, "log", []) if e.fire]
        row = {
            "shot": i, "start": shot[0], "target": shot[1], "model": bundle.name,
            "controller": args.mode, "seed": -1, "fired": True, "flip_time": fire_t,
            "delay_s": delay, "decision_latency_us": lat[-1] if lat else math.nan,
        }  # fmt: skip
        return row, control_track(i, records)

    run_live_session(args, "control", profile, pf, plan, lambda i: controller, row_for)
    return 0
