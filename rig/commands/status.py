"""``rig status``: what the actuator reports about itself (firmware version, limits, counters).

The limits come first and read the same for every backend: the simulated actuator takes
them from firmware/src/config.h (rig/limits.py), the firmware is built from it. A backend
that reports others (a board flashed with another build, or one whose limits a host set)
is named on stderr.
"""

from __future__ import annotations

import json
import sys

from rig.commands.common import load_world, open_actuator
from rig.limits import CONFIG_H, REPORTED, firmware_limits


def format_limit(key: str, value) -> str:
    """One limit as ``rig status`` prints it (seconds; the minimum delay in us)."""
    if value is None:
        return "not reported"
    if isinstance(value, dict):
        return ", ".join(f"{k} {format_limit(key, v)}" for k, v in value.items())
    if key == "min_delay_s":
        return f"{value * 1e6:g} us"
    return f"{value:g} s"


def limit_mismatches(status: dict) -> list[str]:
    """The limits in ``status`` that differ from config.h's, as ``key: got X, config.h Y``."""
    want = firmware_limits().reported()
    return [
        f"{k}: reports {format_limit(k, status.get(k))}, config.h {format_limit(k, want[k])}"
        for k in REPORTED
        if status.get(k) != want[k]
    ]


def run(args) -> int:
    """Open ``--actuator``, print its status, release everything and close it."""
    # sim and simavr press a simulated table; status needs one to open them.
    game = load_world(args) if args.actuator in ("sim", "simavr") else None
    with open_actuator(args.actuator, game, args.seed) as actuator:
        status = actuator.status()
    for line in limit_mismatches(status):
        print(f"rig status: {args.actuator} {line} ({CONFIG_H})", file=sys.stderr)
    if args.json:
        print(json.dumps(status, indent=2, default=str))
        return 0
    print(f"actuator {args.actuator}")
    rest = {k: v for k, v in status.items() if k not in REPORTED}
    width = max((len(k) for k in (*REPORTED, *rest)), default=0)
    print("  limits (firmware/src/config.h)")
    for key in REPORTED:
        print(f"    {key:<{width}}  {format_limit(key, status.get(key))}")
    for key, value in rest.items():
        print(f"  {key:<{width + 2}}  {value}")
    return 0
