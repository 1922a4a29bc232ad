"""Running the rig loop over a stream of frames without pressing anything: what ``rig
infer`` (a controller's dry run) and ``rig replay`` (the tracker over a recording) share."""

from __future__ import annotations

import math
import time

import pyarrow as pa

from rig.commands.common import CommandError, make_perception
from rig.schemas import TRACKS


class Prepended:
    """``camera`` with ``first`` (already grabbed) handed out again first."""

    def __init__(self, camera, first):
        self.camera = camera
        self._first = first

    def __getattr__(self, name: str):
        return getattr(self.camera, name)

    def grab(self):
        if self._first is not None:
            frame, self._first = self._first, None
            return frame
        return self.camera.grab()

    def close(self) -> None:
        self.camera.close()


def dry_loop(args, source, controller, profile, playfield, recorder=None, max_frames=None):
    """Run every frame of ``source`` through perception, Kalman and ``controller`` with no
    actuator at all (the loop's dry run) under ``profile``; returns (loop, why it stopped,
    the stream index of each record: a recording of several simulated shots restarts its
    counter per shot)."""
    from rig.loop import RigLoop
    from rig.recorder import RecordingTap

    first = source.camera.grab()
    if first is None:
        raise CommandError(f"camera {args.camera} delivered no frame")
    perception = make_perception(args, first, profile, playfield, source.renderer)
    camera = Prepended(source.camera, first)
    tap = None
    if recorder is not None:
        # Foxglove's scene: the table, ball and bats; the tracker's camera where it has one.
        recorder.describe(playfield, getattr(perception, "mapping", None))
        tap = RecordingTap(recorder, name=f"rig {getattr(args, 'command', 'infer')}")
        camera = tap.camera(camera)
    loop = RigLoop(
        perception,
        controller,
        None,  # never an actuator: a dry run cannot press a button by mistake
        profile,
        dry_run=True,
        enforce_deadline=False,  # a dry run does not keep real time (thesis 4.3)
        sink=tap,
    )
    reason, n, last = "max_frames", 0, None
    segment, segments = 0, []  # per record: which stream of the recording it came from
    while max_frames is None or n < max_frames:
        t = time.perf_counter_ns()
        frame = camera.grab()
        arrived = time.perf_counter_ns()
        if frame is None:
            reason = "end_of_stream"
            break
        if last is not None and frame.counter <= last:
            loop.new_shot()  # a recording of several simulated shots: each restarts its clock
            segment += 1
        last = frame.counter
        loop.process(frame, capture_ns=arrived - t, received_ns=arrived)
        segments.append(segment)
        n += 1
    return loop, reason, segments


def _num(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def track_table(records, shots) -> pa.Table:
    """rig.schemas.TRACKS rows of rig.loop FrameRecords, shot ``shots[i]`` for record i."""
    rows = []
    for r, shot in zip(records, shots, strict=True):
        st = list(r.state) if r.state is not None else [None] * 6
        rows.append(
            {
                "counter": r.counter,
                "t_ns": r.t_ns,
                "shot": shot,
                "detected": bool(r.found),
                "u": _num(r.u),
                "v": _num(r.v),
                "x": _num(r.x) if r.found else None,
                "y": _num(r.y) if r.found else None,
                "kx": st[0],
                "kxdot": st[1],
                "kxddot": st[2],
                "ky": st[3],
                "kydot": st[4],
                "kyddot": st[5],
                "left_up": None,
                "right_up": None,
            }
        )
    return pa.Table.from_pylist(rows, schema=TRACKS)
