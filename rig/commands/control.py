"""``rig control``: the thesis' real-time control mode. The controller (MPC by default)
aims each shot at ``--target``; on the simulator each shot's measured launch line gives
its aim error e_d (eq 5.9) and a hit when the line crosses the target's face."""

from __future__ import annotations

from rig.commands.common import make_controller
from rig.commands.shots import run_hardware_shots, run_sim_shots


def run(args) -> int:
    """Aim ``--shots`` shots at ``--target``; prints each shot and the hit count."""
    from pipeline.playfield import load_playfield
    from pipeline.shots.schema import STARTS

    pf = load_playfield(args.playfield)
    if args.target not in pf.targets:
        from rig.commands.common import CommandError

        raise CommandError(f"--target {args.target}: playfield {pf.name} has {sorted(pf.targets)}")
    if args.camera != "sim":
        run_hardware_shots(args, pf, make_controller(args, pf))
        return 0
    starts = args.starts.split(",") if args.starts else list(STARTS)
    controller = make_controller(args, pf)  # one controller, reset by the loop each shot
    results, summary = run_sim_shots(args, pf, lambda i: controller, starts, target=args.target)
    fired = sum(r.fired for r in results)
    hits = sum(bool(r.hit) for r in results)
    scored = [r for r in results if r.error_m is not None]
    mean_in = sum(abs(r.error_m) for r in scored) / len(scored) / 0.0254 if scored else float("nan")
    print(
        f"rig control: target {args.target}, {len(results)} shots, {fired} fired, "
        f"{hits} hits, mean |e_d| {mean_in:.2f} in over {len(scored)} scored"
    )
    if summary is not None:
        print(
            f"recorded {summary['frames']} frames into {args.record}, dropped {summary['dropped']}"
        )
    return 0
