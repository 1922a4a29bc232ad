"""Frames of the realistic synthetic camera for people and for learners.

- :func:`training_clips`: clips of consecutive frames with the true ball pixel centres, at
  a size, for a seed, each clip on its own randomised camera (domain randomisation): what a
  learned detector (a TrackNet-like heatmap net over three frames) trains on.
- :func:`foreground_fraction`: how much of the ball's disc the project's own GMM background
  model and tracker threshold call foreground (real footage: ~0.45; a clean render ~0.9).
- :func:`contact_sheet`: a PNG grid of ball crops from randomised sessions, for the report.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera import realism as rl
from pipeline.camera.overhead import lower_playfield_box
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams


def ball_radius_px(cam: SyntheticCamera, xy: tuple[float, float]) -> float:
    """The ball's image radius (px) at playfield point ``xy``: its centre and rim projected."""
    r = cam.pf.ball.radius
    q = cam.model.project(
        np.array([[xy[0], xy[1], r], [xy[0] + r, xy[1], r], [xy[0], xy[1] + r, r]])
    )
    return float(0.5 * (np.linalg.norm(q[1] - q[0]) + np.linalg.norm(q[2] - q[0])))


def _places(cam: SyntheticCamera, rng: np.random.Generator, n: int, margin_px: float = 30):
    """``n`` ball positions (m) in the lower playfield that show inside the image."""
    x0, x1, y0, y1 = lower_playfield_box(cam.pf)
    out = []
    while len(out) < n:
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        u, v = cam.model.project(np.array([[x, y, cam.pf.ball.radius]]))[0]
        p = cam.params
        if margin_px <= u < p.width - margin_px and margin_px <= v < p.height - margin_px:
            out.append((float(x), float(y)))
    return out


def foreground_fraction(
    cam: SyntheticCamera, balls: int = 12, background_frames: int = 25, seed: int = 0,
    speed_mps: float = 0.0, span_s: float = 5.0,
) -> np.ndarray:  # fmt: skip
    """Per ball (of ``balls`` at random places, moving at ``speed_mps`` in random directions)
    the area of its foreground blob over pi r^2: the GMM background (thesis eq 4.3, the
    background stage's defaults, on raw frames) fitted on ``background_frames`` empty
    frames of ``cam`` spread over ``span_s`` seconds (as a user's frames from a video), the
    balls shown at times within that span (the GI drift inside what the model has seen;
    GI compensation, a tracker matter, is left out) and the tracker's threshold and 3x3 vote
    (step 2): the foreground pixels within the ball's true disc over the disc's area (the
    shadow beside it and the gap closing of step 5, which fills a ring, are left out)."""
    from pipeline.vision import steps
    from pipeline.vision.background import BackgroundParams, fit_backgrounds
    from pipeline.vision.tracker import TrackerParams

    bp, tp = BackgroundParams(frames=background_frames), TrackerParams()
    rng = np.random.default_rng([seed, 1])
    start = float(rng.uniform(0, 60))
    period = span_s / max(1, background_frames - 1)
    empty = cam.empty_frames(background_frames, seed=seed, period_s=period, start_s=start)
    gmm, _ = fit_backgrounds(np.stack([f.image for f in empty]), bp, False)
    out = []
    with cam.noise_stream(seed):
        for x, y in _places(cam, rng, balls):
            a = rng.uniform(0, 2 * math.pi)
            ball = (x, y, speed_mps * math.cos(a), speed_mps * math.sin(a))
            frame = cam.ball_frame(ball, start + float(rng.uniform(0, span_s)))
            uv = frame.truth.ball_uv
            rad = ball_radius_px(cam, (x, y))
            half = int(rad * 3 + speed_mps * cam.params.exposure_s * 4000 + 10)
            u0, v0 = max(0, int(uv[0]) - half), max(0, int(uv[1]) - half)
            region = (u0, v0, min(cam.params.width, int(uv[0]) + half) - u0,
                      min(cam.params.height, int(uv[1]) + half) - v0)  # fmt: skip
            fg = steps.subtract_background(gmm, frame.image, region)
            binary = steps.threshold(fg, tp.threshold, tp.vote)
            rows, cols = np.mgrid[0 : binary.shape[0], 0 : binary.shape[1]]
            disc = np.hypot(cols + u0 - uv[0], rows + v0 - uv[1]) <= rad
            out.append(float(np.count_nonzero(binary[disc])) / (math.pi * rad * rad))
    return np.asarray(out)


