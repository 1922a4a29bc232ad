"""The ball tracker scored on a user's own labelled frames (``rig track-eval``).

The frames are a :class:`~pipeline.vision.labels.LabelledSet` (YOLO txt labels). Definitions:

- **Tracking.** By default each frame is tracked from a reset tracker (labelled frames are
  usually a sample of a video, not consecutive): the tracker's whole-frame search (step 9b)
  finds the ball or nothing. With ``sequence`` the frames are one video in file-name order
  and the tracker keeps its state (search square, dynamic mask) from frame to frame.
- **Match.** A detection is on a labelled ball when its centre lies within the tolerance of
  the box centre: the larger of half the box's longer side and the ball's radius in px. So a
  detection anywhere on the ball's disc counts, and on a streak (a moving ball, its box
  elongated) anywhere along the streak's length; a detection a ball's width beside the ball
  does not. The centre error is the distance to the box centre (a streak's centre is the
  ball at mid-exposure). A frame with several balls (multiball) counts as found when the
  one detection matches any of them; the tracker follows one ball.
- **Counts.** A frame with a ball: TP when the detection matches, FN and FP when the
  detection is elsewhere, FN when there is none. A frame without a ball: FP on any
  detection. recall = TP / frames with a ball; precision = TP / detections.
- **Background, held out.** Fitted from the frames whose label file is empty (at least
  :data:`MIN_EMPTY`), unless a model is given. An empty frame that a model was fitted on
  is trivially background to it, so the empty frames are split into two folds (alternate
  frames in file-name order, so that each fold spans the whole session's lamps and
  lighting); each fold's model scores the other fold's empty frames, and the model of all
  empty frames scores the frames with a ball. No frame is scored by a model that saw it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.vision.labels import LabelError, LabelledFrame, LabelledSet, read_image

MIN_EMPTY = 20  # empty frames a background is fitted from (issue 26: ">= 20 empty frames")
METHODS = ("tracker", "mog2")
# The contact sheet: tiles of this side (px), this many columns, at most this many tiles.
TILE_PX, SHEET_COLUMNS, MAX_TILES = 192, 6, 120
_CAPTION_PX = 34
_LABEL_BGR, _DETECTION_BGR = (0, 220, 0), (0, 0, 255)


@dataclass
class FrameResult:
    """One frame's score (a row of the per-frame JSON)."""

    name: str
    image: str
    balls: list[list[float]]  # labelled boxes [cx, cy, w, h], px
    model: str  # the background that scored it: "given", "all empty", "fold 1", "fold 2"
    found: bool
    reason: str  # the tracker's: "ball", or why nothing was found
    uv: list[float] | None  # the detection's centre, px
    outcome: str  # "TP", "FN", "FN+FP" (found elsewhere), "FP" (no ball labelled), "TN"
    error_px: float | None  # to the nearest labelled box centre, px
    tolerance_px: float | None  # that box's match tolerance, px
    read_from: str = ""  # the file the pixels are read from (a video's frame: its copy)


def tolerance_px(w: float, h: float, radius_px: float) -> float:
    """How far from a labelled box's centre a detection still counts as on the ball (see
    the module doc): max(half the box's longer side, the ball's radius)."""
    return max(0.5 * max(w, h), float(radius_px))


def score_frame(frame: LabelledFrame, detection, radius_px: float, model: str) -> FrameResult:
    """``detection`` (a tracker Detection) of ``frame`` against its labels."""
    uv = [float(detection.uv[0]), float(detection.uv[1])] if detection.found else None
    error = tol = None
    if frame.boxes and uv is not None:
        dists = [math.dist(uv, b.centre) for b in frame.boxes]
        k = int(np.argmin(dists))
        error, tol = dists[k], tolerance_px(frame.boxes[k].w, frame.boxes[k].h, radius_px)
    if frame.boxes:
        outcome = "FN" if uv is None else ("TP" if error <= tol else "FN+FP")
    else:
        outcome = "TN" if uv is None else "FP"
    return FrameResult(
        frame.name, frame.where or str(frame.image), [[b.cx, b.cy, b.w, b.h] for b in frame.boxes],
        model, bool(detection.found), detection.reason, uv, outcome, error, tol, str(frame.image),
    )  # fmt: skip


