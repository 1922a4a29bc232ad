"""Perception: from a camera frame to a ball measurement in the playfield frame.

Two paths, chosen by ONE param (``perception: truth_noise | tracker``):

- ``truth_noise``: the simulator's exact ball position (from the frame's truth) plus
  Gaussian noise of ``sigma_m`` per axis, default 1.5 mm: the Kalman filter's sigma_b,
  about three pixels of the 0.019 in/px overhead camera (thesis 4.1), i.e. a tracker a
  little worse than the real one. Needs truth, so it only runs on simulated frames.
- ``tracker``: the ball tracker of thesis Figure 4.9 on the frame's pixels, its centroid
  mapped to the playfield by the camera's :class:`~pipeline.camera.mapping.PlayfieldMapping`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.camera.frame import Frame

PERCEPTIONS = ("truth_noise", "tracker")
DEFAULT_SIGMA_M = 0.0015


@dataclass(frozen=True)
class Measurement:
    """The ball in one frame: playfield (x, y) m and pixel (u, v), or why not found."""

    found: bool
    xy: tuple[float, float] | None = None
    uv: tuple[float, float] | None = None
    reason: str = ""
    flippers_up: dict[str, bool] = field(default_factory=dict)


class TruthNoisePerception:
    """Ground truth plus N(0, ``sigma_m``^2) per axis, drawn from ``seed``'s generator."""

    source = "truth_noise"

    def __init__(self, sigma_m: float = DEFAULT_SIGMA_M, seed: int | None = None):
        if not sigma_m >= 0:
            raise ValueError(f"sigma_m must be >= 0, got {sigma_m}")
        self.sigma_m = float(sigma_m)
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to forget between shots (the noise stream runs on)."""

    def measure(self, frame: Frame) -> Measurement:
        t = frame.truth
        if t is None:
            raise ValueError(
                "truth_noise perception needs frames with simulator truth; this camera gives "
                "none (a real camera or a recording): set perception: tracker"
            )
        if not t.ball_visible or t.ball_xy is None:
            return Measurement(False, reason="no ball in view", flippers_up=dict(t.flippers_up))
        x, y = t.ball_xy
        if self.sigma_m:
            dx, dy = self.rng.normal(0.0, self.sigma_m, 2)
            x, y = x + float(dx), y + float(dy)
        return Measurement(True, (x, y), t.ball_uv, "ball", dict(t.flippers_up))


class TrackerPerception:
    """The ball tracker on the frame's pixels; ``mapping`` (a PlayfieldMapping) maps its
    distorted-pixel centroid to the playfield when the tracker does not do so itself."""

    source = "tracker"

    def __init__(self, tracker, mapping=None):
        self.tracker = tracker
        self.mapping = mapping

    def reset(self) -> None:
        """Forget the ball (a new shot)."""
        reset = getattr(self.tracker, "reset", None)
        if reset is not None:
            reset()

    def measure(self, frame: Frame) -> Measurement:
        det = self.tracker.track(frame.image)
        up = dict(getattr(det, "flippers_up", {}) or {})
        if not det.found:
            return Measurement(False, reason=det.reason, flippers_up=up)
        uv = tuple(map(float, det.uv)) if det.uv is not None else None
        xy = det.xy
        if xy is None:
            if self.mapping is None or uv is None:
                raise ValueError(
                    "the tracker gives pixels only: pass the camera's PlayfieldMapping to "
                    "TrackerPerception(tracker, mapping)"
                )
            xy = self.mapping.to_playfield(np.asarray([uv], float))[0]
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            return Measurement(False, uv=uv, reason="centroid maps off the plane", flippers_up=up)
        return Measurement(True, (x, y), uv, "ball", up)


def build_tracker_path(
    playfield,
    rate_hz: float,
    seed: int = 0,
    camera: dict | None = None,
    background: str = "gmm",
    empty_frames: int = 30,
):
    """The synthetic overhead camera of ``playfield`` and a :class:`TrackerPerception` on it:
    the full perception path of the simulator. Returns ``(renderer, perception)``.

    ``camera`` overrides ``SyntheticCameraParams`` fields; the background model (``gmm``, the
    thesis' eq 4.3, or ``averaging``, eq 4.2) is fitted to ``empty_frames`` empty-table frames.
    Building it takes tens of seconds (the lens warp of the art, the per-pixel EM): build it
    once and share it between shots.
    """
    from pipeline.vision.background import AveragingBackground, GMMBackground
    from pipeline.vision.evaluate import make_camera, tracker_for

    overrides = {"fps": float(rate_hz), **(camera or {})}
    renderer = make_camera(playfield, overrides, seed)
    empty = [f.image for f in renderer.empty_frames(empty_frames, seed=seed)]
    if background == "gmm":
        model = GMMBackground.fit(empty)
    elif background == "averaging":
        model = AveragingBackground.fit(empty)
    else:
        raise ValueError(f"unknown background '{background}'; allowed: ['gmm', 'averaging']")
    tracker = tracker_for(renderer, model)
    return renderer, TrackerPerception(tracker, tracker.mapping)


def reseed_renderer(renderer, seed: int) -> None:
    """Restart the synthetic camera's noise and shake stream from ``seed``, so that a shot's
    frames depend on the shot alone, not on the shots a worker rendered before it."""
    renderer.reset()
    # SyntheticCamera draws its sensor noise and shake from this generator.
    if hasattr(renderer, "_noise_rng"):
        renderer._noise_rng = np.random.default_rng(seed)


def make_perception(
    kind: str,
    *,
    sigma_m: float = DEFAULT_SIGMA_M,
    seed: int | None = None,
    tracker=None,
    mapping=None,
):
    """The perception path named by ``kind`` (one of :data:`PERCEPTIONS`)."""
    if kind == "truth_noise":
        return TruthNoisePerception(sigma_m, seed)
    if kind == "tracker":
        if tracker is None:
            raise ValueError("perception 'tracker' needs a tracker (pipeline.vision.tracker)")
        return TrackerPerception(tracker, mapping)
    raise ValueError(f"unknown perception '{kind}'; allowed: {list(PERCEPTIONS)}")
