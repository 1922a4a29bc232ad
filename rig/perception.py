"""Perception: from a camera frame to a ball measurement in the playfield frame.

Two paths, chosen by the loop profile (``loop.perception.kind``):

- ``truth_noise``: the simulator's exact ball position (from the frame's truth) plus
  Gaussian noise of ``sigma_m`` per axis. Needs truth, so it only runs on simulated frames.
- ``tracker``: the ball tracker of thesis Figure 4.9 on the frame's pixels, its centroid
  mapped to the playfield by the camera's :class:`~pipeline.camera.mapping.PlayfieldMapping`;
  built by :func:`pipeline.vision.build.build_tracker` for a real camera and the simulated one
  alike (:func:`sim_tracker_path`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.camera.frame import Frame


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

    def __init__(self, sigma_m: float, seed: int | None):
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
                "none (a real camera or a recording): use perception tracker"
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


@dataclass(frozen=True)
class SimCameraSpec:
    """The simulated machine's camera: ``camera`` is a JSON object of
    ``SyntheticCameraParams`` fields (its frame rate is the loop profile's), ``seed`` the
    machine's (lamp patterns), ``background`` the path of the background model fitted to
    this very camera (the background stage's, or `rig background --camera sim`'s; "": fit
    one here, as they do)."""

    playfield: str
    camera: str
    seed: int
    background: str

    def renderer(self, camera_hz: float):
        """The synthetic overhead camera at ``camera_hz``."""
        from pipeline.vision.evaluate import make_camera

        return make_camera(self.playfield, {**json.loads(self.camera), "fps": camera_hz}, self.seed)


def sim_tracker_path(spec: SimCameraSpec, profile, mapping=None):
    """The simulator's full perception path under ``profile``: the synthetic camera of
    ``spec`` and a :class:`TrackerPerception` on it, built as for a real camera
    (:func:`pipeline.vision.build.build_tracker`), with the rim-bias correction measured on
    this camera when the profile asks for it; ``mapping`` (a PlayfieldMapping, e.g. what `rig
    map` found from the fiducials) replaces the camera's exact one, as on a real machine.
    Returns ``(renderer, perception)``. Building
    takes seconds to tens of seconds (the art's lens warp, the rim bias): share it
    (:meth:`rig.session.SimSetup.rig` builds one per worker process)."""
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.vision.background import load_background
    from pipeline.vision.build import build_tracker, compensated

    settings = profile.perception
    renderer = spec.renderer(profile.camera_hz)
    if not spec.background:  # fitted here, as the background stage fits one
        from pipeline.vision.background import BackgroundParams, fit_backgrounds

        bp = BackgroundParams(seed=spec.seed)
        empty = np.stack([f.image for f in renderer.empty_frames(bp.frames)])
        model, _ = fit_backgrounds(empty, bp, settings.gi_compensation)
    else:
        try:
            model = load_background(Path(spec.background))
        except FileNotFoundError:
            raise ValueError(
                f"background model {spec.background} is missing: run the background stage (or "
                "`rig background`) first"
            ) from None
    bias = None
    if settings.rim_bias.correct:
        from pipeline.vision.rim_bias import measure

        bias, _ = measure(
            renderer, compensated(model, settings), settings.tracker,
            **settings.rim_bias.measure_kwargs(),
        )  # fmt: skip
    mapping = mapping or PlayfieldMapping.from_pose(renderer.model)
    shape = (renderer.model.image_height, renderer.model.image_width)
    tracker = build_tracker(renderer.pf, mapping, shape, model, settings, rim_bias=bias)
    return renderer, TrackerPerception(tracker, tracker.mapping)


def reseed_renderer(renderer, seed: int) -> None:
    """Restart the synthetic camera's noise and shake stream from ``seed``, so that a shot's
    frames depend on the shot alone, not on the shots a worker rendered before it."""
    reseed = getattr(renderer, "reseed", None)  # SyntheticCamera.reseed
    if reseed is not None:
        reseed(seed)
    else:
        renderer.reset()


def sim_camera_spec(params_path, background, profile, size=None) -> SimCameraSpec:
    """The simulated machine's camera as params file ``params_path`` describes it (``camera:``
    and the machine seed ``background.seed``, as the stages render it) under ``profile``
    (its playfield and rate), optionally rendered at ``size`` (W, H), with the background
    model ``background``."""
    from pipeline.camera.synthetic import camera_params
    from pipeline.params import load_section
    from pipeline.vision.background import BackgroundParams

    cam = camera_params(params_path, profile.camera_hz, size)
    bg = load_section(params_path, "background", BackgroundParams)
    return SimCameraSpec(
        profile.playfield, cam.model_dump_json(exclude={"fps"}), bg.seed, str(background)
    )
