"""Perception: from a camera frame to a ball measurement in the playfield frame.

Two paths, chosen by ONE param (``perception: truth_noise | tracker``):

- ``truth_noise``: the simulator's exact ball position (from the frame's truth) plus
  Gaussian noise of ``sigma_m`` per axis, default 0.5 mm: the measured error of the
  ``tracker`` path on the collect stage's shots (std 0.35 / 0.49 mm in x / y over the 97%
  of detections within 5 mm; its rare gross false detections are not modelled). Needs
  truth, so it only runs on simulated frames.
- ``tracker``: the ball tracker of thesis Figure 4.9 on the frame's pixels, its centroid
  mapped to the playfield by the camera's :class:`~pipeline.camera.mapping.PlayfieldMapping`.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.camera.frame import Frame

PERCEPTIONS = ("truth_noise", "tracker")
DEFAULT_SIGMA_M = 0.0005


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
    empty_frames: int = 100,
    gi_compensation: bool = False,
    tracker: dict | None = None,
    empty_hz: float = 50.0,
    rim_bias: dict | None = None,
):
    """The synthetic overhead camera of ``playfield`` and a :class:`TrackerPerception` on it:
    the full perception path of the simulator. Returns ``(renderer, perception)``.

    ``camera`` sets ``SyntheticCameraParams`` fields (its ``fps`` is ``rate_hz``); ``seed``
    is the machine's (lamp patterns, art). ``background`` is ``gmm`` (the thesis' eq 4.3)
    or ``averaging`` (eq 4.2), fitted here to ``empty_frames`` empty-table frames taken at
    ``empty_hz`` (the thesis' N = 100 at its 50 Hz: 2 s, long enough to see every lamp in
    both states; at 118 fps 30 frames span a quarter of a second, and a lamp lit only in
    play passed for the ball), or the path of a saved model (the background stage's,
    fitted to that same camera and seed).
    ``gi_compensation`` puts the per-frame GI gain correction and shadow test in front of
    the model (as the tracking stage does; a model fitted here is then fitted on
    GI-normalised frames). ``tracker`` sets ``TrackerParams`` fields. ``rim_bias`` (keyword
    arguments of :func:`pipeline.vision.rim_bias.measure`: samples, seed, max_speed_mps)
    measures the chrome rim's centre offset on this camera and model and corrects the
    tracker by it, as the tracking stage does. Building takes tens of seconds (the lens warp
    of the art, the per-pixel EM, the rim bias): build once, share between shots.
    """
    from pipeline.vision.background import AveragingBackground, GMMBackground, load_background
    from pipeline.vision.evaluate import make_camera, tracker_for
    from pipeline.vision.illumination import GainCompensated, normalise_frames
    from pipeline.vision.tracker import TrackerParams

    renderer = make_camera(playfield, {**(camera or {}), "fps": float(rate_hz)}, seed)
    if background in ("gmm", "averaging"):
        empty = renderer.empty_frames(empty_frames, seed=seed, period_s=1.0 / empty_hz)
        empty = np.stack([f.image for f in empty])
        if gi_compensation:
            empty = normalise_frames(empty, seed=seed)
        fit = GMMBackground.fit if background == "gmm" else AveragingBackground.fit
        model = fit(empty)
    else:
        try:
            model = load_background(background)
        except FileNotFoundError:
            raise ValueError(
                f"background model {background} is missing: run the background stage first "
                "(or name 'gmm' / 'averaging' to fit one here)"
            ) from None
    if gi_compensation:
        model = GainCompensated(model)
    tp = TrackerParams.model_validate(tracker or {})
    bias = None
    if rim_bias is not None:
        from pipeline.vision.rim_bias import measure

        bias, _ = measure(renderer, model, tp, **rim_bias)
    bt = tracker_for(renderer, model, tp, rim_bias=bias)
    return renderer, TrackerPerception(bt, bt.mapping)


@functools.lru_cache(maxsize=1)
def shared_tracker_path(playfield: str, rate_hz: float, machine: str):
    """:func:`build_tracker_path` with the keyword arguments of the JSON string ``machine``,
    built once per process and shared by its shots (reseed the renderer per shot)."""
    return build_tracker_path(playfield, rate_hz, **json.loads(machine))


def reseed_renderer(renderer, seed: int) -> None:
    """Restart the synthetic camera's noise and shake stream from ``seed``, so that a shot's
    frames depend on the shot alone, not on the shots a worker rendered before it."""
    reseed = getattr(renderer, "reseed", None)  # SyntheticCamera.reseed
    if reseed is not None:
        reseed(seed)
    else:
        renderer.reset()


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
