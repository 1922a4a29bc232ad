"""What the rig's commands share: the ``--camera``/``--actuator`` options and how they open,
the perception and controller choices, the recorder options, and clean user errors.

Backends that other parts of the project provide (the firmware's serial and simavr drivers,
the simulator) are imported only when named, and a missing one is a :class:`CommandError`
that names the module it needs, never a traceback or a silent stand-in.
"""

from __future__ import annotations

import argparse
import importlib
import math
from dataclasses import dataclass
from pathlib import Path

ACTUATOR_FORMS = ("sim", "serial:PORT", "simavr")
CAMERA_HELP = "sim | file:PATH | opencv:INDEX | spinnaker[:SERIAL] (default: %(default)s)"


class CommandError(Exception):
    """A user error: printed as ``rig COMMAND: message``, exit status 1."""


def positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text!r}")
    return value


def add_camera(p: argparse.ArgumentParser, default: str = "sim") -> None:
    p.add_argument("--camera", default=default, help=f"frame source: {CAMERA_HELP}")
    p.add_argument(
        "--fps",
        type=positive_float,
        default=None,
        help="frame rate (sim default 118; a file: stamp frames at this rate)",
    )


def add_actuator(p: argparse.ArgumentParser, default: str = "sim") -> None:
    p.add_argument(
        "--actuator",
        default=default,
        help=f"what presses the buttons: {' | '.join(ACTUATOR_FORMS)} (default: %(default)s)",
    )


def render_size(text: str) -> tuple[int, int]:
    """'512x285' -> (512, 285)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must look like 512x285, got {text!r}") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"at least 64x64 pixels, got {text!r}")
    return w, h


def add_render(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--render",
        type=render_size,
        default=None,
        metavar="WxH",
        help="--camera sim: render frames with the synthetic overhead camera at this size "
        "(e.g. 2048x1140; default: truth-only frames, no pixels)",
    )


def make_renderer(args, playfield, rate_hz: float):
    """The synthetic overhead camera of ``--render`` (None without it)."""
    size = getattr(args, "render", None)
    if size is None:
        return None
    from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams

    w, h = size
    params = SyntheticCameraParams(width=w, height=h, fps=rate_hz)
    return SyntheticCamera(playfield, params, seed=args.seed)


def add_world(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--playfield", default="default", help="table in playfields/ (default: %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every random thing (default: 0)")


def add_record(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument(
        "--record", required=required, default=None, help="record the session into this folder"
    )
    p.add_argument(
        "--image-every",
        type=int,
        default=1,
        help="store every k-th frame's image in the recording, 0: none (default: 1)",
    )


def add_perception(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--perception",
        choices=("auto", "truth_noise", "tracker"),
        default="auto",
        help="ball measurement: the tracker on pixels, or simulator truth + noise; auto: "
        "truth_noise on frames that carry truth and no pixels, else tracker",
    )
    p.add_argument("--background", default=None, help="background model (.npz, `rig background`)")
    p.add_argument("--mapping", default=None, help="playfield mapping YAML of the camera")


def add_controller(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--controller",
        choices=("mpc", "sweep"),
        default=default,
        help="mpc: aim at --target with --predictor; sweep: flip at --position along the bat "
        "(default: %(default)s)",
    )
    p.add_argument("--target", default="A", help="target to aim at (mpc; default: A)")
    p.add_argument("--predictor", default=None, help="trained trajectory predictor (mpc)")
    p.add_argument("--mode", choices=("asac", "sac"), default="asac", help="mpc timing mode")
    p.add_argument(
        "--position",
        type=float,
        default=None,
        help="sweep: distance along the bat to flip at, m (default: mid-bat)",
    )


def need(module: str, what: str):
    """Import ``module`` or raise a CommandError saying ``what`` needs it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            raise CommandError(
                f"{what} needs {module.replace('.', '/')}.py, which this checkout does not have "
                "yet (issue 5)"
            ) from None
        raise CommandError(
            f"{what} needs the Python package {e.name!r}, which is not installed: install the "
            "project's dependencies (pip install -e .)"
        ) from e


@dataclass
class Source:
    """An opened frame source and what drives it: ``game`` and ``world`` (the actuator that
    advances the simulation) only for ``--camera sim``."""

    camera: object
    period_s: float
    game: object | None = None
    world: object | None = None  # the SimActuator the sim camera advances
    renderer: object | None = None  # the synthetic camera of --render

    @property
    def live_sim(self) -> bool:
        return self.game is not None


def load_world(args):
    """The simulated game of ``--playfield``/``--seed``."""
    from pipeline.sim import PinballGame

    try:
        return PinballGame(args.playfield, seed=args.seed)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {args.playfield}: {e}") from e


def open_actuator(spec: str, game=None, seed: int | None = None):
    """The actuator named by ``spec`` through :func:`rig.actuators.factory.make_actuator`:
    ``sim`` and ``simavr`` press the simulated ``game``, ``serial:PORT`` a real machine."""
    factory = need("rig.actuators.factory", f"--actuator {spec}")
    try:
        return factory.make_actuator(spec, game, seed=seed)
    except ValueError:
        raise CommandError(
            f"unknown actuator {spec!r}; use one of: {', '.join(ACTUATOR_FORMS)}"
        ) from None


