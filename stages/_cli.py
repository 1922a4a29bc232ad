"""The command line every stage shares: ``python -m stages.NAME [--params FILE] [--root DIR]``.

A stage's ``main`` names what it runs and how it reports; this module parses the common
arguments and turns a bad param, a bad flag or a missing or unreadable input into one line on
stderr and exit code 2, the same for every stage. After a stage has written its outputs it
records their provenance beside them (:func:`pipeline.provenance.record_stage`: commit, dirty
flag, dates, digests), never inside them, and says in one line when the installed packages
are not the lock's (the outputs' bytes may then differ from the committed dvc.lock).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pipeline.cli import OneLineParser
from pipeline.provenance import LOCK, provenance_path, record_stage


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def check_root(root: Path, must_exist: bool = False) -> None:
    """Refuse a ``--root`` that is a file (or, when ``must_exist``, that does not exist)."""
    if root.exists() and not root.is_dir():
        raise ValueError(f"--root {root}: is a file, not the folder of the stage's inputs")
    if must_exist and not root.is_dir():
        raise ValueError(f"--root {root}: no such folder (the repository root to read)")


def stage_main(
    name: str,
    doc: str | None,
    argv: Sequence[str] | None,
    run: Callable[[argparse.Namespace], Any],
    report: Callable[[Any], None],
    *,
    processes: bool = False,
    params: bool = True,
    reads_root: bool = False,
    user_errors: tuple[type[BaseException], ...] = (),
) -> int:
    """Parse ``argv``, call ``run(args)``, then ``report(result)``; returns the exit code.

    ``args`` has ``root`` and (unless not ``params``) ``params``; with ``processes`` also
    ``processes`` (-j) and ``no_progress``, for stages that fan out over worker processes.
    ``reads_root``: the stage only reads what others wrote under ``--root``, so it must exist.
    ``user_errors``: the stage's own exceptions that mean a bad input, reported alike.
    """
    ap = OneLineParser(prog=f"stages.{name}", description=(doc or "").splitlines()[0])
    if params:
        ap.add_argument("--params", type=Path, default=Path("params.yaml"), help="params file")
    ap.add_argument("--root", type=Path, default=Path("."), help="where inputs and outputs are")
    if processes:
        ap.add_argument(
            "-j",
            "--processes",
            type=positive_int,
            default=None,
            help="worker processes (default: params)",
        )
        ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    started = datetime.now(UTC)
    try:
        check_root(args.root, must_exist=reads_root)
        result = run(args)
        record = record_stage(name, args.root, started, args.params if params else None)
    # ValueError: bad params or inputs (pydantic's, the stages' own, an unreadable table);
    # OSError: a file that is missing, a folder, or cannot be written. Both name the file.
    except (ValueError, OSError, *user_errors) as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2
    report(result)
    if record["lock_mismatches"]:
        off = record["lock_mismatches"]
        more = f" and {len(off) - 3} more" if len(off) > 3 else ""
        print(f"{name}: installed packages differ from {LOCK}: {', '.join(off[:3])}{more}; "
              f"outputs may differ in bytes from the committed dvc.lock (make install fixes it; "
              f"see {args.root / provenance_path(name)})", file=sys.stderr)  # fmt: skip
    return 0
