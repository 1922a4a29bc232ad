"""Benchmark of the vision hot paths (issue 3 item 8): ``python -m pipeline.vision.bench``.

At the camera's 2048x1140, on one OpenCV thread (the thesis ran its tracker on the CPU):
the tracked frame (the tracker alone over a stream of frames, as in the rig's loop: search
window or square and flipper zones), the full-frame acquisition (ball lost),
a Kalman step, the GMM build from 100 empty frames (GI normalisation and EM), and our
full-frame foreground step (the GMM's interval test) against OpenCV MOG2's ``apply`` on the
same frames. Render time is the camera's own bench
(``pipeline.camera.synthetic.bench``). Writes ``reports/bench/vision.json``.

Speed is measured here and only here, never asserted in a test: these machines are shared.
Each time is the median wall time (the tracked frame's: the best of several passes'
medians); beside it the median CPU time of the process (``*_cpu``), which a busy machine
inflates less, and the load average when the run began.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline.io import write_json

OUT = Path("reports/bench/vision.json")
GOALS = {
    "tracked_frame_ms": 0.3,
    "acquisition_ms": 3.0,
    "empty_frame_ms": 3.0,  # no ball in play: the whole-frame search, disc search included
    "kalman_step_us": 20.0,
    "gmm_build_s": 60.0,
    "mog2_over_ours": 10.0,  # at least
}


def _goal(value: float, key: str) -> dict:
    goal = GOALS[key]
    met = value >= goal if key == "mog2_over_ours" else value <= goal
    return {"value": float(value), "goal": goal, "met": bool(met)}


def _kalman_step_us(steps: int = 2000, clock=time.perf_counter) -> float:
    from pipeline.estimation.kalman import BallKalman

    kf = BallKalman()
    rng = np.random.default_rng(0)
    t = np.arange(steps) * 20_000_000
    xy = np.column_stack([0.3 + 0.5 * np.sin(t * 1e-9), 0.4 + 0.3 * np.cos(t * 1e-9)])
    xy += rng.normal(0.0, 0.001, xy.shape)
    start = clock()
    for k in range(steps):
        kf.update(int(t[k]) + 1, xy[k])
    return 1e6 * (clock() - start) / steps


def _track_pass(tracker, images, cpu) -> tuple[list[float], list[float]]:
    """One pass of ``tracker`` over ``images`` from a fresh start: (wall, CPU) seconds of
    each frame it tracked (searched around the last position and found the ball there)."""
    tracker.reset()
    wall, used = [], []
    for img in images:
        searching = tracker.last_uv is not None
        c0, start = cpu(), time.perf_counter()
        det = tracker.track(img)
        dt, dc = time.perf_counter() - start, cpu() - c0
        if searching and det.found and det.region is not None:
            wall.append(dt)
            used.append(dc)
    return wall, used


def _empty_pass(camera, gmm, seed: int, n: int = 40) -> tuple[list[float], list[float]]:
    """Wall times of the tracker over ``n`` frames of the table without a ball, one after
    another as the loop sees them, with the disc search and without it."""
    from pipeline.vision.evaluate import tracker_for
    from pipeline.vision.illumination import GainCompensated
    from pipeline.vision.tracker import TrackerParams

    images = [f.image for f in camera.empty_frames(n, seed=seed + 1)]
    out = []
    for disc_search in (True, False):
        tracker = tracker_for(camera, GainCompensated(gmm), TrackerParams(disc_search=disc_search))
        times = []
        for img in images:
            start = time.perf_counter()
            tracker.track(img)
            times.append(time.perf_counter() - start)
        out.append(times)
    return out[0], out[1]


def bench(frames: int = 120, background_frames: int = 100, seed: int = 0, passes: int = 12) -> dict:
    """Measure the vision hot paths on ``frames`` frames of synthetic play; returns the
    figures, each beside its goal with whether it is met.

    The tracked frame is timed as the rig runs the tracker: alone, frame after frame, on
    frames already in memory (rendered first, as a camera's buffers are filled before they
    are read), so what it keeps between frames (the model around the ball) stays as warm
    as in the loop. The figure is the best of ``passes`` passes' medians (timeit's rule:
    a shared machine only adds time), beside every pass's median and the CPU time; the
    passes are spread over the acquisition and foreground timings that follow."""
    from pipeline.camera.synthetic import SyntheticCamera
    from pipeline.vision.background import GMMBackground
    from pipeline.vision.evaluate import play_frames, tracker_for
    from pipeline.vision.illumination import GainCompensated, normalise_frames
    from pipeline.vision.peers import MOG2Background

    load = os.getloadavg()
    cpu = time.process_time
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        camera = SyntheticCamera("default", seed=seed)
        empty = np.stack([f.image for f in camera.empty_frames(background_frames)])
        start = time.perf_counter()
        gmm = GMMBackground.fit(normalise_frames(empty, seed=seed))
        build_s = time.perf_counter() - start
        model = GainCompensated(gmm)
        mog2 = MOG2Background(empty.shape[1:]).prime(empty[:20])
        del empty
        images = [f.image for f in play_frames(camera, "default", seed, frames, camera.params.fps)]
        tracked = tracker_for(camera, model)
        medians, cpu_medians, tracked_frames = [], [], 0
        lost = tracker_for(camera, GainCompensated(gmm))
        t_acq, c_acq, t_fg, t_comp, t_mog2 = [], [], [], [], []
        found = 0
        # The tracked passes (~40 ms each) spread over the frame-by-frame part (seconds):
        # a spell of load on a shared machine then spoils a few of them, not all.
        every = max(1, len(images) // max(1, passes))
        for k, img in enumerate(images):
            if k % every == 0 and len(medians) < passes:
                wall, used = _track_pass(tracked, images, cpu)
                tracked_frames = len(wall)
                if wall:
                    medians.append(float(np.median(wall)))
                    cpu_medians.append(float(np.median(used)))
            lost.reset()
            c0, start = cpu(), time.perf_counter()
            found += lost.track(img).found
            t_acq.append(time.perf_counter() - start)
            c_acq.append(cpu() - c0)
            start = time.perf_counter()
            gmm.foreground(img)
            t_fg.append(time.perf_counter() - start)
            start = time.perf_counter()
            model.begin_frame(img)
            model.foreground(img)
            t_comp.append(time.perf_counter() - start)
            start = time.perf_counter()
            mog2.begin_frame(img)
            t_mog2.append(time.perf_counter() - start)
        # Between balls the loop searches the whole table every frame and finds nothing:
        # the disc search's candidates then cost most (pipeline/vision/disc.py).
        t_empty, t_empty_blob = _empty_pass(camera, gmm, seed)
    finally:
        cv2.setNumThreads(threads)
    med = lambda xs: float(np.median(xs)) if xs else float("nan")  # noqa: E731
    best = lambda xs: min(xs) if xs else float("nan")  # noqa: E731
    fg_ms, mog2_ms = 1e3 * med(t_fg), 1e3 * med(t_mog2)
    return {
        "image": [camera.params.width, camera.params.height],
        "frames": frames,
        "opencv_threads": 1,
        "tracked_frame_ms": _goal(1e3 * best(medians), "tracked_frame_ms"),
        "tracked_frame_ms_passes": [round(1e3 * m, 4) for m in medians],
        "tracked_frame_ms_cpu": 1e3 * best(cpu_medians),
        "tracked_frames": tracked_frames,
        "acquisition_ms": _goal(1e3 * med(t_acq), "acquisition_ms"),
        "acquisition_ms_cpu": 1e3 * med(c_acq),
        "acquisition_found_fraction": found / max(1, frames),
        "empty_frame_ms": _goal(1e3 * med(t_empty), "empty_frame_ms"),
        "empty_frame_ms_p90": 1e3 * float(np.percentile(t_empty, 90)),
        "empty_frame_ms_without_disc_search": 1e3 * med(t_empty_blob),
        "kalman_step_us": _goal(_kalman_step_us(), "kalman_step_us"),
        "kalman_step_us_cpu": _kalman_step_us(clock=cpu),
        "gmm_build_s": _goal(build_s, "gmm_build_s"),
        "gmm_build_frames": background_frames,
        "foreground_full_frame_ms": fg_ms,
        # With the GI gain, shake and shadow labelling (the tracker only runs it on crops).
        "foreground_compensated_full_frame_ms": 1e3 * med(t_comp),
        "mog2_apply_ms": mog2_ms,
        "mog2_over_ours": _goal(mog2_ms / fg_ms, "mog2_over_ours"),
        "load_average_1_5_15min": [round(v, 2) for v in load],
        "machine": platform.machine(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pipeline.vision.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--passes", type=int, default=12, help="passes of the tracked-frame timing")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    result = bench(frames=args.frames, passes=args.passes)
    write_json(args.out, result)
    for key, v in result.items():
        if isinstance(v, dict):
            met = "met" if v["met"] else "MISSED"
            print(f"{key:26s} {v['value']:10.3f}  goal {v['goal']:<6}  {met}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
