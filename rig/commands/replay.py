"""``rig replay``: a recording (or any file camera source) through the perception and the
Kalman filter of the loop profile (``--params``), written as a tracks table
(rig.schemas.TRACKS, Parquet)."""

from __future__ import annotations

import sys
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.io import atomic_write
from rig.commands.common import loop_profile, open_source, playfield_of
from rig.commands.stream import dry_loop, track_table
from rig.session import MAPPING_NAME


def run(args) -> int:
    """Track every frame of ``--camera`` (a recording by default) and write ``--out``."""
    args.camera = f"file:{args.recording}"
    beside = Path(args.recording) / MAPPING_NAME
    if args.mapping is None and beside.is_file():
        args.mapping = str(beside)  # a rendered simulator recording carries its mapping
    if args.perception is None:
        args.perception = "tracker"  # what a replay is for: the tracker on recorded pixels
    profile = loop_profile(args)
    playfield = playfield_of(args, profile.playfield)
    report = _check(args)
    source, _ = open_source(args, None, profile)
    try:
        loop, _, shots = dry_loop(args, source, None, profile, playfield, max_frames=args.frames)
    finally:
        source.camera.close()
    table = track_table(loop.records, shots)
    atomic_write(args.out, lambda tmp: pq.write_table(table, tmp))
    found = sum(r.found for r in loop.records)
    print(
        f"rig replay: {loop.frames} frames, ball found in {found}, {loop.dropped} dropped "
        f"(counter gaps) -> {args.out}"
    )
    if report is not None and not report.ok:
        print(f"rig replay: partial recording accepted: {report.message}", file=sys.stderr)
    return 0


def _check(args):
    """What the recording lost; a damaged, cut or unclosed one stops the replay (one line
    saying exactly what was lost) unless ``--accept-partial``. None for a video or images."""
    from rig.commands.common import CommandError
    from rig.recorder import check_recording

    path = Path(args.recording)
    if not (path.is_dir() and (path / "recording.mcap").exists()) and path.suffix != ".mcap":
        return None
    report = check_recording(path)
    if not report.ok and not args.accept_partial:
        raise CommandError(
            f"{report.message}; nothing written (--accept-partial replays what is there)"
        )
    return report