def summarise(results: list[FrameResult]) -> dict:
    """Recall, precision, centre error (median, p90; over the TPs) and the counts."""
    with_ball = sum(bool(r.balls) for r in results)
    tp = sum(r.outcome == "TP" for r in results)
    fn = sum(r.outcome in ("FN", "FN+FP") for r in results)
    fp = sum(r.outcome in ("FP", "FN+FP") for r in results)
    found = sum(r.found for r in results)
    errors = [r.error_px for r in results if r.outcome == "TP"]
    return {
        "frames": len(results),
        "frames_with_ball": with_ball,
        "frames_without_ball": len(results) - with_ball,
        "tp": tp,
        "fn": fn,
        "fp": fp,
        "detections": found,
        "recall": tp / with_ball if with_ball else None,
        "precision": tp / found if found else None,
        "median_error_px": float(np.median(errors)) if errors else None,
        "p90_error_px": float(np.percentile(errors, 90)) if errors else None,
    }


def folds(frames: list[LabelledFrame]) -> tuple[list[LabelledFrame], list[LabelledFrame]]:
    """The two folds of the empty frames: alternate frames in file-name order."""
    return frames[0::2], frames[1::2]


def _stack(frames: list[LabelledFrame]) -> np.ndarray:
    return np.stack([read_image(f.image) for f in frames])


def evaluate(
    lset: LabelledSet,
    make_tracker: Callable[[object], object],
    radius_px: float,
    fit: Callable[[np.ndarray], object] | None = None,
    model=None,
    sequence: bool = False,
    min_empty: int = MIN_EMPTY,
) -> list[FrameResult]:
    """Score every frame of ``lset`` (in file-name order). ``make_tracker(model)`` builds
    the tracker on a background model; the model is ``model`` when given, else ``fit``
    (N, H, W, 3) -> model on the empty frames, held out by folds (module doc). A LabelError
    when fewer than ``min_empty`` empty frames are there to fit on."""
    if model is not None:
        passes = [("given", model, lset.frames)]
    else:
        empty = lset.empty
        if len(empty) < min_empty:
            raise LabelError(
                f"empty label files (frames without a ball): {len(empty)}, but fitting the "
                f"background needs at least {min_empty}: label more empty frames, or give a "
                "fitted model with --background"
            )
        a, b = folds(empty)
        passes = []
        if lset.with_ball:
            passes.append(("all empty", fit(_stack(empty)), lset.with_ball))
        passes += [("fold 1", fit(_stack(b)), a), ("fold 2", fit(_stack(a)), b)]
    results: dict[str, FrameResult] = {}
    for name, m, scored in passes:
        tracker = make_tracker(m)
        wanted = {f.name for f in scored}
        # A sequence is tracked whole under each model, so that the state a scored frame
        # meets is the video's; independent frames only where scored.
        for frame in lset.frames if sequence else scored:
            if not sequence:
                tracker.reset()
            det = tracker.track(read_image(frame.image))
            if frame.name in wanted:
                results[frame.name] = score_frame(frame, det, radius_px, name)
    return [results[f.name] for f in lset.frames]


def build_tracker(model, settings, geometry, method: str = "tracker"):
    """The tracker of the loop profile's perception ``settings`` on ``geometry`` (a
    generic one: :func:`~pipeline.vision.tracker.geometry_from_mask`) and the background
    ``model``: ours behind the profile's GI compensation, as
    :func:`pipeline.vision.build.build_tracker` puts it; ``mog2`` (the peer) as the
    tracking stage runs it, without. No rim-bias correction: it is measured on our
    renderer of our table, which a user's machine is not."""
    from pipeline.vision.build import compensated
    from pipeline.vision.tracker import BallTracker

    if method not in METHODS:
        raise ValueError(f"method {method!r}: use one of {', '.join(METHODS)}")
    if method == "tracker":
        model = compensated(model, settings)
    return BallTracker(model, geometry, settings.tracker)


def fitter(method: str, background_params, settings, mog2_history: int = 500,
           mog2_var_threshold: float = 6.25) -> Callable[[np.ndarray], object]:  # fmt: skip
    """``frames (N, H, W, 3) -> background model`` for ``method``: the GMM that ``rig
    background`` fits (``fit_backgrounds`` with ``background_params`` and the profile's GI
    normalisation), or MOG2 primed on the frames and then frozen (learning rate 0: a
    frame's score must not depend on the frames scored before it)."""
    from pipeline.vision.background import fit_backgrounds
    from pipeline.vision.peers import MOG2Background

    if method == "mog2":
        return lambda frames: MOG2Background(
            frames.shape[1:], mog2_history, mog2_var_threshold, learning_rate=0.0
        ).prime(frames)
    return lambda frames: fit_backgrounds(frames, background_params, settings.gi_compensation)[0]


