"""The loop's tracker on sessions of randomised realistic cameras (issue 26, the tracking
stage's domain randomisation).

Each session draws a camera from :func:`pipeline.camera.realism.randomised` (every realism
knob within its range, a new print, a resolution from 480p to 2048 x 1140), fits its own
background on ``empty`` frames of the empty table spread over ``empty_span_s`` (as a person
with a phone would film the table before playing), and tracks ``seconds`` of scripted play
as one sequence, the way the loop tracks a game. Its figures are those the issue's goals
name: recall (frames with the ball in view where it was found within ``detect_px``),
precision (detections on the ball among all detections) and the median centre error, per
session and pooled.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.realism import randomised
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.estimation.kalman import KalmanParams
from pipeline.vision.background import BackgroundParams, fit_backgrounds
from pipeline.vision.build import compensated
from pipeline.vision.evaluate import MethodRun, evaluate, play_frames, tracker_for


class RandomisedSection(BaseModel):
    """params.yaml ``tracking.randomised``."""

    model_config = ConfigDict(extra="forbid")
    sessions: int = Field(ge=0, le=100)  # 0: none
    seconds: float = Field(gt=0, le=600)  # of play per session
    empty: int = Field(ge=3, le=500)  # empty frames its background is fitted on
    empty_span_s: float = Field(gt=0)  # ...spread over this long (lamps through their states)


def run_sessions(
    section: RandomisedSection,
    base: SyntheticCameraParams,
    playfield: str,
    perception,
    background: BackgroundParams,
    kalman: KalmanParams,
    seed: int,
    detect_px: float,
    progress: bool = True,
) -> dict:
    """Every session's figures and the pooled ones (see the module doc)."""
    rng = np.random.default_rng([seed, 26])
    sessions, pooled = [], {"visible": 0, "within": 0, "detections": 0, "false": 0, "err": []}
    for k in range(section.sessions):
        params = randomised(base, rng, vary_size=True)  # 480p to 2048 x 1140
        camera = SyntheticCamera(playfield, params, seed=int(rng.integers(2**31)))
        fps = camera.params.fps
        period = section.empty_span_s / section.empty
        empty = camera.empty_frames(section.empty, int(rng.integers(2**31)), period_s=period)
        gmm, _ = fit_backgrounds(
            np.stack([f.image for f in empty]), background, perception.gi_compensation
        )
        tracker = tracker_for(camera, compensated(gmm, perception), perception.tracker)
        n = int(round(section.seconds * fps))
        frames = evaluate(
            play_frames(camera, playfield, seed + k, n, fps),
            [MethodRun.of("gmm", tracker, kalman)],
            n,
            progress=progress,
        )
        figures = _figures(frames, tracker.radius, detect_px, pooled)
        sessions.append({"session": k, **figures, "camera": _knobs(params)})
    return {"sessions": sessions, "pooled": _pooled(pooled), "settings": section.model_dump()}


def _figures(frames, radius_px: float, detect_px: float, pooled: dict) -> dict:
    visible = frames["truth_visible"].to_numpy()
    found = frames["found"].to_numpy()
    err = frames["error_px"].to_numpy()
    within = found & visible & (err <= detect_px)
    on_ball = found & visible & (err <= radius_px)
    false = found & ~on_ball
    pooled["visible"] += int(visible.sum())
    pooled["within"] += int(within.sum())
    pooled["detections"] += int(found.sum())
    pooled["false"] += int(false.sum())
    pooled["err"].extend(err[on_ball].tolist())
    return {
        "frames": int(len(frames)),
        "visible_frames": int(visible.sum()),
        "recall": float(within.sum() / visible.sum()) if visible.any() else math.nan,
        "precision": float(1 - false.sum() / found.sum()) if found.any() else math.nan,
        "median_error_px": float(np.median(err[on_ball])) if on_ball.any() else math.nan,
        "false_detections": int(false.sum()),
        "ball_radius_px": float(radius_px),
    }


def _pooled(p: dict) -> dict:
    return {
        "visible_frames": p["visible"],
        "recall": p["within"] / p["visible"] if p["visible"] else math.nan,
        "precision": 1 - p["false"] / p["detections"] if p["detections"] else math.nan,
        "median_error_px": float(np.median(p["err"])) if p["err"] else math.nan,
        "false_detections": p["false"],
    }


def _knobs(params: SyntheticCameraParams) -> dict:
    """The drawn camera, as a reader of the details wants it: what was drawn, not all."""
    r = params.realism
    return {
        "exposure_s": params.exposure_s,
        "shake_px": params.shake_px,
        "jpeg_quality": r.compression.jpeg_quality,
        "lens_blur_px": r.sensor.lens_blur_px,
        "full_well_e": r.sensor.full_well_e,
        "row_time_s": r.shutter.row_time_s,
        "flicker_depth": r.flicker.depth,
        "white_balance_k": r.colour.white_balance_k,
        "art_seed": params.art_seed,
        "size": [params.width, params.height],
    }
