"""Command line of the rig runner: rig COMMAND [options].

Every refusal is one line, ``rig COMMAND: message``: a bad flag (exit 2), a bad input or
setting (exit 1). Ctrl-C or SIGTERM anywhere releases every output first, then prints one
line saying what was saved and where, and exits 130 or 143.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Sequence

from pipeline.cli import OneLineParser
from rig.commands import common


def _positive_float(text: str) -> float:
    value = float(text)
    # inf/nan would make the real-time loop spin forever or never advance.
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="rig", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    play = commands.add_parser("play", help="play a simulated table by hand")
    play.add_argument(
        "--playfield", default="default", help="table name in playfields/ (default: %(default)s)"
    )
    play.add_argument(
        "--speed",
        type=_positive_float,
        default=1.0,
        help="simulated seconds per wall-clock second where paced: a window, or --headless "
        "--realtime; the game is the same at any speed (default: %(default)s)",
    )
    play.add_argument(
        "--seconds",
        type=_positive_float,
        default=None,
        help="exit after this many simulated seconds (default: run until the window closes)",
    )
    play.add_argument(
        "--headless",
        action="store_true",
        help="run without opening a window, as fast as the CPU allows (unless --realtime)",
    )
    play.add_argument(
        "--realtime",
        action="store_true",
        help="with --headless: pace the run to the wall clock (times --speed) as a window is",
    )
    play.add_argument(
        "--seed",
        type=common.seed,
        default=None,
        help="seed of the simulator's and the scripted player's randomness: same seed, same "
        "game (default: a fresh one each run)",
    )
    play.add_argument(
        "--autoplay",
        action="store_true",
        help="let the scripted player press the keys (on with --headless --seconds)",
    )
    play.set_defaults(handler=_play)

    calibrate = commands.add_parser(
        "calibrate", help="calibrate a camera from photos of a printed ChArUco board"
    )
    calibrate.add_argument("--images", required=True, help="folder of board photos")
    calibrate.add_argument(
        "--squares", default="5x7", help="squares across x down, e.g. 5x7 (default: %(default)s)"
    )
    calibrate.add_argument(
        "--square",
        type=_positive_float,
        default=0.04,
        help="square side in metres (default: %(default)s)",
    )
    calibrate.add_argument(
        "--marker",
        type=_positive_float,
        default=0.02,
        help="marker side in metres (default: %(default)s)",
    )
    calibrate.add_argument(
        "--dictionary", default="DICT_6X6_250", help="ArUco dictionary (default: %(default)s)"
    )
    calibrate.add_argument(
        "--legacy", action="store_true", help="board printed with the pre-4.6 OpenCV layout"
    )
    calibrate.add_argument(
        "--no-second-pass",
        action="store_true",
        help="skip the second detection through the first estimate's distortion",
    )
    calibrate.add_argument(
        "--out", required=True, type=common.output_file, help="camera model YAML to write"
    )
    calibrate.add_argument(
        "--capture",
        action="store_true",
        help="first capture views of the board from --camera into --images (a new folder)",
    )
    common.add_camera(calibrate, default="opencv:0")
    common.add_render(calibrate)
    common.add_world(calibrate)
    calibrate.add_argument(
        "--views", type=common.positive_int, default=20, help="views to capture (default: 20)"
    )
    calibrate.add_argument(
        "--every",
        type=common.positive_int,
        default=15,
        help="frames between captured views, for varied poses (default: 15)",
    )
    calibrate.add_argument(
        "--min-corners",
        type=common.positive_int,
        default=6,
        help="corners a captured view must show (default: 6)",
    )
    calibrate.set_defaults(handler=_calibrate)

    background = commands.add_parser(
        "background", help="capture empty-table frames and fit the background model"
    )
    common.add_camera(background)
    common.add_render(background)
    common.add_world(background)
    background.add_argument(
        "--frames",
        type=common.bounded_int(1, common.MAX_BACKGROUND_FRAMES, "the thesis fits on 100"),
        default=100,
        help="frames to fit (default: 100)",
    )
    background.add_argument(
        "--skip",
        type=common.bounded_int(0, common.MAX_SKIP, "20 s at 50 Hz between frames"),
        default=0,
        help="frames skipped between captured ones (default: 0)",
    )
    background.add_argument(
        "--kind",
        choices=("gmm", "averaging"),
        default="gmm",
        help="gmm: the thesis' K = 2 mixture (eq 4.3); averaging: the mean (eq 4.2)",
    )
    background.add_argument(
        "--k-sigma",
        type=_positive_float,
        default=None,
        help="gmm: background within k sigma (default: background.k_sigma of --params)",
    )
    background.add_argument(
        "--threshold",
        type=_positive_float,
        default=None,
        help="averaging: grey-level threshold (default: background.averaging_threshold)",
    )
    background.add_argument(
        "--out", required=True, type=common.output_file, help="background model file (.npz)"
    )
    background.set_defaults(handler=_command("background"))

    mapping = commands.add_parser(
        "map",
        help="pixel -> playfield mapping from the playfield's ArUco fiducials, or from "
        "points you picked (--points, --corners)",
    )
    common.add_camera(mapping)
    common.add_render(mapping)
    common.add_world(mapping)
    mapping.add_argument(
        "--camera-model", default=None, help="calibrated camera YAML (`rig calibrate`)"
    )
    picked = mapping.add_mutually_exclusive_group()
    picked.add_argument(
        "--points",
        default=None,
        help="no fiducials: YAML/JSON list of >= 4 `{px: [u, v], xy: [x, y]}` (x, y in m, "
        "origin at the left flipper pivot, x right, y up the playfield; `xy_in` in inches) "
        "or CSV u,v,x,y, or `{corners: [4 x [u, v]], size: [W, H]}` as --corners; without "
        "--camera-model lens distortion is ignored",
    )
    picked.add_argument(
        "--corners",
        default=None,
        metavar="U0,V0,U1,V1,U2,V2,U3,V3",
        help="no fiducials: the playfield's corners in pixels, seen by the player: "
        "bottom-left (left end of the edge nearest the player, below the left outlane), "
        "bottom-right, top-right, top-left (the backbox end); the origin is then the "
        "bottom-left corner, x right, y up the playfield",
    )
    mapping.add_argument(
        "--size",
        default=None,
        metavar="WxH",
        help="with --corners: the playfield's width x height in m (e.g. 0.51x1.07, or 20.25x42in)",
    )
    mapping.add_argument(
        "--image-size",
        type=common.image_size,
        default=None,
        metavar="WxH",
        help="with --points/--corners and no --camera-model: the size of the frames the "
        "points were picked in (default: a frame's from --camera)",
    )
    mapping.add_argument(
        "--mask-polygon",
        default=None,
        help="YAML/JSON list of [u, v] pixels around where the ball may be, saved in the "
        "mapping for the tracker's fixed mask (the format of `rig track-eval --mask`)",
    )
    mapping.add_argument(
        "--out", required=True, type=common.output_file, help="mapping YAML to write"
    )
    mapping.set_defaults(handler=_command("map"))

    collect = commands.add_parser(
        "collect",
        help="sample collection mode: the collect stage's plan of swept shots, recorded",
    )
    _session_options(collect, controller="sweep")
    collect.add_argument(
        "--sweep",
        nargs=2,
        type=float,
        default=None,
        metavar=("LO", "HI"),
        help="flip positions along the bat, m (default: collect.sweep_m of --params)",
    )
    collect.add_argument(
        "--train-shots",
        type=common.split_count,
        default=None,
        help="training shots per start (default: collect.train_shots of --params)",
    )
    collect.add_argument(
        "--validation-shots",
        type=common.split_count,
        default=None,
        help="validation shots per start (default: collect.validation_shots of --params)",
    )
    # None: collect refuses a controller flag given to it (it would be ignored).
    collect.set_defaults(
        handler=_command("collect"), seed=None, controller=None, target=None, predictor=None,
        mode=None, position=None,
    )  # fmt: skip

    control = commands.add_parser("control", help="real-time control mode: aim shots at a target")
    _session_options(control, controller="mpc")
    control.add_argument(
        "--shots", type=common.shot_count, default=10, help="shots to make (default: 10)"
    )
    control.add_argument(
        "--trial",
        default="control",
        help="sim: the seed stream; the evaluate stage's trial names (models, sac_vs_asac, ...) "
        "with its evaluate.seed replay its shots (default: %(default)s)",
    )
    control.set_defaults(handler=_command("control"))

    infer = commands.add_parser(
        "infer", help="dry run of a controller on a recording or live stream: never actuates"
    )
    common.add_camera(infer)
    common.add_render(infer)
    common.add_world(infer)
    common.add_perception(infer)
    common.add_controller(infer, default="mpc")
    common.add_record(infer)
    infer.add_argument("--frames", type=common.positive_int, default=None, help="stop after N")
    infer.add_argument(
        "--shots", type=common.shot_count, default=4, help="--camera sim: shots (default: 4)"
    )
    infer.add_argument("--starts", default=None, help="--camera sim: comma-separated starts")
    infer.add_argument(
        "--accept-partial",
        action="store_true",
        help="--camera file: run on a damaged, cut or unclosed recording as far as it can be "
        "read (without it such a recording is refused, saying what was lost)",
    )
    infer.set_defaults(handler=_command("infer"))

    replay = commands.add_parser("replay", help="a recording through the tracker -> tracks parquet")
    replay.add_argument("recording", help="recording folder or .mcap file (or video, images)")
    replay.add_argument(
        "--fps", type=_positive_float, default=None, help="the loop profile's rate (a check)"
    )
    common.add_params(replay)
    common.add_world(replay)
    common.add_perception(replay)
    replay.add_argument("--frames", type=common.positive_int, default=None, help="stop after N")
    replay.add_argument(
        "--out", required=True, type=common.output_file, help="tracks table to write (.parquet)"
    )
    replay.add_argument(
        "--accept-partial",
        action="store_true",
        help="replay a damaged, cut or unclosed recording as far as it can be read (without "
        "it such a recording is refused, saying what was lost)",
    )
    replay.set_defaults(handler=_command("replay"))

    track_eval = commands.add_parser(
        "track-eval", help="score the ball tracker on your own labelled frames (YOLO txt)"
    )
    track_eval.add_argument("--images", default=None, help="folder of the frames")
    track_eval.add_argument(
        "--video", default=None,
        help="a video in place of --images: labels named by frame number from 0 (CVAT)",
    )  # fmt: skip
    track_eval.add_argument(
        "--labels", required=True, help="folder of their YOLO txt labels (may be --images)"
    )
    track_eval.add_argument(
        "--background",
        default=None,
        help="background model (.npz, `rig background`; default: fitted on the frames whose "
        "label is empty, at least 20)",
    )
    track_eval.add_argument(
        "--ball-radius", type=_positive_float, default=None, help="the ball's radius, px"
    )
    track_eval.add_argument(
        "--mask", default=None, help="YAML/JSON list of [u, v] px: where the ball may be"
    )
    track_eval.add_argument("--mapping", default=None, help="mapping YAML (gives the radius)")
    track_eval.add_argument("--playfield", default=None, help="the table --mapping maps")
    track_eval.add_argument(
        "--method", choices=("tracker", "mog2"), default="tracker",
        help="our tracker on the GMM, or on the OpenCV MOG2 peer (default: %(default)s)",
    )  # fmt: skip
    track_eval.add_argument(
        "--sequence", action="store_true",
        help="the frames are one video in file-name order (default: each tracked alone)",
    )  # fmt: skip
    track_eval.add_argument(
        "--out", default="track-eval", help="results folder (default: %(default)s)"
    )
    common.add_params(track_eval)
    track_eval.set_defaults(handler=_track_eval)

    status = commands.add_parser(
        "status", help="actuator status: firmware version, limits, counters"
    )
    common.add_actuator(status)
    common.add_world(status)
    status.add_argument("--json", action="store_true", help="print the status as JSON")
    status.set_defaults(handler=_command("status"))
    return parser


def _session_options(p: argparse.ArgumentParser, controller: str) -> None:
    common.add_camera(p)
    common.add_render(p)
    common.add_actuator(p)
    common.add_world(p)
    common.add_perception(p)
    common.add_controller(p, default=controller)
    common.add_record(p)
    p.add_argument(
        "--starts",
        default=None,
        help="comma-separated shot starts (collect default: collect.starts of --params; "
        "control: all four); on hardware the start each shot is fed from",
    )
    p.add_argument(
        "--seconds", type=_positive_float, default=None, help="hardware: stop after this long"
    )


def _command(name: str):
    """The handler of ``rig NAME``: rig.commands.NAME.run, imported when used."""

    def handler(args: argparse.Namespace) -> int | None:
        import importlib

        from pipeline.playfield import PlayfieldError
        from rig.actuators.base import ActuatorError
        from rig.cameras.base import CameraError
        from rig.protocol import ProtocolError
        from rig.recorder import RecorderError

        module = importlib.import_module(f"rig.commands.{name}")
        user_errors = (common.CommandError, CameraError, ActuatorError, RecorderError,
                       PlayfieldError)  # fmt: skip
        try:
            return _refusing(name, _checked(module.run), args, user_errors)
        except ProtocolError as e:
            print(
                f"rig {name}: the firmware and this host disagree on the protocol: {e}",
                file=sys.stderr,
            )
            return 1

    return handler


def _checked(run):
    """``run``, after refusing the flags its command would ignore (common.refuse_unused_flags)."""

    def checked(args: argparse.Namespace) -> int | None:
        common.refuse_unused_flags(args)
        return run(args)

    return checked


def _refusing(command: str, run, args, user_errors=(), prefix: str = "") -> int | None:
    """``run(args)``, a user error (one of ``user_errors``) or a refusal of the file system
    (an OSError: a read-only output folder, a file where a folder should be, a full disk)
    printed as ``rig COMMAND: [prefix]message`` in one line, exit status 1. Outputs are
    written atomically, so a refused write leaves nothing behind."""
    from pipeline.cli import os_error_line

    try:
        return run(args)
    except user_errors as e:
        print(f"rig {command}: {prefix}{common.one_line(e)}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"rig {command}: {os_error_line(e)}", file=sys.stderr)
        return 1


def _track_eval(args: argparse.Namespace) -> int | None:
    # Its own handler: the module is track_eval, the command (in its refusals) track-eval.
    import rig.commands.track_eval

    return _refusing("track-eval", rig.commands.track_eval.run, args, (common.CommandError,))


def _play(args: argparse.Namespace) -> int | None:
    # Imported only when used: pygame and the simulator are slow to load and need no
    # loading for `rig --help` or the other commands.
    import rig.play
    from pipeline.playfield import PlayfieldError

    prefix = f"--playfield {args.playfield}: "
    return _refusing("play", rig.play.run, args, (PlayfieldError,), prefix)


def _calibrate(args: argparse.Namespace) -> int | None:
    # Imported only when used: OpenCV takes a while to load.
    import rig.calibrate
    from pipeline.playfield import PlayfieldError

    def run(args: argparse.Namespace) -> int | None:
        if args.render is not None and not args.capture:
            raise common.CommandError(
                "--render is the size of the simulated camera that --capture captures the "
                "board from; without --capture the photos in --images are calibrated: drop it"
            )
        return rig.calibrate.run(args)

    return _refusing("calibrate", run, args, (common.CommandError, PlayfieldError))


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rig ARGV``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    with _stop_signals():
        try:
            status = args.handler(args)
        except KeyboardInterrupt as stop:
            return _stopped(args.command, stop)
    return 0 if status is None else int(status)


class _stop_signals:
    """SIGTERM stops a command as Ctrl-C does (a KeyboardInterrupt that says which signal),
    so that it too releases the outputs and says what was saved; restored on exit. Ctrl-C
    gets the same handler (unless the process was started with it ignored), which waits out
    a physics callback instead of raising inside it, where the stop would be lost."""

    def __enter__(self):
        from rig.stop import stop_signal

        self._old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) != signal.SIG_IGN:
                self._old[sig] = signal.signal(sig, stop_signal)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def _stopped(command: str, stop: KeyboardInterrupt) -> int:
    """One line for a command stopped by a signal; returns 128 + the signal's number."""
    from rig.stop import stop_summary

    signum, line = stop_summary(stop)
    print(f"rig {command}: {line}", file=sys.stderr, flush=True)
    return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
