"""``rig replay``: a recording (or any file camera source) through the perception and the
Kalman filter of the loop profile (``--params``), written as a tracks table
(rig.schemas.TRACKS, Parquet).

A replay reproduces the live loop's detections only where it sees the loop's pixels: every
frame's image, stored losslessly (the recorder's default, PNG). What it cannot see is said in
one line each (:func:`pixel_notes`): images stored as JPEG (whose artefacts the background
model reads as foreground), or images of only some frames (``--image-every`` k > 1), whose
other frames the tracker never sees. A damaged, cut or unclosed recording is refused unless
``--accept-partial`` (:func:`check_recording_source`; ``rig infer`` uses the same).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.io import atomic_write
from rig.commands.common import (
    CommandError,
    loop_profile,
    open_source,
    perception_kind,
    playfield_of,
)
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
    report = check_recording_source(args.recording, args.accept_partial, "replays")
    source, _ = open_source(args, None, profile)
    notes = pixels_only(source, report, perception_kind(args, profile, note=False))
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
    for note in notes:
        print(f"rig replay: {note}", file=sys.stderr)
    if report is not None and not report.ok:
        print(f"rig replay: partial recording accepted: {report.message}", file=sys.stderr)
    return 0


def check_recording_source(path, accept_partial: bool, does: str = "replays"):
    """What the recording at ``path`` lost (a rig.recorder.RecordingReport); a damaged, cut
    or unclosed one is refused (one line saying exactly what was lost) unless
    ``accept_partial`` (``--accept-partial`` then ``does`` "what is there"). None for a video
    or images, which have no account of their own."""
    from rig.recorder import check_recording

    path = Path(path)
    if not (path.is_dir() and (path / "recording.mcap").exists()) and path.suffix != ".mcap":
        return None
    report = check_recording(path)
    if not report.ok and not accept_partial:
        raise CommandError(
            f"{report.message}; nothing written (--accept-partial {does} what is there)"
        )
    return report


class WithPixels:
    """A recording's frames that carry an image: the tracker cannot measure a frame whose
    image was not stored, so it is left out, and the loop sees it as a counter gap (its
    Kalman filter coasts over it, as over a frame a live camera dropped)."""

    def __init__(self, camera):
        self.camera = camera
        self.skipped = 0

    def __getattr__(self, name: str):
        return getattr(self.camera, name)

    def grab(self):
        while (frame := self.camera.grab()) is not None and frame.image.size == 0:
            self.skipped += 1
        return frame

    def close(self) -> None:
        self.camera.close()


def pixels_only(source, report, perception: str) -> list[str]:
    """Where the tracker runs on a recording (``report``: its account, None for a video or
    images): hand it only the frames with an image (``source.camera`` is wrapped in
    :class:`WithPixels`), and return one line for each way in which its pixels are not the
    live loop's: images of only some frames, lossy (JPEG) images."""
    if report is None or perception != "tracker" or not report.images_read:
        return []  # truth + noise reads no pixels; a truth-only recording is refused later
    notes = []
    recording = source.camera.recording
    if report.images_read < report.frames_read:
        every = recording.info.get("image_every")
        how = f" (recorded with --image-every {every})" if every else ""
        notes.append(
            f"{report.images_read} of {report.frames_read} frames have an image{how}: the "
            "tracker saw only those, so detections and decisions differ from the live loop's; "
            "record with --image-every 1 to reproduce it"
        )
        source.camera = WithPixels(source.camera)
    if recording.image_format() == "jpeg":
        notes.append(
            "the frames are stored as JPEG (lossy): the background model reads its artefacts "
            "as foreground, so detections may differ from the live loop's; record with "
            "--image-format png (the default) to reproduce it"
        )
    return notes