def open_source(
    args, actuator_spec: str | None, pace: bool = False
) -> tuple[Source, object | None]:
    """Open ``--camera``; for ``sim`` also the game and the actuator it is synchronised with
    (``actuator_spec``, or a sim actuator that only runs the world when None). Returns the
    source and the actuator to command (None when ``actuator_spec`` is None). ``pace``: a
    file camera keeps its frame rate, as a live one does."""
    from rig.cameras import CameraError, open_camera

    if args.camera == "sim":
        game = load_world(args)
        if actuator_spec is None or actuator_spec == "sim":
            from rig.actuators.sim import SimActuator

            world = SimActuator(game, seed=args.seed)
            actuator = world if actuator_spec else None
        else:
            actuator = open_actuator(actuator_spec, game, args.seed)
            world = actuator
        rate = args.fps or 118.0
        renderer = make_renderer(args, game.pf, rate)
        try:
            camera = open_camera("sim", rate_hz=rate, game=game, actuator=world, renderer=renderer)
        except CameraError as e:
            raise CommandError(str(e)) from e
        return Source(camera, 1.0 / rate, game, world, renderer), actuator
    try:
        camera = open_camera(args.camera, rate_hz=args.fps, pace=pace)
    except CameraError as e:
        raise CommandError(str(e)) from e
    rate = getattr(camera, "rate_hz", None) or 118.0
    actuator = None if actuator_spec is None else open_actuator(actuator_spec, None, args.seed)
    return Source(camera, 1.0 / rate), actuator


def make_perception(args, frame, playfield=None, renderer=None):
    """The perception ``--perception`` names, chosen for ``frame`` (the first frame) when auto.
    ``renderer`` (the synthetic camera) gives the tracker its exact mapping."""
    from rig.perception import make_perception as make

    kind = args.perception
    if kind == "auto":
        kind = "truth_noise" if frame.truth is not None and frame.image.size == 0 else "tracker"
    if kind == "truth_noise":
        if frame.truth is None:
            raise CommandError(
                "--perception truth_noise needs simulator truth; these frames have none: "
                "use --perception tracker"
            )
        return make("truth_noise", seed=args.seed)
    if frame.image.size == 0:
        raise CommandError(
            "the tracker needs pixels; these frames are truth-only: render them (--render "
            "WxH) or use --perception truth_noise"
        )
    shape = frame.image.shape[:2]
    return make("tracker", tracker=make_tracker(args, shape, playfield, renderer))


def make_tracker(args, shape, playfield=None, renderer=None):
    """A BallTracker on ``--background`` for images of ``shape`` (H, W), mapping by
    ``--mapping`` (or the synthetic camera's exact pose)."""
    from pipeline.camera.mapping import MappingError, PlayfieldMapping
    from pipeline.playfield import load_playfield
    from pipeline.vision.background import load_background
    from pipeline.vision.tracker import BallTracker, geometry_from_playfield

    mapping_path = getattr(args, "mapping", None)
    missing = ["--background"] if args.background is None else []
    if mapping_path is None and renderer is None:
        missing.append("--mapping")
    if missing:
        raise CommandError(
            f"the tracker needs {' and '.join(missing)} (a background model from `rig "
            "background` and the camera's playfield mapping); on simulated frames "
            "--perception truth_noise works without"
        )
    try:
        model = load_background(Path(args.background))
        if mapping_path is not None:
            mapping = PlayfieldMapping.load(mapping_path)
        else:
            mapping = PlayfieldMapping.from_pose(renderer.model)
    except (OSError, ValueError, MappingError) as e:
        raise CommandError(str(e)) from e
    pf = playfield or load_playfield(args.playfield)
    try:
        geometry = geometry_from_playfield(pf, mapping, tuple(shape))
        # The ball's image centre is its centre's, one radius above the playfield.
        return BallTracker(model, geometry, mapping=mapping.at_height(pf.ball.radius))
    except ValueError as e:
        raise CommandError(f"tracker: {e}") from e


def make_controller(args, playfield):
    """The controller ``--controller`` names."""
    if args.controller == "sweep":
        from pipeline.shots.scenario import SweepController

        position = args.position
        if position is None:
            position = 0.5 * playfield.flippers["left"].length
        return SweepController(playfield, position)
    if args.predictor is None:
        raise CommandError(
            "--controller mpc needs --predictor PATH (a trained trajectory predictor, as the "
            "train stage writes it); or use --controller sweep"
        )
    from pipeline.control.mpc import MPCController
    from pipeline.models.base import load_predictor

    try:
        predictor = load_predictor(args.predictor)
        return MPCController(predictor, args.target, playfield, mode=args.mode)
    except (OSError, ValueError, KeyError) as e:
        raise CommandError(f"--predictor {args.predictor} / --target {args.target}: {e}") from e


def make_recorder(args, info: dict, lockstep: bool = False):
    """A Recorder into ``--record`` (None when not asked for); ``lockstep`` runs keep no
    real time, so their recorder waits for room rather than drop."""
    if getattr(args, "record", None) is None:
        return None
    from rig.recorder import Recorder, RecorderError, RecorderParams

    if args.image_every < 0:
        raise CommandError(f"--image-every must be >= 0, got {args.image_every}")
    try:
        return Recorder(
            args.record,
            RecorderParams(image_every=args.image_every, block_when_full=lockstep),
            info,
        )
    except RecorderError as e:
        raise CommandError(str(e)) from e
