"""``rig infer``: the thesis' inference mode, a dry run of a controller on a recording or a
live stream. It opens no actuator and hands the loop none: nothing can be pressed."""

from __future__ import annotations

from rig.commands.common import make_controller, make_recorder, open_source
from rig.recorder import shutdown_guard


def run(args) -> int:
    """Decide on every frame, print the decisions, optionally record them."""
    from pipeline.playfield import load_playfield
    from rig.commands.stream import dry_loop

    playfield = load_playfield(args.playfield)
    controller = make_controller(args, playfield)
    if args.camera == "sim":
        return _live_sim(args, playfield, controller)
    source, _ = open_source(args, None)  # a file or a live camera; no actuator is opened
    # A dry run keeps no real time (thesis 4.3): its recorder may wait instead of drop.
    recorder = make_recorder(args, {"command": "infer", "camera": args.camera}, lockstep=True)
    with shutdown_guard(None, recorder):
        try:
            loop, reason, _ = dry_loop(args, source, controller, playfield, recorder, args.frames)
        finally:
            source.camera.close()
    fires = [r for r in loop.records if r.fire]
    print(
        f"rig infer: {loop.frames} frames ({reason}), {sum(r.found for r in loop.records)} with "
        f"the ball, {len(fires)} fire decisions, nothing actuated"
    )
    for r in fires:
        why = f" [{r.stale}]" if r.stale else ""
        print(
            f"  frame {r.counter}: fire {r.output} at edge {r.fire_frame} + "
            f"{r.delay_s * 1e3:.3f} ms, hold {r.hold_s:.2f} s ({r.reason}){why}"
        )
    return 0


def _live_sim(args, playfield, controller) -> int:
    """Rolling shots on the simulator with the loop in dry run: the simulated actuator only
    runs the game's clock; the loop sends it nothing, so the ball rolls off the bat."""
    from pipeline.shots.schema import STARTS
    from rig.commands.shots import run_sim_shots

    starts = args.starts.split(",") if args.starts else list(STARTS)
    results, _ = run_sim_shots(args, playfield, lambda i: controller, starts, dry_run=True)
    flips = sum(r.fired for r in results)
    decided = sum(r.decided for r in results)
    print(
        f"rig infer: {len(results)} simulated shots in dry run, {decided} fire decisions, "
        f"{flips} flips, nothing actuated"
    )
    if flips:
        raise RuntimeError(f"a dry run flipped {flips} times: the loop sent commands")
    return 0
