"""``rig collect``: the thesis' sample collection mode. The plan (params.yaml ``collect:``,
or the flags) says how many shots per start and split, each flipped by the sweep controller
at its own distance along the bat (spread evenly over ``--sweep``); everything is recorded
into ``--record`` in the form the collect stage reads (``collect.source: sessions``)."""

from __future__ import annotations

import math

from rig.commands.common import (
    CommandError,
    check_position,
    loop_profile,
    playfield_of,
    starts_of,
)
from rig.commands.shots import run_live_session, run_sim_session, shot_line


def plan_of(args):
    """The collection plan: params.yaml ``collect:`` with the flags' overrides."""
    from pipeline.params import load_section
    from rig.session import CollectPlan
    from stages.collect import CollectParams

    try:
        p = load_section(args.params, "collect", CollectParams)
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(f"--params {args.params}: {e}") from None
    lo, hi = args.sweep if args.sweep is not None else p.sweep_m
    train = p.train_shots if args.train_shots is None else args.train_shots
    val = p.validation_shots if args.validation_shots is None else args.validation_shots
    if train + val < 1:
        raise CommandError("--train-shots and --validation-shots make no shot")
    seed = p.seed if args.seed is None else args.seed
    return CollectPlan(seed, tuple(starts_of(args, p.starts)), train, val, (lo, hi), p.max_attempts)


def run(args) -> int:
    """Collect the plan's shots; prints one line per shot and where they were recorded."""
    from rig.session import collect_tasks

    refuse_controller_flags(args)
    profile = loop_profile(args)
    pf = playfield_of(args, profile.playfield)
    plan = plan_of(args)
    lo, hi = plan.sweep_m
    if not lo < hi:
        raise CommandError(f"--sweep LO HI needs LO < HI, got {lo:g} {hi:g}")
    check_position(pf, lo, "--sweep LO")
    check_position(pf, hi, "--sweep HI")
    tasks = collect_tasks(plan)
    if args.camera != "sim":
        return _hardware(args, profile, pf, tasks)
    from rig.commands.common import sim_rig
    from rig.session import collect_shot

    rig = sim_rig(args, profile, pf, args.actuator)

    def shoot(task, wrap, sink):
        rec = None if sink is None else (_Unclosed(), sink)
        return collect_shot(rig, task, None if rec is None else (lambda *_: rec))

    def line(task, out):
        row = out["row"]
        fired = math.isfinite(row["flip_time"])
        return shot_line(task.shot_id, task.start, fired, row["flip_time"], row["flip_delay"],
                         out["end"], out["frames"])  # fmt: skip

    facts = run_sim_session(args, rig, "collect", tasks, shoot, line)
    fired = sum(math.isfinite(r["row"]["flip_time"]) for r in facts["results"])
    print(f"rig collect: {len(tasks)} shots, {fired} flipped")
    return 0


CONTROLLER_FLAGS = ("controller", "target", "predictor", "mode", "position")


def refuse_controller_flags(args) -> None:
    """Collect flips every shot by the sweep controller at the plan's positions; a controller
    flag (control's and infer's) would be ignored, so it is refused."""
    given = [f"--{name}" for name in CONTROLLER_FLAGS if getattr(args, name, None) is not None]
    if given:
        raise CommandError(
            f"{' '.join(given)}: collect flips each shot by the sweep controller at the plan's "
            "positions (--sweep LO HI, --train-shots, --validation-shots); aim with `rig "
            "control`, dry-run with `rig infer`"
        )


class _Unclosed:
    """The session's recorder stays open across shots: a shot's close() is a no-op."""

    def close(self) -> None:
        pass


def _hardware(args, profile, pf, tasks) -> int:
    """The plan on a live camera and actuator: shot i flips at its own sweep position."""
    from pipeline.control.sweep import SweepController
    from rig.session import shot_row, track_rows

    def controller_for(i: int):
        return SweepController(
            pf, tasks[i].target_m, hold_s=profile.hold_s, lead_frames=profile.lead_frames
        )

    def row_for(i, task, records, fire_t, delay):
        source = "tracker" if records and not math.isnan(records[0].u) else "truth_noise"
        return shot_row(task, -1, fire_t, delay), track_rows(task.shot_id, records, fire_t, source)

    run_live_session(args, "collect", profile, pf, tasks, controller_for, row_for)
    return 0
