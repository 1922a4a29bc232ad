"""The learned detector and the thesis' tracker side by side, on the same held-out frames.

Held-out sessions (:func:`pipeline.vision.learned_data.sessions` with ``held_out``: seeds and
playfield prints the network never saw) are rendered at full resolution. Per session, the
tracker is built exactly as the loop builds it (:func:`pipeline.vision.build.build_tracker`,
the profile's ``loop.perception`` settings) on a GMM fitted to ``background_frames`` empty
frames of that session's camera, and tracks each sequence from a reset, frame by frame; the
learned detector sees each frame with its neighbours. Both are scored on frames 1 .. T - 2
of each sequence (the learned one needs a frame either side; the tracker sees frame 0 too).

Definitions, per method (as :mod:`pipeline.vision.evaluate` counts them): a detection is
*on the ball* when it lies within one ball radius (the tracker's, at the image centre) of
the true centre; recall = on-ball detections / frames with the ball in view; precision =
on-ball detections / all detections; the median centre error is over on-ball detections.
:func:`chance` is what the same answers score against the truth of *other* sequences: the
level a detector reaches by guessing where balls usually are, without looking.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.synthetic import SyntheticCameraParams
from pipeline.playfield import Playfield
from pipeline.vision.learned import LearnedDetector
from pipeline.vision.learned_data import RandomiseSettings, sessions, truth_uv

COLUMNS = [
    "session",
    "sequence",
    "frame",
    "method",
    "width",
    "height",
    "visible",
    "truth_u",
    "truth_v",
    "found",
    "det_u",
    "det_v",
    "error_px",
    "radius_px",
    "ms",
]


def score(
    pf: Playfield,
    base: SyntheticCameraParams,
    r: RandomiseSettings,
    detector: LearnedDetector,
    count: int,
    per_camera: int,
    n_frames: int,
    seed: int,
    perception=None,
    background=None,
    background_frames: int = 20,
    progress: bool = False,
) -> pd.DataFrame:
    """One row per scored frame and method (``learned``, and ``tracker`` when the loop's
    ``perception`` settings and the ``background`` params (BackgroundParams) are given)."""
    from tqdm import tqdm

    from pipeline.vision.background import fit_backgrounds
    from pipeline.vision.build import build_tracker
    from pipeline.vision.tracker import geometry_from_playfield

    rows: list[dict] = []
    camera_ref, tracker, radius, session = None, None, math.nan, -1
    stream = sessions(pf, base, r, count, per_camera, n_frames, seed, held_out=True)
    bar = tqdm(stream, total=count, desc="scoring", unit="seq", disable=not progress)
    for index, (camera, frames) in enumerate(bar):
        size = (camera.params.width, camera.params.height)
        shape = (size[1], size[0])
        if camera is not camera_ref:  # a new session: its own background and tracker
            camera_ref, session = camera, session + 1
            mapping = PlayfieldMapping.from_pose(camera.model)
            radius = geometry_from_playfield(pf, mapping, shape).ball_radius_px
            if perception is not None:
                seed_bg = int(np.random.default_rng([seed, 3, session]).integers(2**31))
                empty = np.stack(
                    [f.image for f in camera.empty_frames(background_frames, seed=seed_bg)]
                )
                gmm, _ = fit_backgrounds(empty, background, perception.gi_compensation)
                tracker = build_tracker(pf, mapping, shape, gmm, perception)
        base_row = {
            "session": session,
            "sequence": index,
            "width": size[0],
            "height": size[1],
            "radius_px": radius,
        }
        if tracker is not None:
            tracker.reset()
            tracker.track(frames[0])
        for k in range(1, len(frames) - 1):
            truth = truth_uv(frames[k])
            results = []
            t = time.perf_counter()
            found, uv = detector.detect(frames[k - 1], frames[k], frames[k + 1])
            results.append(("learned", found, uv, time.perf_counter() - t))
            if tracker is not None:
                t = time.perf_counter()
                det = tracker.track(frames[k])
                results.append(("tracker", det.found, det.uv, time.perf_counter() - t))
            for method, found, uv, dt in results:
                rows.append(_row(base_row, k, method, truth, found, uv, dt))
    return pd.DataFrame(rows, columns=COLUMNS)


def _row(base: dict, k: int, method: str, truth, found: bool, uv, dt: float) -> dict:
    nan = math.nan
    t = truth if truth is not None else (nan, nan)
    d = uv if found and uv is not None else (nan, nan)
    return {
        **base,
        "frame": k,
        "method": method,
        "visible": truth is not None,
        "truth_u": float(t[0]),
        "truth_v": float(t[1]),
        "found": bool(found),
        "det_u": float(d[0]),
        "det_v": float(d[1]),
        "error_px": math.dist(d, t) if found and truth is not None else nan,
        "ms": 1e3 * dt,
    }


def summarise(rows: pd.DataFrame) -> dict:
    """Per method: frames, frames with the ball in view, recall, precision, median and p90
    centre error (px) of on-ball detections, false detections, ms per frame (median)."""
    out = {}
    for method, df in rows.groupby("method", sort=False):
        visible = df["visible"].to_numpy()
        found = df["found"].to_numpy()
        err = df["error_px"].to_numpy()
        on_ball = found & visible & (err <= df["radius_px"].to_numpy())
        n_vis, n_found = int(visible.sum()), int(found.sum())
        out[str(method)] = {
            "frames": int(len(df)),
            "visible_frames": n_vis,
            "recall": float(on_ball.sum() / n_vis) if n_vis else None,
            "precision": float(on_ball.sum() / n_found) if n_found else None,
            "median_error_px": float(np.median(err[on_ball])) if on_ball.any() else None,
            "p90_error_px": float(np.percentile(err[on_ball], 90)) if on_ball.any() else None,
            "false_detections": int((found & ~on_ball).sum()),
            "found_without_ball": int((found & ~visible).sum()),
            "ms_median": float(df["ms"].median()),
        }
    return out


def _on_ball(found, visible, det, truth, radius) -> np.ndarray:
    # NaN (no answer, no ball) compares False: such a frame is never on the ball.
    err = np.linalg.norm(det - truth, axis=-1)
    with np.errstate(invalid="ignore"):
        return found & visible & (err <= radius)


def chance(rows: pd.DataFrame, method: str = "learned") -> dict:
    """Recall and precision of ``method``'s answers scored against the truth of every other
    held-out sequence (frame k against frame k), pooled over all those pairings.

    A detector that ignores the image but guesses where balls tend to be (the lower
    playfield, the flippers' cradles) scores this well; one that finds the ball scores far
    above it. Needs two or more sequences of equal length."""
    df = rows[rows["method"] == method]
    seqs = df["sequence"].unique()
    n = len(seqs)
    if n < 2:
        raise ValueError(f"chance: {n} sequence(s) of {method!r}: give two or more")
    t = len(df) // n
    if len(df) != n * t or not (df.groupby("sequence").size() == t).all():
        raise ValueError("chance: sequences of different lengths; give equal-length sequences")
    df = df.sort_values(["sequence", "frame"])

    def grid(cols):
        return df[cols].to_numpy().reshape(n, t, *(() if isinstance(cols, str) else (len(cols),)))

    found, visible, radius = grid("found"), grid("visible"), grid("radius_px")
    det, truth = grid(["det_u", "det_v"]), grid(["truth_u", "truth_v"])
    hits = 0
    for shift in range(1, n):
        # Sequence i's answers against sequence i + shift's truth (and that session's radius).
        other = np.roll(np.arange(n), -shift)
        hits += int(_on_ball(found, visible[other], det, truth[other], radius[other]).sum())
    pairings = n - 1
    n_vis, n_found = visible.sum() * pairings, found.sum() * pairings
    return {
        "recall": float(hits / n_vis) if n_vis else None,
        "precision": float(hits / n_found) if n_found else None,
    }
