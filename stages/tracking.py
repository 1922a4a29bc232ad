"""dvc stage ``tracking``: the tracker measured on synthetic play against exact truth.

Scripted play on the table of ``loop.playfield`` (the ball kept in play), rendered
once per frame by the same synthetic camera the background was built from (blinking lamps,
GI drift, shake, blur, noise), is tracked by our tracker on the GMM background (the stage
``background``'s model), by the same tracker on the averaging background, and on OpenCV's
MOG2; a Kalman filter per method filters the positions. Our tracker is the loop profile's
(``loop.perception``: its settings, the GI compensation, the rim-bias correction), built
as every other consumer builds it (:mod:`pipeline.vision.build`). Reads params
``tracking``, ``loop``, ``background`` (the table and camera seed) and ``camera``; writes
``datasets/tracking/frames.parquet`` (a row per frame and method), ``reports/details/tracking.json``
(every method's figures against the goals, timings, the rim bias), ``reports/metrics/tracking.json``
(our tracker's detection rate, centroid RMS and false detections, git-tracked) and
``reports/plots/tracking/<method>.csv`` (detection rate and centroid RMS per ball-speed bin,
for ``dvc plots``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams, camera_params
from pipeline.estimation.kalman import KalmanParams
from pipeline.io import atomic_write, write_json
from pipeline.params import load_section
from pipeline.profile import LoopProfile, load_profile
from pipeline.vision import rim_bias
from pipeline.vision.background import load_background
from pipeline.vision.build import compensated
from pipeline.vision.evaluate import (
    FRAMES_SCHEMA,
    IN_PER_PX,
    MethodRun,
    evaluate,
    play_frames,
    summarise,
    tracker_for,
)
from pipeline.vision.peers import MOG2Background
from pipeline.vision.randomised_eval import RandomisedSection, run_sessions
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, plots_dir, write_csv, write_metrics
from stages.background import AVERAGING_PATH, MODEL_PATH, BackgroundParams

FRAMES_PATH = Path("datasets/tracking/frames.parquet")
RIM_BIAS_PATH = Path("datasets/tracking/rim_bias.json")
DETAILS_PATH = details_path("tracking")
METRICS_PATH = metrics_path("tracking")
PLOTS = plots_dir("tracking")
#: Ball-speed bins (m/s, playfield frame) of the error-versus-speed plot files.
SPEED_EDGES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0)
Method = Literal["gmm", "averaging", "mog2"]


class MOG2Params(BaseModel):
    model_config = ConfigDict(extra="forbid")
    history: int = Field(500, ge=1)  # OpenCV's default
    var_threshold: float = Field(6.25, gt=0)  # squared Mahalanobis: the thesis' 2.5 sigma
    learning_rate: float = -1.0  # -1: OpenCV's automatic 1/history; 0: frozen
    prime_frames: int = Field(100, ge=1)  # empty-table frames it learns first
    every: int = Field(1, ge=1)  # MOG2 tracks every n-th frame (it costs ~75 ms a frame)
    threads: int = Field(2, ge=1)  # OpenCV threads while MOG2 runs


class KalmanSection(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sigma_a: float = Field(0.5, gt=0)
    sigma_b: float = Field(0.0015, gt=0)
    gate: float = Field(5.0, gt=0)


class TrackingParams(BaseModel):
    """params.yaml ``tracking:``."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 23  # the game and the scripted player
    duration_s: float = Field(120.0, gt=0)
    methods: list[Method] = Field(default=["gmm", "averaging", "mog2"], min_length=1)
    detect_px: float = Field(3.0, gt=0)  # a detection this close to the truth counts
    in_per_px: float = Field(IN_PER_PX, gt=0)  # inches per pixel for the RMS in inches
    mog2: MOG2Params = MOG2Params()
    kalman: KalmanSection = KalmanSection()  # this evaluation's velocity filter
    # Sessions of randomised realistic cameras (pipeline/vision/randomised_eval.py).
    randomised: RandomisedSection | None = None
    progress: bool = True  # tqdm bar on stderr