# --- the contact sheet of misses and false detections -----------------------------------
@dataclass
class _Tile:
    result: FrameResult
    centre: tuple[float, float]
    kind: str


def _tiles(results: list[FrameResult], half: float) -> list[_Tile]:
    tiles = []
    for r in results:
        if r.outcome in ("FN", "FN+FP"):
            box = r.balls[0] if r.error_px is None else min(
                r.balls, key=lambda b: math.dist(r.uv, b[:2])
            )  # fmt: skip
            kind = "miss" if r.uv is None else f"miss, found {r.error_px:.0f} px off"
            tiles.append(_Tile(r, (box[0], box[1]), kind))
            if r.uv is not None and max(abs(r.uv[0] - box[0]), abs(r.uv[1] - box[1])) > half:
                tiles.append(_Tile(r, tuple(r.uv), "false detection"))
        elif r.outcome == "FP":
            tiles.append(_Tile(r, tuple(r.uv), "false detection"))
    return tiles


def _tile(t: _Tile, half: int, radius_px: float) -> np.ndarray:
    image = read_image(Path(t.result.read_from or t.result.image))
    cu, cv = int(round(t.centre[0])), int(round(t.centre[1]))
    # Padded so that a crop at the image's edge keeps the ball where the tile's centre is.
    padded = cv2.copyMakeBorder(image, half, half, half, half, cv2.BORDER_CONSTANT, value=64)
    crop = padded[cv : cv + 2 * half + 1, cu : cu + 2 * half + 1]
    s = TILE_PX / crop.shape[0]
    tile = cv2.resize(crop, (TILE_PX, TILE_PX), interpolation=cv2.INTER_NEAREST)

    def at(u: float, v: float) -> tuple[int, int]:
        return int(round((u - cu + half + 0.5) * s)), int(round((v - cv + half + 0.5) * s))

    for cx, cy, w, h in t.result.balls:
        cv2.rectangle(tile, at(cx - w / 2, cy - h / 2), at(cx + w / 2, cy + h / 2), _LABEL_BGR, 1)
    if t.result.uv is not None:
        u, v = at(*t.result.uv)
        cv2.drawMarker(tile, (u, v), _DETECTION_BGR, cv2.MARKER_CROSS, 16, 2)
        cv2.circle(tile, (u, v), max(2, int(round(radius_px * s))), _DETECTION_BGR, 1)
    caption = np.zeros((_CAPTION_PX, TILE_PX, 3), np.uint8)
    for row, text in enumerate((t.result.name, t.kind)):
        cv2.putText(caption, text[:30], (4, 13 + 15 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
    return np.vstack([tile, caption])


def contact_sheet(results: list[FrameResult], radius_px: float) -> tuple[np.ndarray, int]:
    """The misses and false detections as one BGR image: per error a crop around the label
    (a miss) or the detection (a false one), the labelled box in green, the detection as a
    red cross and ball-sized circle, the file name and what went wrong under it. Returns the
    sheet and how many tiles did not fit (beyond :data:`MAX_TILES`)."""
    half = max(16, int(math.ceil(5 * radius_px)))
    tiles = _tiles(results, half)
    shown, left = tiles[:MAX_TILES], max(0, len(tiles) - MAX_TILES)
    if not shown:
        sheet = np.zeros((60, 3 * TILE_PX, 3), np.uint8)
        cv2.putText(sheet, "no misses and no false detections", (8, 36),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
        return sheet, 0
    images = [_tile(t, half, radius_px) for t in shown]
    cols = min(SHEET_COLUMNS, len(images))
    blank = np.zeros_like(images[0])
    images += [blank] * (-len(images) % cols)
    rows = [np.hstack(images[i : i + cols]) for i in range(0, len(images), cols)]
    return np.vstack(rows), left


def report(results: list[FrameResult], settings: dict) -> dict:
    """The per-frame JSON document: the summary, how it was run, and every frame."""
    frames = [{k: v for k, v in asdict(r).items() if k != "read_from"} for r in results]
    return {"summary": summarise(results), "settings": settings, "frames": frames}
