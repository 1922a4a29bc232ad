"""What the rig's commands share: the ``--camera``/``--actuator`` options and how they open,
the loop profile (from ``--params`` or a controller bundle) and how perception, the tracker
and the controller are built from it, the recorder options, and clean user errors.

The loop profile is the one of :mod:`pipeline.profile`: ``rig collect``, ``rig background``,
``rig map`` and ``rig replay`` read it from ``--params`` (the project's params.yaml by
default, as the stages do); ``rig control`` and ``rig infer`` from the controller bundle
(``--predictor``, default the train stage's MLP), and refuse a camera rate or playfield
that contradicts it.

Backends that other parts of the project provide (the firmware's serial and simavr drivers,
the simulator) are imported only when named, and a missing one is a :class:`CommandError`
that names the module it needs, never a traceback or a silent stand-in.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

ACTUATOR_FORMS = ("sim", "serial:PORT", "simavr")
CAMERA_HELP = "sim | file:PATH | opencv:INDEX | spinnaker[:SERIAL] (default: %(default)s)"
DEFAULT_BUNDLE = Path("datasets/models/mlp.npz")  # the train stage's MLP controller


class CommandError(Exception):
    """A user error: printed as ``rig COMMAND: message``, exit status 1."""


def positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    value = _int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An argparse type: a count that may be 0 (frames to skip, shots of a split)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def seed(text: str) -> int:
    """An argparse type: a seed, an integer >= 0 of any size (numpy's SeedSequence takes no
    negative one)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 (a seed), got {text!r}")
    return value


# Sizes are bounded before anything is allocated, at values no real use comes near.
MAX_SHOTS = 10_000  # shots of one session: ~14 h of shots at ~5 s each on a machine
MAX_BACKGROUND_FRAMES = 1_000  # the thesis fits its background on 100 frames
MAX_SKIP = 1_000  # frames skipped between captured ones: 20 s at 50 Hz
MAX_RENDER_SIDE = 4096  # the synthetic camera's frames: 4K, twice the thesis' 2048x1140
MAX_IMAGE_SIDE = 32766  # a real camera's frames: OpenCV's remap takes no side of 32767 or more


