"""``rig collect``: the thesis' sample collection mode. Shots are flipped at swept positions
along the bat (the collect stage's SweepController), and everything is recorded."""

from __future__ import annotations

import numpy as np

from rig.commands.common import CommandError, make_controller
from rig.commands.shots import run_hardware_shots, run_sim_shots


def run(args) -> int:
    """Collect ``--shots`` shots; prints one line per shot and where they were recorded."""
    from pipeline.playfield import load_playfield
    from pipeline.shots.scenario import SweepController, sweep_positions
    from pipeline.shots.schema import STARTS

    pf = load_playfield(args.playfield)
    starts = args.starts.split(",") if args.starts else list(STARTS)
    unknown = [s for s in starts if s not in STARTS]
    if unknown:
        raise CommandError(f"--starts: unknown {unknown}; allowed: {','.join(STARTS)}")
    lo, hi = args.sweep
    if not 0 <= lo <= hi:
        raise CommandError(f"--sweep LO HI needs 0 <= LO <= HI, got {lo} {hi}")
    positions = sweep_positions(args.shots, lo, hi, np.random.default_rng(args.seed))
    if args.camera != "sim":
        args.controller, args.position = "sweep", float(positions[0])
        run_hardware_shots(args, pf, make_controller(args, pf))
        return 0
    results, summary = run_sim_shots(
        args, pf, lambda i: SweepController(pf, float(positions[i])), starts
    )
    fired = sum(r.fired for r in results)
    print(f"rig collect: {len(results)} shots, {fired} flipped")
    if summary is not None:
        print(
            f"recorded {summary['frames']} frames into {args.record}, dropped {summary['dropped']}"
        )
    return 0