def load_params(path: Path):
    """The ``tracking`` section, the loop profile, ``background`` and ``camera``."""
    profile = load_profile(path)
    return (
        load_section(path, "tracking", TrackingParams),
        profile,
        load_section(path, "background", BackgroundParams),
        camera_params(path, profile.camera_hz),
    )


def run(
    p: TrackingParams,
    profile: LoopProfile,
    bg: BackgroundParams,
    cam: SyntheticCameraParams,
    root: Path,
) -> dict:
    """Render, track, write the outputs under ``root``; returns the summary."""
    cv2.setNumThreads(1)  # the thesis' one CPU thread for our tracker
    # The camera the background was built from (its seed: the machine's lamp patterns).
    ps = profile.perception
    camera = SyntheticCamera(profile.playfield, cam, seed=bg.seed)
    fps = camera.params.fps
    n = int(round(p.duration_s * fps))
    kalman = KalmanParams(sigma_a=p.kalman.sigma_a, sigma_b=p.kalman.sigma_b, gate=p.kalman.gate)
    runs: list[MethodRun] = []
    tp = ps.tracker
    rim, rim_stats = None, None
    for name in p.methods:
        if name == "mog2":
            model = MOG2Background(
                (camera.params.height, camera.params.width, 3),
                p.mog2.history,
                p.mog2.var_threshold,
                learning_rate=p.mog2.learning_rate,
            )
            model.prime(f.image for f in camera.empty_frames(p.mog2.prime_frames, seed=p.seed))
        else:
            path = root / (MODEL_PATH if name == "gmm" else AVERAGING_PATH)
            if not path.exists():
                raise ValueError(f"{path} is missing: run the background stage first")
            model = compensated(load_background(path), ps)
        if name == "gmm" and ps.rim_bias.correct:
            rim, rim_stats = rim_bias.measure(
                camera, model, tp, **ps.rim_bias.measure_kwargs(), progress=p.progress
            )
        bias = rim if name == "gmm" else None  # ours; the peers as they come
        runs.append(MethodRun.of(name, tracker_for(camera, model, tp, rim_bias=bias), kalman))
    if "mog2" in p.methods:
        _threads_for_mog2(runs, p.mog2.threads)
    timing = {r.name: 0.0 for r in runs}
    _time_steps(runs, timing)
    t0 = time.perf_counter()
    frames = evaluate(
        play_frames(camera, profile.playfield, p.seed, n, fps),
        runs,
        n,
        progress=p.progress,
        skip={"mog2": p.mog2.every},
    )
    wall = time.perf_counter() - t0
    radius = runs[0].tracker.radius
    summary = summarise(frames, radius, p.detect_px, p.in_per_px)
    for r in runs:
        count = max(1, int((frames["method"] == r.name).sum()))
        summary[r.name]["ms_per_frame"] = 1000.0 * timing[r.name] / count
    summary["sequence"] = {
        "frames": n,
        "fps": fps,
        "duration_s": n / fps,
        "width": camera.params.width,
        "height": camera.params.height,
        "ball_radius_px": radius,
        "wall_s": wall,
        "mog2_every": p.mog2.every,
    }
    summary["rim_bias"] = {"correct": ps.rim_bias.correct, **(rim_stats or {})}
    if p.randomised is not None and p.randomised.sessions:
        t1 = time.perf_counter()
        summary["randomised"] = run_sessions(
            p.randomised, cam, profile.playfield, ps, bg, kalman, p.seed, p.detect_px, p.progress
        )
        summary["randomised"]["wall_s"] = time.perf_counter() - t1
    table = pa.Table.from_pandas(frames, schema=FRAMES_SCHEMA, preserve_index=False)
    atomic_write(root / FRAMES_PATH, lambda tmp: pq.write_table(table, tmp))
    # Written even when not measured (no offset), so the output always exists for dvc.
    rim = rim or rim_bias.for_mapping(runs[0].tracker.mapping, (0.0, 0.0))
    rim.save(root / RIM_BIAS_PATH)
    write_json(root / DETAILS_PATH, summary)
    write_metrics(root / METRICS_PATH, headline(summary))
    for name, df in error_vs_speed(frames, radius, p.detect_px).items():
        write_csv(root / PLOTS / f"{name}.csv", df)
    return summary


