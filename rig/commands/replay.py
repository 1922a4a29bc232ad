"""``rig replay``: a recording (or any file camera source) through the tracker and the Kalman
filter, written as a tracks table (rig.schemas.TRACKS, Parquet)."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq

from pipeline.io import atomic_write
from rig.commands.common import open_source
from rig.commands.shots import MAPPING_NAME
from rig.commands.stream import dry_loop, track_table


def run(args) -> int:
    """Track every frame of ``--camera`` (a recording by default) and write ``--out``."""
    args.camera = f"file:{args.recording}"
    beside = Path(args.recording) / MAPPING_NAME
    if args.mapping is None and beside.is_file():
        args.mapping = str(beside)  # a rendered simulator recording carries its mapping
    source, _ = open_source(args, None)
    try:
        loop, _, shots = dry_loop(args, source, None, max_frames=args.frames)
    finally:
        source.camera.close()
    table = track_table(loop.records, shots)
    atomic_write(args.out, lambda tmp: pq.write_table(table, tmp))
    found = sum(r.found for r in loop.records)
    print(
        f"rig replay: {loop.frames} frames, ball found in {found}, {loop.dropped} dropped "
        f"(counter gaps) -> {args.out}"
    )
    return 0
