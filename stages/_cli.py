"""The command line every stage shares: ``python -m stages.NAME [--params FILE] [--root DIR]``.

A stage's ``main`` names what it runs and how it reports; this module parses the common
arguments and turns a bad param or a missing input into one line on stderr and exit code 2,
the same for every stage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def stage_main(
    name: str,
    doc: str | None,
    argv: Sequence[str] | None,
    run: Callable[[argparse.Namespace], Any],
    report: Callable[[Any], None],
    *,
    processes: bool = False,
) -> int:
    """Parse ``argv``, call ``run(args)``, then ``report(result)``; returns the exit code.

    ``args`` has ``params`` and ``root``; with ``processes`` also ``processes`` (-j) and
    ``no_progress``, for stages that fan out over worker processes.
    """
    ap = argparse.ArgumentParser(prog=f"stages.{name}", description=(doc or "").splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"), help="params file")
    ap.add_argument("--root", type=Path, default=Path("."), help="where inputs and outputs are")
    if processes:
        ap.add_argument(
            "-j", "--processes", type=int, default=None, help="worker processes (default: params)"
        )
        ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        result = run(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2
    report(result)
    return 0