#: Our tracker's figures in ``dvc exp show``: the issue's goals (the peers stay in the details).
HEADLINE_KEYS = ("detection_rate", "centroid_rms_px", "false_detection_pct")


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: our tracker's (``gmm``) detection rate, centroid RMS
    (px) and false detections (% of frames); on the randomised realistic cameras, its
    pooled recall, precision and median centre error."""
    out = {"gmm": {k: details["gmm"][k] for k in HEADLINE_KEYS}} if "gmm" in details else {}
    if "randomised" in details:
        pooled = details["randomised"]["pooled"]
        out["gmm_randomised"] = {k: pooled[k] for k in ("recall", "precision", "median_error_px")}
    return out


def error_vs_speed(frames, radius_px: float, detect_px: float) -> dict:
    """Per method, the frames with the ball in view binned by its true speed
    (:data:`SPEED_EDGES`): detection rate and centroid RMS (px) as :func:`summarise` defines
    them, one row per bin that holds frames."""
    edges = np.asarray(SPEED_EDGES)
    out = {}
    for name, df in frames.groupby("method", sort=False):
        df = df[df["truth_visible"]]
        speed = np.hypot(df["truth_vx"], df["truth_vy"]).to_numpy()
        k = np.digitize(speed, edges) - 1
        err, found = df["error_px"].to_numpy(), df["found"].to_numpy()
        rows = []
        for i in range(len(edges) - 1):
            sel = k == i
            if not sel.any():
                continue
            on_ball = sel & found & (err <= radius_px)
            within = sel & found & (err <= detect_px)
            rows.append({
                "speed_mps": 0.5 * (edges[i] + edges[i + 1]),
                "speed_from_mps": edges[i],
                "speed_to_mps": edges[i + 1],
                "frames": int(sel.sum()),
                "detection_rate": float(within.sum() / sel.sum()),
                "centroid_rms_px": float(np.sqrt(np.mean(err[on_ball] ** 2)))
                if on_ball.any() else np.nan,
            })  # fmt: skip
        out[str(name)] = pd.DataFrame(rows)
    return out


def _time_steps(runs: list[MethodRun], timing: dict[str, float]) -> None:
    """Wrap each run's step to add its wall time (tracking and Kalman) to ``timing``."""
    for r in runs:
        step = r.step

        def timed(i, frame, _step=step, _name=r.name):
            t = time.perf_counter()
            try:
                return _step(i, frame)
            finally:
                timing[_name] += time.perf_counter() - t

        r.step = timed


def _threads_for_mog2(runs: list[MethodRun], threads: int) -> None:
    """MOG2 alone gets ``threads`` OpenCV threads (ours are measured on one)."""
    for r in runs:
        if r.name != "mog2":
            continue
        step = r.step

        def threaded(i, frame, _step=step):
            cv2.setNumThreads(threads)
            try:
                return _step(i, frame)
            finally:
                cv2.setNumThreads(1)

        r.step = threaded


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.tracking [--params FILE] [--root DIR]``."""
    return stage_main(
        "tracking", __doc__, argv, lambda a: run(*load_params(a.params), a.root), _print
    )


def _print(summary: dict) -> None:
    for name, m in summary.items():
        if name == "randomised":
            q = m["pooled"]
            print(
                f"tracking gmm on {len(m['sessions'])} randomised realistic cameras: recall "
                f"{q['recall']:.2%}, precision {q['precision']:.2%}, median error "
                f"{q['median_error_px']:.2f} px"
            )
            continue
        if "detection_rate" not in m:  # the sequence, the rim bias
            continue
        print(
            f"tracking {name}: detection {m['detection_rate']:.2%}, RMS "
            f"{m['centroid_rms_px'] or float('nan'):.2f} px, false {m['false_detection_pct']:.2f}%,"
            f" flippers {m['flipper_accuracy']:.2%}"
        )


if __name__ == "__main__":
    sys.exit(main())
