"""Benchmark of the rig loop: ``python -m rig.bench [--quick] [--seconds S] [--out FILE]``.

1. Frame-to-command latency: :meth:`rig.loop.RigLoop.process` (perception, Kalman, sweep
   controller, actuator command) on 2048x1140 frames of a rolling shot rendered by the
   synthetic overhead camera, with the ball tracker on one thread; percentiles of the total
   and of each part. Goal (issue 5): p99 <= 2 ms.
2. Real time: the same frames replayed at 118 fps (the thesis camera) for ``seconds`` through
   the threaded runner (camera thread, bounded queue, processing thread); the goal is zero
   dropped frames.

When the synthetic camera or the tracker cannot be built here, the truth-plus-noise path is
measured instead, and the report says so. Speed is measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

from pipeline.camera.synthetic import SyntheticCameraParams
from pipeline.control.sweep import SweepController
from pipeline.io import write_json
from pipeline.playfield import load_playfield
from pipeline.profile import load_profile
from pipeline.shots.scenario import start_shot
from pipeline.sim.game import PinballGame
from rig.actuators.sim import SimActuator
from rig.cameras.sim import ReplayCamera, SimCamera
from rig.loop import RigLoop, ThreadedRunner, latency_percentiles
from rig.perception import SimCameraSpec, TruthNoisePerception, sim_tracker_path

OUT = Path("reports/bench/rig_loop.json")
GOAL_P99_US = 2000.0
RATE_HZ = 118.0  # the thesis camera's top rate: the loop's hardest real-time case
PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


def bench_profile():
    """The project's loop profile at the bench's 118 Hz."""
    return load_profile(PARAMS).model_copy(update={"camera_hz": RATE_HZ})


class _Rearmed(SweepController):
    """The sweep controller, armed again every ``every`` frames (one replayed shot)."""

    def __init__(self, *args, every: int, **kw):
        super().__init__(*args, **kw)
        self.every = every

    def decide(self, t_ns, frame, state, period_s):
        if frame % self.every == 0:
            self.reset()
        return super().decide(t_ns, frame, state, period_s)


def shot_frames(n: int, rate_hz: float, renderer=None, seed: int = 0) -> list:
    """``n`` frames of a ramp_middle rolling shot around its flip (the controller's busiest
    frames): rendered by ``renderer``, or truth-only without one."""
    pf = load_playfield("default")
    game = PinballGame(pf, seed=seed)
    start_shot(game, "ramp_middle")
    act = SimActuator(game, seed=seed)
    cam = SimCamera(game, act, rate_hz)
    ctl = SweepController(pf, 0.04, lead_frames=1)
    loop = RigLoop(TruthNoisePerception(0.0, seed), ctl, act, bench_profile())
    frames = []
    # Find the flip on truth-only frames first, then film the n frames around it.
    while not act.fired and game.t < 4.0:
        loop.process(cam.grab())
    flip_t = act.fired[0].t_s if act.fired else game.t
    game = PinballGame(pf, seed=seed)
    start_shot(game, "ramp_middle")
    act = SimActuator(game, seed=seed)
    cam = SimCamera(game, act, rate_hz)
    t0 = max(0.0, flip_t - 0.5 * n / rate_hz)
    while cam.next_edge_s() < t0:
        cam.grab()
    cam.renderer = renderer
    for _ in range(n):
        frames.append(cam.grab())
    return frames


def _loop(perception, every: int) -> RigLoop:
    pf = load_playfield("default")
    act = SimActuator(PinballGame(pf, seed=0))
    ctl = _Rearmed(pf, 0.04, every=every)
    return RigLoop(perception, ctl, act, bench_profile(), keep_records=False, clock_every=0)


def bench(seconds: float = 60.0, frames: int = 64, passes: int = 5, seed: int = 0) -> dict:
    """Latency of ``process(frame)`` over ``passes`` x ``frames`` frames, then ``seconds``
    of the threaded runner at 118 fps replaying them; returns the report."""
    path = "tracker"
    try:
        # The stages' path: a GMM fitted here as the background stage fits it, and the
        # tracker as the loop profile builds it (no rim-bias measurement: latency only).
        profile = bench_profile()
        rim = profile.perception.rim_bias.model_copy(update={"correct": False})
        profile = profile.model_copy(
            update={"perception": profile.perception.model_copy(update={"rim_bias": rim})}
        )
        camera = SyntheticCameraParams(fps=RATE_HZ).model_dump_json(exclude={"fps"})
        renderer, perception = sim_tracker_path(SimCameraSpec("default", camera, seed, ""), profile)
    except Exception as e:  # noqa: BLE001 - any failure to build means: measure the other path
        path, renderer, perception = f"truth_noise (tracker unavailable: {e})", None, None
    shot = shot_frames(frames, RATE_HZ, renderer, seed)
    if perception is None:
        perception = TruthNoisePerception(bench_profile().perception.sigma_m, seed)
    shape = list(shot[0].image.shape)

    # 1. one thread, frame after frame: the loop's own latency
    loop = _loop(perception, every=frames)
    k = 0
    for _ in range(passes):
        perception.reset()
        for f in shot:
            loop.process(dataclasses.replace(f, counter=k, t_ns=round(k * 1e9 / RATE_HZ)))
            k += 1
    lat = latency_percentiles(loop.latencies())
    # A latency means little for a tracker that loses the ball: how often it has it.
    perception.reset()
    seen = [f for f in shot if f.truth is not None and f.truth.ball_visible]
    found = sum(perception.measure(f).found for f in seen)
    # the loop without the tracker: truth-plus-noise on truth-only frames of the same shot
    bare = shot_frames(frames, RATE_HZ, None, seed)
    loop = _loop(TruthNoisePerception(bench_profile().perception.sigma_m, seed), every=frames)
    for k in range(passes * frames):
        f = bare[k % frames]
        loop.process(dataclasses.replace(f, counter=k, t_ns=round(k * 1e9 / RATE_HZ)))
    lat_truth = latency_percentiles(loop.latencies())

    # 2. threaded runner, 118 fps replay
    perception.reset()
    loop = _loop(perception, every=frames)
    cam = ReplayCamera(shot, RATE_HZ, count=int(seconds * RATE_HZ))
    out = ThreadedRunner(loop, cam, queue_size=8).run()
    threaded = {
        "seconds": seconds,
        "rate_hz": RATE_HZ,
        "frames": out["frames"],
        "expected_frames": int(seconds * RATE_HZ),
        "dropped_frames": out["dropped_frames"],
        "queue_overflow": out["queue_overflow"],
        "max_queue": out["max_queue"],
        "fired": out["fired"],
        "latency_us": out["latency_us"],
        "wall_s": out["wall_s"],
    }
    return {
        "perception": path,
        "image_shape": shape,
        "ball_found": {"frames_with_ball": len(seen), "found": int(found)},
        "frames_per_pass": frames,
        "process_latency_us": lat,
        "process_latency_truth_noise_us": lat_truth,
        "goal_p99_us": GOAL_P99_US,
        "goal_met": bool(lat["total_us"]["p99"] <= GOAL_P99_US),
        "threaded": threaded,
        "zero_dropped": threaded["dropped_frames"] == 0 and threaded["queue_overflow"] == 0,
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rig.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10 s of real time instead of 60")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    seconds = args.seconds or (10.0 if args.quick else 60.0)
    t = time.perf_counter()
    r = bench(seconds=seconds)
    write_json(args.out, r)
    tot = r["process_latency_us"]["total_us"]
    th = r["threaded"]
    print(
        f"rig loop ({r['perception'].split(' ')[0]}, {r['image_shape'][1]}x{r['image_shape'][0]}):"
        f" frame-to-command p50 {tot['p50']:.0f} us, p99 {tot['p99']:.0f} us (goal <= "
        f"{GOAL_P99_US:.0f}: {'met' if r['goal_met'] else 'NOT met'}); {th['seconds']:.0f} s at "
        f"{th['rate_hz']:.0f} fps: {th['frames']}/{th['expected_frames']} frames, "
        f"{th['dropped_frames']} dropped, {th['queue_overflow']} overflow; ball found in "
        f"{r['ball_found']['found']}/{r['ball_found']['frames_with_ball']} frames "
        f"({time.perf_counter() - t:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
