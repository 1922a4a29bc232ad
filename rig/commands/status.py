"""``rig status``: what the actuator reports about itself (firmware version, limits, counters)."""

from __future__ import annotations

import json

from rig.commands.common import load_world, open_actuator


def run(args) -> int:
    """Open ``--actuator``, print its status, release everything and close it."""
    # sim and simavr press a simulated table; status needs one to open them.
    game = load_world(args) if args.actuator in ("sim", "simavr") else None
    with open_actuator(args.actuator, game, args.seed) as actuator:
        status = actuator.status()
    if args.json:
        print(json.dumps(status, indent=2, default=str))
        return 0
    print(f"actuator {args.actuator}")
    width = max((len(k) for k in status), default=0)
    for key, value in status.items():
        print(f"  {key:<{width}}  {value}")
    return 0