def bounded_int(lo: int, hi: int, why: str):
    """An argparse type: an integer in ``lo..hi``; the refusal says why ``hi`` bounds it."""

    def parse(text: str) -> int:
        value = _int(text)
        if value < lo:
            least = "> 0" if lo == 1 else f">= {lo}"  # as positive_int and non_negative_int say
            raise argparse.ArgumentTypeError(f"must be an integer {least}, got {text!r}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"at most {hi} ({why}), got {text!r}")
        return value

    parse.__name__ = "bounded_int"  # argparse names the type in its own messages
    return parse


shot_count = bounded_int(1, MAX_SHOTS, "a session's shots: record a longer run as several")
split_count = bounded_int(
    0, MAX_SHOTS, "shots per start and split: record a longer run as several sessions"
)


def output_file(text: str) -> str:
    """An argparse type: a file to write, checked before any work is done (the folder it
    goes in may not exist yet; it is made)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder: name the file to write in it")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(
                    f"{text}: {parent} is a file, so no file can be written under it"
                )
            if not os.access(parent, os.W_OK | os.X_OK):
                # Before the work, not after it (a calibration, a fit). A root user passes
                # this test everywhere; the write itself then refuses (pipeline.io.WriteError).
                raise argparse.ArgumentTypeError(
                    f"{text}: the folder {parent} is read-only: write elsewhere or make it writable"
                )
            break
    return text


def physical_memory() -> int | None:
    """This machine's memory in bytes (None where the system does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """Refuse work that needs ``nbytes`` of memory, more than this machine has, before it is
    allocated (``what`` needs it; ``fix`` says how to need less)."""
    have = physical_memory()
    if have is not None and nbytes > have:
        raise CommandError(
            f"{what} needs ~{nbytes / 2**30:.1f} GiB of memory, this machine has "
            f"{have / 2**30:.1f} GiB: {fix}"
        )


def add_camera(p: argparse.ArgumentParser, default: str = "sim") -> None:
    p.add_argument("--camera", default=default, help=f"frame source: {CAMERA_HELP}")
    p.add_argument(
        "--fps",
        type=positive_float,
        default=None,
        help="frame rate: the loop profile's (loop.camera_hz, or the bundle's); another is "
        "refused (a file: its frames are stamped at the profile's rate)",
    )
    add_params(p)


def add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        default=Path("params.yaml"),
        help="params file with the loop profile, the simulated camera and the collection plan "
        "(default: %(default)s)",
    )


def loop_profile(args):
    """The loop profile of ``--params`` (``--playfield`` may name another table)."""
    from pipeline.profile import load_profile

    try:
        profile = load_profile(args.params)
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(f"--params {args.params}: {e}") from None
    pf = getattr(args, "playfield", None)
    if pf is not None and pf != profile.playfield:
        profile = profile.model_copy(update={"playfield": pf})
    check_rate(args, profile.camera_hz, "loop.camera_hz of --params")
    return profile


def check_rate(args, camera_hz: float, whose: str) -> None:
    """Refuse a ``--fps`` that is not the loop's rate: z_F, the lead and the filter all
    depend on it."""
    fps = getattr(args, "fps", None)
    if fps is not None and abs(fps - camera_hz) > 1e-9:
        raise CommandError(
            f"--fps {fps:g} contradicts the loop's camera rate {camera_hz:g} Hz ({whose}): "
            "a controller only works at the rate its training shots were taken at; drop --fps "
            "or collect and train at the new rate"
        )


def load_controller(args):
    """The controller bundle of ``--predictor`` (default: the train stage's MLP), checked
    against ``--fps`` and ``--playfield``; returns (bundle, playfield)."""
    from pipeline.models.bundle import BundleError, load_bundle
    from pipeline.playfield import load_playfield

    path = Path(args.predictor) if args.predictor else DEFAULT_BUNDLE
    if path.is_dir():
        raise CommandError(f"--predictor {path}: is a folder, not a controller bundle (.npz)")
    try:
        bundle = load_bundle(path)
    except FileNotFoundError:
        hint = " (run `make repro` or `dvc repro train` first)" if args.predictor is None else ""
        raise CommandError(f"--predictor {path}: no such controller bundle{hint}") from None
    except BundleError as e:
        raise CommandError(f"--predictor {path}: {e}") from None
    check_rate(args, bundle.profile.camera_hz, f"the bundle {path}")
    name = getattr(args, "playfield", None) or bundle.playfield
    try:
        pf = load_playfield(name)
        bundle.check_playfield(pf)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {name}: {e}") from None
    return bundle, pf


def add_actuator(p: argparse.ArgumentParser, default: str = "sim") -> None:
    p.add_argument(
        "--actuator",
        default=default,
        help=f"what presses the buttons: {' | '.join(ACTUATOR_FORMS)} (default: %(default)s)",
    )


def _size(text: str, most: int, why: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must look like 512x285, got {text!r}") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"at least 64x64 pixels, got {text!r}")
    if w > most or h > most:
        raise argparse.ArgumentTypeError(f"at most {most}x{most} pixels ({why}), got {text!r}")
    return w, h


def render_size(text: str) -> tuple[int, int]:
    """'512x285' -> (512, 285): the synthetic camera's frame size, 64..4096 a side."""
    return _size(text, MAX_RENDER_SIDE, "4K: the synthetic camera needs no more")


def image_size(text: str) -> tuple[int, int]:
    """'5472x3648' -> (5472, 3648): a real camera's frame size, 64..32766 a side."""
    return _size(text, MAX_IMAGE_SIDE, "OpenCV maps no larger frame")


def add_render(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--render",
        type=render_size,
        default=None,
        metavar="WxH",
        help="--camera sim: render frames with the synthetic overhead camera at this size "
        "(e.g. 2048x1140; default: truth-only frames, no pixels)",
    )


def sim_camera(args, profile, background=None):
    """The simulated machine's camera of ``--params`` at ``--render``'s size (None without
    ``--render``: truth-only frames), a :class:`rig.perception.SimCameraSpec`."""
    size = getattr(args, "render", None)
    if size is None:
        return None
    from rig.perception import sim_camera_spec

    try:
        return sim_camera_spec(args.params, background or "", profile, size)
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(f"--params {args.params}: {e}") from None


def make_renderer(args, profile):
    """The synthetic overhead camera of ``--render`` (None without it)."""
    spec = sim_camera(args, profile)
    return None if spec is None else spec.renderer(profile.camera_hz)


def add_world(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--playfield",
        default=None,
        help="table in playfields/ (default: the loop profile's, or the bundle's)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of every random thing (default: 0)")


def add_record(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument(
        "--record", required=required, default=None, help="record the session into this folder"
    )
    p.add_argument(
        "--image-every",
        type=non_negative_int,
        default=None,
        help="store every k-th frame's image in the recording, 0: none (default: "
        "collect.record_image_every of --params, 10: enough to see in Foxglove what the camera "
        "saw, a tenth of the size; the stages read only the session's tables). Every image is "
        "~1 MB at 1024x570 (PNG), ~75 MB a shot. `rig replay` and `rig infer` reproduce only "
        "frames that have an image: record with 1 to replay a session frame for frame",
    )
    p.add_argument(
        "--image-format",
        choices=("png", "jpeg"),
        default=None,
        help="how images are stored (default: png, lossless: a replay sees the loop's pixels); "
        "jpeg is several times smaller, but the background model reads its artefacts as "
        "foreground, so a replay's detections differ from the loop's",
    )


def add_perception(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--perception",
        choices=("truth_noise", "tracker"),
        default=None,
        help="ball measurement (default: the loop profile's): the tracker on pixels, or "
        "simulator truth + noise; overriding the profile's changes only how the ball is "
        "measured, the rest of the loop stays the profile's",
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
    p.add_argument(
        "--predictor",
        default=None,
        help=f"controller bundle of the train stage (mpc; default: {DEFAULT_BUNDLE}); its loop "
        "profile drives the loop",
    )
    p.add_argument("--mode", choices=("asac", "sac"), default="asac", help="mpc timing mode")
    p.add_argument(
        "--position",
        type=float,
        default=None,
        help="sweep: distance along the bat to flip at, m (default: mid-bat)",
    )


def refuse_unused_flags(args) -> None:
    """Refuse a flag that the path ``args`` choose would ignore: a run that looks as asked
    but is not. One line says which flag does nothing here, why, and what it goes with."""
    camera = getattr(args, "camera", None)
    command = getattr(args, "command", "")
    if getattr(args, "render", None) is not None and camera not in (None, "sim"):
        raise CommandError(
            f"--render renders the simulator's frames (--camera sim); --camera {camera} "
            "delivers frames of its own size: drop --render"
        )
    if getattr(args, "record", None) is None:
        given = [f for f in ("image_every", "image_format") if getattr(args, f, None) is not None]
        if given:
            flags = " and ".join("--" + f.replace("_", "-") for f in given)
            raise CommandError(
                f"{flags} set how a recording stores images, and nothing is recorded: add "
                "--record DIR or drop them"
            )
    if getattr(args, "seconds", None) is not None and camera == "sim" and command != "play":
        raise CommandError(
            "--seconds stops a session on a live camera after this long; on the simulator "
            f"(--camera sim) a session ends with its shots{_shots_flag(command)}: drop --seconds"
        )
    controller = getattr(args, "controller", None)
    if controller == "mpc" and getattr(args, "position", None) is not None:
        raise CommandError(
            "--position is where the sweep controller flips (--controller sweep); the MPC "
            "(--controller mpc) chooses its own flip time: drop --position"
        )
    if command == "infer":
        if camera == "sim" and args.record is not None:
            raise CommandError(
                "--record: a dry run on the simulator (--camera sim) records nothing; record "
                "a dry run of a recording or live camera, or a simulated session with `rig "
                "control --record`"
            )
        if camera != "sim" and args.starts is not None:
            raise CommandError(
                f"--starts picks the simulated shots (--camera sim); --camera {camera} shows "
                "whatever the table does: drop --starts"
            )


def _shots_flag(command: str) -> str:
    return {"control": " (--shots)", "collect": " (the plan: --train-shots, ...)"}.get(command, "")


def need(module: str, what: str):
    """Import ``module`` or raise a CommandError saying ``what`` needs it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            raise CommandError(
                f"{what} needs {module.replace('.', '/')}.py, which this checkout does not have"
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


def load_world(args, playfield=None):
    """The simulated game of ``playfield`` (default ``--playfield``, or the default table)
    and ``--seed``."""
    from pipeline.sim import PinballGame

    name = playfield or getattr(args, "playfield", None) or "default"
    try:
        return PinballGame(name, seed=args.seed)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {name}: {e}") from e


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
    args, actuator_spec: str | None, profile, pace: bool = False, renderer=None
) -> tuple[Source, object | None]:
    """Open ``--camera`` at ``profile``'s rate; for ``sim`` also the game of the profile's
    playfield and the actuator it is synchronised with (``actuator_spec``, or a sim actuator
    that only runs the world when None), ``renderer`` rendering its frames. Returns the
    source and the actuator to command (None when ``actuator_spec`` is None). ``pace``: a
    file camera keeps its frame rate, as a live one does."""
    from rig.cameras import CameraError, open_camera

    rate = profile.camera_hz
    if args.camera == "sim":
        game = load_world(args, profile.playfield)
        if actuator_spec is None or actuator_spec == "sim":
            from rig.actuators.sim import SimActuator

            world = SimActuator(game, seed=args.seed)
            actuator = world if actuator_spec else None
        else:
            actuator = open_actuator(actuator_spec, game, args.seed)
            world = actuator
        try:
            camera = open_camera("sim", rate_hz=rate, game=game, actuator=world, renderer=renderer)
        except CameraError as e:
            raise CommandError(str(e)) from e
        return Source(camera, 1.0 / rate, game, world, renderer), actuator
    try:
        # A recording or a video states its own rate: opened as it is, it must be the
        # loop's; an image folder has none and is stamped at the loop's.
        ask = None if args.camera.startswith("file:") else rate
        camera = open_camera(args.camera, rate_hz=ask, pace=pace)
        if getattr(camera, "kind", None) == "images" or getattr(camera, "rate_hz", 0) is None:
            camera.close()
            camera = open_camera(args.camera, rate_hz=rate, pace=pace)
    except CameraError as e:
        raise CommandError(str(e)) from e
    actual = getattr(camera, "rate_hz", None)
    if actual is not None and abs(float(actual) - rate) > 1e-6:
        camera.close()
        raise CommandError(
            f"camera {args.camera} runs at {actual:g} Hz but the loop profile's rate is "
            f"{rate:g} Hz: set the camera to {rate:g} Hz (or collect and train at its rate)"
        )
    actuator = None if actuator_spec is None else open_actuator(actuator_spec, None, args.seed)
    return Source(camera, 1.0 / rate), actuator


def perception_kind(args, profile, note: bool = True) -> str:
    """The perception this command runs: the profile's unless ``--perception`` overrides
    it (said on stderr when ``note``: it is the one setting of the loop that may differ from
    the profile's, since both measure the same ball)."""
    import sys

    kind = getattr(args, "perception", None) or profile.perception.kind
    if note and kind != profile.perception.kind:
        print(
            f"note: --perception {kind} overrides the loop profile's "
            f"{profile.perception.kind}; every other loop setting is the profile's",
            file=sys.stderr,
        )
    return kind


def with_perception(profile, kind: str):
    """``profile`` measuring the ball by ``kind``."""
    if kind == profile.perception.kind:
        return profile
    return profile.model_copy(
        update={"perception": profile.perception.model_copy(update={"kind": kind})}
    )


def make_perception(args, frame, profile, playfield, renderer=None):
    """The perception of ``profile`` (after ``--perception``) for frames like ``frame``
    (the first one); ``renderer`` (the synthetic camera) gives the tracker its exact
    mapping, else ``--mapping``."""
    from rig.perception import TrackerPerception, TruthNoisePerception

    kind = perception_kind(args, profile, note=False)
    if kind == "truth_noise":
        if frame.truth is None:
            raise CommandError(
                "perception truth_noise needs simulator truth; these frames have none (a real "
                "camera or a recording without truth): use --perception tracker"
            )
        perception = TruthNoisePerception(profile.perception.sigma_m, args.seed)
    elif frame.image.size == 0:
        raise CommandError(
            "the tracker needs pixels; these frames are truth-only: render them (--render "
            "WxH) or use --perception truth_noise"
        )
    else:
        tracker = make_tracker(args, frame.image.shape[:2], profile, playfield, renderer)
        perception = TrackerPerception(tracker, tracker.mapping)
    perception_kind(args, profile)  # the note, once the perception stands
    return perception


def make_tracker(args, shape, profile, playfield, renderer=None):
    """The ball tracker of ``profile`` on ``--background`` for images of ``shape`` (H, W),
    mapping by ``--mapping`` (or the synthetic camera's exact pose), built as the stages
    build it (:func:`pipeline.vision.build.build_tracker`)."""
    from pipeline.camera.mapping import MappingError, PlayfieldMapping
    from pipeline.vision.background import load_background
    from pipeline.vision.build import build_tracker

    mapping_path = getattr(args, "mapping", None)
    missing = ["--background"] if args.background is None else []
    if mapping_path is None and renderer is None:
        missing.append("--mapping")
    if missing:
        raise CommandError(
            f"the tracker needs {' and '.join(missing)} (a background model from `rig "
            "background` and the camera's playfield mapping from `rig map`)"
        )
    try:
        model = load_background(Path(args.background))
        if mapping_path is not None:
            mapping = PlayfieldMapping.load(mapping_path)
        else:
            mapping = PlayfieldMapping.from_pose(renderer.model)
    except (OSError, ValueError, MappingError) as e:
        raise CommandError(str(e)) from e
    if tuple(model.shape[:2]) != tuple(shape):
        raise CommandError(
            f"--background {args.background} is {model.shape[1]}x{model.shape[0]} but the "
            f"frames are {shape[1]}x{shape[0]}: fit it on this camera (`rig background`)"
        )
    try:
        return build_tracker(playfield, mapping, tuple(shape), model, profile.perception)
    except ValueError as e:
        raise CommandError(f"tracker: {e}") from e


def sim_rig(args, profile, playfield, actuator: str):
    """The simulator standing in for the machine, as ``--render``, ``--background`` and
    ``--perception`` say, under ``profile`` (a :class:`rig.session.SimRig`)."""
    from pipeline.profile import check_frame_rate

    if actuator not in ("sim", "simavr"):
        raise CommandError(
            f"--camera sim presses a simulated table: use --actuator sim or simavr (the "
            f"firmware in the loop), not {actuator}"
        )
    try:
        check_frame_rate(profile, playfield)
    except ValueError as e:
        raise CommandError(str(e)) from None
    kind = perception_kind(args, profile, note=False)
    noted = functools.partial(perception_kind, args, profile)  # the note, once it stands
    profile = with_perception(profile, kind)
    if kind != "tracker":
        refuse_pixel_flags(args, kind)
        return _sim_rig(noted, profile, playfield, actuator)
    if getattr(args, "render", None) is None:
        raise CommandError(
            "perception tracker on the simulator needs pixels: add --render WxH (and the "
            "--background that `rig background --camera sim --render WxH` fitted)"
        )
    if args.background is None:
        raise CommandError(
            "the tracker needs --background (fit it with `rig background --camera sim "
            "--render WxH --out bg.npz`)"
        )
    from pipeline.camera.mapping import MappingError, PlayfieldMapping
    from rig.perception import sim_tracker_path

    spec = sim_camera(args, profile, args.background)
    try:
        # --mapping: the fiducials' mapping (`rig map`), as a real camera has; else the
        # synthetic camera's exact one
        mapping = PlayfieldMapping.load(args.mapping) if args.mapping else None
        renderer, tracker = sim_tracker_path(spec, profile, mapping)
    except (ValueError, FileNotFoundError, MappingError) as e:
        raise CommandError(f"tracker: {one_line(e)}") from None
    return _sim_rig(noted, profile, playfield, actuator, renderer, tracker)


def refuse_pixel_flags(args, kind: str) -> None:
    """Perception ``kind`` (truth_noise) reads no pixels: --render, --background and
    --mapping, which only the tracker uses, would be ignored, so they are refused."""
    given = [f"--{f}" for f in ("render", "background", "mapping") if getattr(args, f, None)]
    if given:
        source = "--perception" if getattr(args, "perception", None) else "the loop profile's"
        raise CommandError(
            f"{' '.join(given)}: perception {kind} ({source}) measures the simulator's truth "
            "and reads no pixels, so nothing would be rendered or tracked: add --perception "
            "tracker to track rendered frames, or drop them"
        )


def _sim_rig(noted, profile, playfield, actuator, *camera):
    """The SimRig (a refusal of it is a CommandError); ``noted()`` prints the --perception
    note once it stands: a refused command prints only its refusal."""
    from rig.session import SimRig

    try:
        rig = SimRig(playfield, profile, actuator, *camera)
    except ValueError as e:
        raise CommandError(str(e)) from None
    noted()
    return rig


def one_line(e: BaseException) -> str:
    """An error's message on one line (OpenCV's, for one, span several)."""
    return " ".join(str(e).split())


def check_position(playfield, position: float, what: str = "--position") -> float:
    """A distance of the ball's centre along the left bat (m, from its pivot) at which the
    ball can still touch the bat: up to its rounded tip plus the ball's radius."""
    from pipeline.control.sweep import check_on_bat

    try:
        return check_on_bat(playfield, position, what)
    except ValueError as e:
        raise CommandError(str(e)) from None


def playfield_of(args, name):
    """The playfield ``name`` (a shipped name or a YAML path) of the loop profile; a bad one
    is a CommandError naming where it came from (``--playfield``, or loop.playfield of
    ``--params``), the file, the key and what is allowed."""
    from pipeline.playfield import load_playfield

    given = getattr(args, "playfield", None) is not None
    where = "--playfield" if given else f"loop.playfield of --params {args.params}:"
    try:
        return load_playfield(name)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"{where} {name}: {e}") from None


def make_controller(args, playfield, profile, bundle=None):
    """The controller ``--controller`` names: the sweep controller flipping at
    ``--position``, or the MPC of ``bundle`` (its profile's solver and timing)."""
    if args.controller == "sweep":
        from pipeline.control.sweep import SweepController

        position = args.position
        if position is None:
            position = 0.5 * playfield.flippers["left"].length
        check_position(playfield, position)
        return SweepController(
            playfield, position, hold_s=profile.hold_s, lead_frames=profile.lead_frames
        )
    from rig.session import mpc_for

    try:
        return mpc_for(bundle.predictor, args.target, playfield, profile, args.mode,
                       enforce_deadline=args.camera != "sim")  # fmt: skip
    except (ValueError, KeyError) as e:
        raise CommandError(f"--target {args.target}: {e}") from e


def target_of(args, playfield) -> str:
    """``--target``, checked against the playfield's targets."""
    if args.target not in playfield.targets:
        raise CommandError(
            f"--target {args.target}: playfield {playfield.name} has {sorted(playfield.targets)}"
        )
    return args.target


def starts_of(args, default) -> list[str]:
    """``--starts`` (comma-separated) or ``default``, each one of the scenario's starts."""
    from pipeline.shots.schema import STARTS

    starts = args.starts.split(",") if getattr(args, "starts", None) else list(default)
    unknown = [s for s in starts if s not in STARTS]
    if unknown or not starts or len(set(starts)) != len(starts):
        raise CommandError(
            f"--starts {args.starts}: distinct names from {','.join(STARTS)}, comma-separated"
        )
    return starts


def make_recorder(args, info: dict, lockstep: bool = False):
    """A Recorder into ``--record`` (None when not asked for); ``lockstep`` runs keep no
    real time, so their recorder waits for room rather than drop."""
    if getattr(args, "record", None) is None:
        return None
    from rig.recorder import Recorder, RecorderError, RecorderParams

    every = args.image_every
    if every is None:  # the cadence of the collect stage's recordings: one setting for both
        from pipeline.params import load_section
        from stages.collect import CollectParams

        try:
            every = load_section(args.params, "collect", CollectParams).record_image_every
        except (ValueError, FileNotFoundError) as e:
            raise CommandError(f"--params {args.params}: {e}") from None
    fmt = getattr(args, "image_format", None)
    chosen = {"image_format": fmt} if fmt else {}
    try:
        return Recorder(
            args.record,
            RecorderParams(image_every=every, block_when_full=lockstep, **chosen),
            info,
        )
    except RecorderError as e:
        raise CommandError(str(e)) from e
