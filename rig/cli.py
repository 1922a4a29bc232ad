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
    return parser


def _play(args: argparse.Namespace) -> int | None:
    # Imported only when used: pygame and the simulator are slow to load and need no
    # loading for `rig --help` or the other commands.
    import rig.play

    return rig.play.run(args)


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
