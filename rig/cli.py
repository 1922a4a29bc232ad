"""Command line of the rig runner: ``rig <command> [options]``."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence


def _positive_float(text: str) -> float:
    value = float(text)
    # inf/nan would make the real-time loop spin forever or never advance.
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rig", description=__doc__)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    play = commands.add_parser("play", help="play a simulated table by hand")
    play.add_argument(
        "--playfield", default="default", help="table name in playfields/ (default: %(default)s)"
    )
    play.add_argument(
        "--speed",
        type=_positive_float,
        default=1.0,
        help="simulated seconds per wall-clock second (default: %(default)s)",
    )
    play.add_argument(
        "--seconds",
        type=_positive_float,
        default=None,
        help="exit after this many simulated seconds (default: run until the window closes)",
    )
    play.add_argument("--headless", action="store_true", help="run without opening a window")
    play.add_argument("--seed", type=int, default=None, help="seed of the simulator's randomness")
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
    calibrate.add_argument("--out", required=True, help="camera model YAML to write")
    calibrate.set_defaults(handler=_calibrate)
    return parser


def _play(args: argparse.Namespace) -> int | None:
    # Imported only when used: pygame and the simulator are slow to load and need no
    # loading for `rig --help` or the other commands.
    import rig.play

    return rig.play.run(args)


def _calibrate(args: argparse.Namespace) -> int | None:
    # Imported only when used: OpenCV takes a while to load.
    import rig.calibrate

    return rig.calibrate.run(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    status = args.handler(args)
    return 0 if status is None else int(status)


if __name__ == "__main__":
    sys.exit(main())