def training_clips(
    seed: int, size: tuple[int, int] = (512, 288), clips: int = 8, length: int = 3,
    playfield: str = "default", fps: float = 50.0, randomise: bool = True,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """``clips`` clips of ``length`` consecutive frames at ``size`` (W, H) and ``fps``:
    (frames (length, H, W, 3) uint8 BGR, centres (length, 2) float px, NaN where no ball is
    in view). Each clip is a new session of the realistic camera, randomised
    (:func:`~pipeline.camera.realism.randomised`, a new print included) unless
    ``randomise`` is False, with a ball served at a random place and velocity and the
    flippers flicked now and then. The same seed gives the same clips."""
    from pipeline.sim.game import PinballGame

    rng = np.random.default_rng(seed)
    base = SyntheticCameraParams(width=size[0], height=size[1], fps=fps)
    for _ in range(clips):
        params = rl.randomised(base, rng) if randomise else rl.realistic(base)
        cam = SyntheticCamera(playfield, params, seed=int(rng.integers(2**31)))
        game = PinballGame(playfield, seed=int(rng.integers(2**31)))
        ((x, y),) = _places(cam, rng, 1)
        speed, a = rng.uniform(0, 3.0), rng.uniform(0, 2 * math.pi)
        game.place_ball((x, y), (speed * math.cos(a), speed * math.sin(a)))
        game.advance(float(rng.uniform(0.0, 0.3)))  # into a roll: the ball may have hit things
        flick = int(rng.integers(0, 4 * length))
        frames, centres = [], []
        for k in range(length):
            if k == flick:
                for side in ("left", "right"):
                    game.press(side)
            game.advance(1.0 / fps)
            f = cam.capture(game)
            frames.append(f.image)
            centres.append(f.truth.ball_uv if f.truth.ball_visible else (math.nan, math.nan))
        yield np.stack(frames), np.asarray(centres, np.float64)


def contact_sheet(path: Path, seed: int = 0, crops: int = 24, columns: int = 6,
                  size: tuple[int, int] = (1024, 570), crop_px: int = 64) -> Path:  # fmt: skip
    """Write a PNG grid of ``crops`` ball crops (``crop_px`` square, shown 2x) at ``size``,
    each from a randomised realistic session (moving balls, streaks included), atomically;
    returns ``path``."""
    from pipeline.io import atomic_write

    tiles = []
    for frames, centres in training_clips(seed, size, clips=crops, length=3):
        img, (u, v) = frames[-1], centres[-1]
        if not np.isfinite(u):  # the ball left the picture: show where it was last
            ok = np.flatnonzero(np.isfinite(centres[:, 0]))
            u, v = centres[ok[-1]] if len(ok) else (size[0] / 2, size[1] / 2)
        h = crop_px // 2
        padded = cv2.copyMakeBorder(img, h, h, h, h, cv2.BORDER_CONSTANT)
        tile = padded[int(v) : int(v) + crop_px, int(u) : int(u) + crop_px]
        tiles.append(cv2.resize(tile, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST))
    rows = []
    blank = np.zeros_like(tiles[0])
    for r in range(0, len(tiles), columns):
        row = tiles[r : r + columns]
        rows.append(np.hstack(row + [blank] * (columns - len(row))))
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(".png", sheet)
    if not ok:  # pragma: no cover - PNG encoding of a uint8 image does not fail
        raise RuntimeError("PNG encoding failed")
    path = Path(path)
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(buf.tobytes()))
    return path
