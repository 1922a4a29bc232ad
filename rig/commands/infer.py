"""``rig infer``: the thesis' inference mode, a dry run of a controller bundle on a recording
or a live stream, with the bundle's loop profile. It opens no actuator and hands the loop
none: nothing can be pressed.

On a recording it refuses one that is damaged, cut or unclosed unless ``--accept-partial``,
and says when its pixels are not the live loop's (JPEG images, images of only some frames),
as ``rig replay`` does (rig/commands/replay.py)."""

from __future__ import annotations

import sys

from rig.commands.common import (
    load_controller,
    loop_profile,
    make_controller,
    make_recorder,
    open_source,
    perception_kind,
    playfield_of,
    starts_of,
    target_of,
)
from rig.commands.replay import check_recording_source, pixels_only
from rig.recorder import shutdown_guard


def run(args) -> int:
    """Decide on every frame, print the decisions, optionally record them."""
    from rig.commands.stream import dry_loop

    if args.controller == "sweep" and args.predictor is None:
        # The sweep controller needs no predictor: the loop of --params.
        bundle, profile = None, loop_profile(args)
        playfield = playfield_of(args, profile.playfield)
    else:
        bundle, playfield = load_controller(args)
        target_of(args, playfield)
        profile = bundle.profile
        if args.controller == "sweep":
            # Not ignored, but only half used: say which half.
            print(
                f"note: --controller sweep predicts nothing: --predictor {args.predictor} "
                "gives only the loop profile it was trained under (instead of --params')",
                file=sys.stderr,
            )
    controller = make_controller(args, playfield, profile, bundle)
    if args.camera == "sim":
        return _live_sim(args, playfield, profile, controller)
    report = None
    if args.camera.startswith("file:"):
        report = check_recording_source(args.camera[5:], args.accept_partial, "runs on")
    if args.camera.startswith("file:") and args.mapping is None:
        from pathlib import Path

        from rig.session import MAPPING_NAME

        beside = Path(args.camera[5:]) / MAPPING_NAME
        if beside.is_file():
            args.mapping = str(beside)  # a rendered simulator recording carries its mapping
    source, _ = open_source(args, None, profile)  # a file or a live camera; no actuator
    notes = pixels_only(source, report, perception_kind(args, profile, note=False))
    # A dry run keeps no real time (thesis 4.3): its recorder may wait instead of drop.
    recorder = make_recorder(args, {"command": "infer", "camera": args.camera}, lockstep=True)
    with shutdown_guard(None, recorder):
        try:
            loop, reason, segments = dry_loop(
                args, source, controller, profile, playfield, recorder, args.frames
            )
        finally:
            source.camera.close()
    fires = [(r, s) for r, s in zip(loop.records, segments, strict=True) if r.fire]
    print(
        f"rig infer: {loop.frames} frames ({reason}), {sum(r.found for r in loop.records)} with "
        f"the ball, {len(fires)} fire decisions, nothing actuated"
    )
    for r, shot in fires:
        why = f" [{r.stale}]" if r.stale else ""
        print(
            f"  shot {shot} frame {r.counter}: fire {r.output} at edge {r.fire_frame} + "
            f"{r.delay_s * 1e3:.3f} ms, hold {r.hold_s:.2f} s ({r.reason}){why}"
        )
    for note in notes:
        print(f"rig infer: {note}", file=sys.stderr)
    if report is not None and not report.ok:
        print(f"rig infer: partial recording accepted: {report.message}", file=sys.stderr)
    return 0


def _live_sim(args, playfield, profile, controller) -> int:
    """Rolling shots on the simulator with the loop in dry run: the simulated actuator only
    runs the game's clock; the loop sends it nothing, so the ball rolls off the bat."""
    from pipeline.shots.schema import STARTS
    from rig.commands.common import sim_rig
    from rig.session import shot_seed

    rig = sim_rig(args, profile, playfield, "sim")
    starts = starts_of(args, STARTS)
    decided = flips = 0
    for i in range(args.shots):
        start = starts[i % len(starts)]
        seed = shot_seed(args.seed or 0, "infer", args.target, start, i // len(starts))
        shot = rig.shot(start, controller, seed, dry_run=True)
        decided += sum(r.fire for r in shot.records)
        flips += shot.fire is not None
    print(
        f"rig infer: {args.shots} simulated shots in dry run, {decided} fire decisions, "
        f"{flips} flips, nothing actuated"
    )
    if flips:
        raise RuntimeError(f"a dry run flipped {flips} times: the loop sent commands")
    return 0
