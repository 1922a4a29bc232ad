"""Shots through the rig loop: what ``rig collect`` (sample collection mode) and ``rig
control`` (real-time control mode) share.

On the simulator (``--camera sim --actuator sim``) each shot is one rolling shot of the
thesis' scenario run by :func:`rig.loop.run_sim_shot`, the loop the collect stage uses too.
On hardware the loop runs under :class:`rig.loop.ThreadedRunner` on the live camera until
``--shots`` flips have fired (balls are fed by the machine or a person) or Ctrl-C; every
exit releases all outputs first, then flushes the recording.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rig.commands.common import (
    CommandError,
    make_perception,
    make_recorder,
    make_renderer,
    make_tracker,
    open_source,
)
from rig.commands.stream import Prepended
from rig.recorder import RecordingTap, shutdown_guard

MAPPING_NAME = "mapping.yaml"  # beside a rendered recording: its camera's exact mapping


@dataclass
class ShotResult:
    """One shot as the commands report it."""

    index: int
    start: str
    fired: bool
    flip_time: float  # s on the camera clock (NaN: never fired)
    delay_s: float  # after the sync edge (NaN: never fired)
    end: str
    frames: int
    decided: int = 0  # frames on which the controller decided to fire
    error_m: float | None = None  # e_d of the launch line to the target (control only)
    hit: bool | None = None


def launch_error(shot, playfield, target: str) -> float | None:
    """e_d (eq 5.9, m) of ``shot``'s measured launch line to ``target``; None when the shot
    has no usable launch (never fired, too few launch frames). Judged as the evaluate
    stage judges (:func:`pipeline.control.evaluation.launch_error`, the label stage's
    segmentation and Deming fit)."""
    from pipeline.control.evaluation import launch_error as judge
    from pipeline.control.mpc import target_point
    from pipeline.shots.labels import LabelParams

    if shot.fire is None:
        return None
    lp = LabelParams()
    error, flag = judge(
        shot.records, shot.fire.t_s, target_point(target, playfield), playfield, lp.launch(),
        lp.delta,
    )  # fmt: skip
    return None if flag else error


def run_sim_shots(
    args,
    playfield,
    controller_for: Callable[[int], object],
    starts: list[str],
    target: str | None = None,
    dry_run: bool = False,
) -> tuple[list[ShotResult], dict | None]:
    """``args.shots`` rolling shots on the simulator, shot i from ``starts[i % n]`` with
    ``controller_for(i)``; recorded into ``--record`` when given. ``dry_run``: the
    controller decides but the loop sends nothing (the flipper never moves)."""
    from rig.loop import run_sim_shot, shot_seeds
    from rig.perception import TrackerPerception, TruthNoisePerception

    actuator = getattr(args, "actuator", "sim")
    if actuator not in ("sim", "simavr"):
        raise CommandError(
            f"--camera sim presses a simulated table: use --actuator sim or simavr (the "
            f"firmware in the loop), not {actuator}"
        )
    rate = args.fps or 118.0
    renderer = make_renderer(args, playfield, rate)
    kind = getattr(args, "perception", "auto")
    tracker = None
    if kind == "tracker" or (kind == "auto" and renderer is not None):
        if renderer is None:
            raise CommandError(
                "--perception tracker on the simulator needs pixels: add --render WxH"
            )
        shape = (renderer.model.image_height, renderer.model.image_width)
        tracker = TrackerPerception(make_tracker(args, shape, playfield, renderer))
    recorder = make_recorder(
        args,
        {"command": args.command, "camera": "sim", "actuator": actuator, "rate_hz": rate},
        lockstep=True,
    )
    tap = None if recorder is None else RecordingTap(recorder)
    if recorder is not None and renderer is not None:
        # The rendering camera's exact mapping, for `rig replay` of this recording.
        from pipeline.camera.mapping import PlayfieldMapping

        PlayfieldMapping.from_pose(renderer.model).save(recorder.path / MAPPING_NAME)
    results = []
    summary = None
    with shutdown_guard(None, recorder) as interrupt:
        for i in range(args.shots):
            interrupt.check()
            seed = args.seed + i
            if tracker is not None:
                perception = tracker  # reset by the loop at each shot
                renderer.reseed(seed)
            else:
                perception = TruthNoisePerception(seed=shot_seeds(seed)[1])
            if tap is not None:
                tap.shot = i
                perception = tap.perception(perception)
            shot = run_sim_shot(
                playfield,
                starts[i % len(starts)],
                controller_for(i),
                seed,
                perception=perception,
                camera_hz=rate,
                renderer=renderer,
                sink=tap,
                dry_run=dry_run,
                actuator=actuator,
            )
            fire = shot.fire
            res = ShotResult(
                i,
                shot.start,
                fire is not None,
                fire.t_s if fire is not None else math.nan,
                fire.delay_s if fire is not None else math.nan,
                shot.end,
                len(shot.records),
                decided=sum(r.fire for r in shot.records),
            )
            if target is not None:
                res.error_m = launch_error(shot, playfield, target)
                if res.error_m is not None:
                    half = playfield.targets[target].width / 2
                    res.hit = abs(res.error_m) <= half
            results.append(res)
            print(_shot_line(res), flush=True)
    if recorder is not None:
        summary = recorder.close()
    return results, summary


class Continuous:
    """A stream whose counter and clock never run back: a recording of several simulated
    shots (each a new game from counter 0) replayed as one live camera would deliver it."""

    def __init__(self, camera):
        self.camera = camera
        self._counter_offset = 0
        self._t_offset = 0
        self._last: tuple[int, int] | None = None

    def __getattr__(self, name: str):
        return getattr(self.camera, name)

    def grab(self):
        import dataclasses

        frame = self.camera.grab()
        if frame is None:
            return None
        if self._last is not None and frame.counter + self._counter_offset <= self._last[0]:
            self._counter_offset = self._last[0] + 1 - frame.counter
            self._t_offset = self._last[1] + 1_000_000 - frame.t_ns
        counter, t_ns = frame.counter + self._counter_offset, frame.t_ns + self._t_offset
        self._last = (counter, t_ns)
        return dataclasses.replace(frame, counter=counter, t_ns=t_ns)

    def close(self) -> None:
        self.camera.close()


def run_hardware_shots(args, playfield, controller) -> dict:
    """The real-time loop on a live camera and actuator until ``args.shots`` flips fired."""
    from rig.loop import RigLoop, ThreadedRunner

    source, actuator = open_source(args, args.actuator, pace=True)
    recorder = make_recorder(
        args,
        {"command": args.command, "camera": args.camera, "actuator": args.actuator},
    )
    with shutdown_guard(actuator, recorder) as interrupt:
        first = source.camera.grab()
        if first is None:
            raise CommandError(f"camera {args.camera} delivered no frame")
        perception = make_perception(args, first, playfield, source.renderer)
        camera = Continuous(Prepended(source.camera, first))
        tap = None
        if recorder is not None:
            tap = RecordingTap(recorder)
            camera = tap.camera(camera)
        commanded = actuator if tap is None else tap.actuator(actuator)
        loop = RigLoop(perception, controller, commanded, source.period_s, sink=tap)
        shots = args.shots

        def stop(rec) -> str | None:
            interrupt.check()
            if rec.fired and controller is not None:
                controller.reset()  # one flip per ball; the next ball is a new shot
                if tap is not None:
                    tap.shot += 1
            return "shots" if loop.fired >= shots else None

        if tap is not None:
            tap.shot = 0
        out = ThreadedRunner(loop, camera).run(stop=stop, duration_s=args.seconds)
    print(
        f"rig {args.command}: {out['frames']} frames, {out['fired']} fired, "
        f"{out['dropped_frames']} dropped, stale {out['stale']} ({out['reason']})"
    )
    return out


def _shot_line(r: ShotResult) -> str:
    head = f"  shot {r.index:3d} {r.start:<12}"
    if not r.fired:
        return f"{head} no flip ({r.end}, {r.frames} frames, {r.decided} fire decisions)"
    line = f"{head} flip at {r.flip_time:.4f} s (+{r.delay_s * 1e3:.3f} ms), {r.end}"
    if r.error_m is not None:
        line += f", e_d {r.error_m / 0.0254:+.2f} in, {'hit' if r.hit else 'miss'}"
    return line
