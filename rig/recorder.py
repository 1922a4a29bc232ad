"""The data buffer and recorder of thesis section 4.3: the real-time loop hands every frame's
facts to a bounded in-memory buffer and goes on; a background thread writes them to disk.

A recording is a folder::

    recording.mcap        camera frames (foxglove.CompressedImage), ball overlay, ball, flippers,
                          simulator truth, decisions, actuator commands and acks; for Foxglove's
                          3D panel the table, ball and bats (foxglove.SceneUpdate), the camera's
                          calibration and pose; the loop's log (foxglove.Log) (rig/schemas.py)
    tracks/part-*.parquet one row per frame (rig.schemas.TRACKS), one part file per chunk
    summary.json          written by close(): counts written and dropped, how log times map to
                          the camera's; absent after a crash

Log times are Unix time: the first message at the recorder's start by the wall clock, the
camera clock running on from there (the camera's own stamps stay in the payloads). A
``reproducible`` recording (RecorderParams) holds no wall-clock fact at all: it starts at a
fixed instant and leaves the measured latencies out, so the same session gives the same
bytes, as the collect stage's per-shot recordings must (DVC hashes them).

Crash safety: the writer ends an MCAP chunk every ``chunk_frames`` frames (or ``chunk_bytes``,
or ``chunk_seconds`` of wall time), hands it to the operating system and writes the chunk's
track rows as their own Parquet part (atomically). A SIGKILL therefore loses only the chunk in
progress and what still waited in the buffer; :func:`read_recording` reads an MCAP file that
has no summary section (mcap's ``make_reader`` refuses one) and a damaged one: it reads up to
an unreadable stretch, then goes on at the next intact chunk (rig/mcap_recover.py).
:func:`check_recording` (or :meth:`Recording.damage`) says what was lost: frames, time spans,
bytes, and whether the writer closed the file.

The buffer never blocks the loop: when it is full, the new item is dropped and counted by kind,
and the counts land in ``summary.json`` and the ``/rig/stats`` message. So does every frame that
:class:`RecordingTap` had to write without its pixels (``frame_pixels``: the loop took it after
the tap had let its image go): a recording's accounts always agree with what it holds.
"""

from __future__ import annotations

import base64
import json
import os
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.records import Channel as McapChannel
from mcap.records import Header, Message, Metadata, Statistics
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.camera.frame import Frame, FrameTruth
from pipeline.io import atomic_write, write_json
from rig import foxglove, schemas
from rig.mcap_recover import MAGIC, Gap, RecoveringReader, is_closed
from rig.protocol import FIRE as _FIRE_CMD
from rig.stop import in_c_callback, make_stop, note_saved, raise_stop

MCAP_NAME = "recording.mcap"
TRACKS_DIR = "tracks"
SUMMARY_NAME = "summary.json"
LIBRARY = "pinball-lab rig recorder"  # the MCAP header's library field of our recordings
# Where a reproducible recording's log times start (2026-01-01 00:00 UTC): a fixed instant,
# so that Foxglove shows a date (not 1970) and the same session gives the same bytes.
REPRODUCIBLE_START_NS = 1_767_225_600 * 1_000_000_000
# What a reproducible recording leaves out: the loop's measured latencies (wall clock).
WALL_CLOCK_FIELDS = {
    "/rig/loop": ("capture_us", "track_us", "estimate_us", "decide_us", "send_us", "total_us"),
    "/control/decision": ("latency_us",),
}


class RecorderError(RuntimeError):
    """The recorder could not write (disk full, folder not writable, ...); says which file."""


class RecorderParams(BaseModel):
    """How a session is recorded (``params.yaml`` section ``recorder`` where a stage uses one)."""

    model_config = ConfigDict(extra="forbid")

    chunk_frames: int = Field(118, ge=1, description="frames per chunk (118: 1 s at 118 fps)")
    chunk_bytes: int = Field(4 << 20, ge=1024, description="end a chunk past this many bytes")
    chunk_seconds: float = Field(1.0, gt=0, description="end a chunk this old (wall clock)")
    image_every: int = Field(1, ge=0, description="store every k-th frame's image (0: none)")
    image_format: Literal["png", "jpeg"] = Field(
        "png",
        description="png: lossless, a replay sees the pixels the loop saw; jpeg: several "
        "times smaller, but its artefacts read as foreground to the background model, so a "
        "replay's detections differ from the loop's (issue 27: 59% against 99.7% at 1024x570)",
    )
    jpeg_quality: int = Field(90, ge=1, le=100, description="image_format jpeg only")
    buffer_frames: int = Field(256, ge=1, description="frames the data buffer holds")
    skip_images_backlog: float = Field(
        0.5,
        gt=0,
        le=1,
        description="while the buffer is fuller than this fraction, store frames without "
        "their image (counted): the ball data keeps up when JPEG encoding cannot",
    )
    buffer_events: int = Field(1024, ge=1, description="commands/acks/decisions it holds")
    history_frames: int = Field(600, ge=0, description="recent ball rows kept for readers")
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    fsync: bool = Field(False, description="fsync each chunk (power loss; not needed for kill)")
    block_when_full: bool = Field(
        False,
        description="wait for room instead of dropping: only for runs that keep no real time "
        "(the lockstep simulator); a real-time loop must never block",
    )
    reproducible: bool = Field(
        False,
        description="leave every wall-clock fact out, so that the same session gives the same "
        "bytes (the collect stage's per-shot recordings, which DVC hashes): log times start "
        "at REPRODUCIBLE_START_NS instead of now, the loop's measured latencies are not "
        "written, chunks end by frame count and size only; needs block_when_full (a full "
        "buffer drops by timing)",
    )

    @model_validator(mode="after")
    def _reproducible_blocks(self) -> RecorderParams:
        if self.reproducible and not self.block_when_full:
            raise ValueError(
                "reproducible: true needs block_when_full: true (a buffer that drops when full "
                "drops by timing, different frames on every run)"
            )
        return self


@dataclass(frozen=True)
class FrameEntry:
    """What the loop knows about one frame. The recorder keeps a reference to ``frame.image``:
    a camera must hand out a new array per frame (every backend in rig/cameras does)."""

    frame: Frame
    uv: tuple[float, float] | None = None  # detection, distorted px
    xy: tuple[float, float] | None = None  # measured position, playfield m
    state: np.ndarray | None = None  # Kalman [x, xdot, xddot, y, ydot, yddot]
    flippers_up: dict[str, bool] | None = None
    flipper_angles: dict[str, float] | None = None
    shot: int = -1
    loop: dict | None = None  # the rig loop's facts (rig.schemas.LOOP): latency split, gap
    # The recording's own running clock where the camera's restarts (one simulated game per
    # shot); the log time is this (else t_ns) mapped onto the recording's start.
    log_ns: int | None = None


class DataBuffer:
    """Bounded FIFO between the real-time loop and the writer; :meth:`put` never blocks.

    Frames (large: they hold images) and events (small, and the ones a shot's analysis cannot
    do without) have separate capacities, so a burst of frames never pushes out an ack.
    """

    def __init__(self, frames: int, events: int, history: int = 0):
        self._capacity = {"frame": frames, "event": events}
        self._count = {"frame": 0, "event": 0}
        self._items: deque = deque()
        self._cond = threading.Condition()
        self.dropped: Counter[str] = Counter()  # by topic ("frame" for whole frames)
        self.history: deque = deque(maxlen=history)  # recent ball rows (thesis: for replays)
        self._aborted = False

    def abort(self) -> None:
        """The consumer is gone: refuse (and count) everything from now on, wake waiters."""
        with self._cond:
            self._aborted = True
            self._cond.notify_all()

    def put(self, kind: Literal["frame", "event"], item, name: str, block: bool = False) -> bool:
        """Queue ``item``; False (and counted under ``name``) when that kind is full, or with
        ``block`` wait for room (only where no clock is to be kept: the lockstep simulator)."""
        with self._cond:
            while block and not self._aborted and self._count[kind] >= self._capacity[kind]:
                self._cond.wait()
            if self._aborted or self._count[kind] >= self._capacity[kind]:
                self.dropped[name] += 1
                return False
            self._count[kind] += 1
            self._items.append((kind, item))
            self._cond.notify()
        return True

    def count_dropped(self, name: str, n: int = 1) -> None:
        """Count ``n`` items lost before they reached the buffer (the tap's, under ``name``),
        so that summary.json and ``/rig/stats`` report them with the buffer's own."""
        with self._cond:
            self.dropped[name] += n

    def put_control(self, item) -> None:
        """Queue a control item (stop) past every capacity."""
        with self._cond:
            self._items.append(("control", item))
            self._cond.notify()

    def get(self, timeout: float):
        """The oldest item as (kind, item), or None after ``timeout`` seconds of nothing."""
        with self._cond:
            if not self._items and not self._cond.wait(timeout):
                return None
            if not self._items:
                return None
            kind, item = self._items.popleft()
            if kind in self._count:
                self._count[kind] -= 1
                self._cond.notify_all()  # a producer waiting for room (block=True)
            return kind, item

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    @property
    def frames_queued(self) -> int:
        """Frames waiting for the writer."""
        return self._count["frame"]


def _time(t_ns: int) -> dict:
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


def _floats(values) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def _truth_dict(counter: int, truth: FrameTruth) -> dict:
    return {
        "counter": counter,
        "ball_visible": bool(truth.ball_visible),
        "ball_xy": _floats(truth.ball_xy),
        "ball_uv": _floats(truth.ball_uv),
        "ball_velocity": _floats(truth.ball_velocity),
        "flippers_up": {k: bool(v) for k, v in truth.flippers_up.items()},
        "flipper_angles": {k: float(v) for k, v in truth.flipper_angles.items()},
    }


def _track_row(rec: FrameEntry) -> dict:
    f = rec.frame
    uv, xy = rec.uv, rec.xy
    state = [None] * 6 if rec.state is None else [float(s) for s in np.asarray(rec.state)[:6]]
    flippers = rec.flippers_up or {}
    return {
        "counter": int(f.counter),
        "t_ns": int(f.t_ns),
        "shot": int(rec.shot),
        "detected": uv is not None or xy is not None,
        "u": None if uv is None else float(uv[0]),
        "v": None if uv is None else float(uv[1]),
        "x": None if xy is None else float(xy[0]),
        "y": None if xy is None else float(xy[1]),
        "kx": state[0],
        "kxdot": state[1],
        "kxddot": state[2],
        "ky": state[3],
        "kydot": state[4],
        "kyddot": state[5],
        "left_up": flippers.get("left"),
        "right_up": flippers.get("right"),
    }


class Recorder:
    """Records one session into the folder ``path`` (created; must not hold a recording).

    Call :meth:`record_frame` once per frame and :meth:`record_event` (or the helpers
    :meth:`record_decision`, :meth:`record_command`, :meth:`record_ack`, :meth:`log`) from
    the loop; all return at once. :meth:`close` (also on ``with`` exit) drains the buffer and
    finishes the file.

    ``playfield`` and ``camera`` (or :meth:`describe`, later) give Foxglove its scene: the
    table once, the ball and the flipper bats every frame, the camera's calibration and its
    pose in the playfield (rig/foxglove.py).

    Log times: the first message is logged at the wall clock's time when the recorder
    started (``REPRODUCIBLE_START_NS`` for a reproducible one), the camera clock running
    on from there: log time = start + (camera time - the first message's camera time). The
    camera's own time stays in the payloads (``/ball``'s ``t_ns``); the metadata record and
    summary.json say how the two map.
    """

    def __init__(
        self,
        path: str | Path,
        params: RecorderParams | None = None,
        info: dict[str, str] | None = None,
        playfield=None,
        camera=None,
    ):
        self.path = Path(path)
        self.params = params or RecorderParams()
        if (self.path / MCAP_NAME).exists():
            raise RecorderError(
                f"{self.path} already holds a recording: choose a new folder or delete it"
            )
        try:
            (self.path / TRACKS_DIR).mkdir(parents=True, exist_ok=True)
            self._file = open(self.path / MCAP_NAME, "wb")
        except OSError as e:
            raise RecorderError(f"cannot create a recording in {self.path}: {e}") from e
        p = self.params
        compression = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[p.compression]
        # The library's own size trigger is disabled: chunks end only where this class ends
        # them, because each end is also a flush to the OS and a Parquet part.
        self._writer = Writer(self._file, chunk_size=1 << 62, compression=compression)
        self._writer.start(profile="", library=LIBRARY)
        self._channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}  # one schema record per schema, shared by its topics
        for topic, schema in schemas.TOPICS.items():
            name = schema["title"]
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(
                    name, "jsonschema", schemas.schema_bytes(schema)
                )
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_ids[name])
        # The one wall-clock fact of a recording, and none in a reproducible one.
        self.start_ns = REPRODUCIBLE_START_NS if p.reproducible else time.time_ns()
        meta = {
            "start_time_ns": str(self.start_ns),
            "clock": "fixed" if p.reproducible else "wall",
            "log_time": "start_time_ns + camera ns since the first message (/ball: t_ns)",
            # How frames were stored: a reader says so when a replay cannot see what the loop
            # saw (lossy images, or images of only every k-th frame).
            "image_format": p.image_format,
            "image_every": str(p.image_every),
            **{k: str(v) for k, v in (info or {}).items()},
            # The channel table lives in the first chunk; this copy lets a reader place the
            # later chunks' messages when that chunk is damaged.
            "channels": ",".join(sorted(self._channels, key=self._channels.__getitem__)),
        }
        self._writer.add_metadata("recording", meta)
        # The magic and header reach the file now, not with the first chunk: a recording
        # killed before its first chunk is then an empty MCAP file, not an empty file.
        self._file.flush()
        self.buffer = DataBuffer(p.buffer_frames, p.buffer_events, p.history_frames)
        self.written: Counter[str] = Counter()
        self.chunks = 0
        self.flushed_frames = 0  # frames in finished chunks: what a crash can no longer lose
        self.images_skipped = 0  # frames stored without their image to keep up
        self._rows: list[dict] = []
        self._chunk_bytes = 0
        self._chunk_started = time.monotonic()
        self._frames_seen = 0
        self._shots: set[int] = set()  # shot tags written (>= 0), for the size per shot
        self._offset_ns: int | None = None  # log time - camera time; set by the first message
        self._last_log = self.start_ns  # the latest log time written
        self._static: list = []  # builders of the scene's one-off messages, until time starts
        self._playfield = None  # the writer thread's: set by describe(), in order with frames
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="rig-recorder", daemon=True)
        self._thread.start()
        if playfield is not None or camera is not None:
            self.describe(playfield, camera)

    # -- producer side (the real-time loop) ------------------------------------------------

    def record_frame(self, record: FrameEntry | Frame) -> bool:
        """Queue one frame's facts; False when the buffer was full (dropped and counted)."""
        if isinstance(record, Frame):
            record = FrameEntry(record)
        if self._error is not None or self._closed:
            self.buffer.dropped["frame"] += 1
            return False
        return self.buffer.put("frame", record, "frame", self.params.block_when_full)

    def record_event(self, topic: str, t_ns: int | None, payload: dict) -> bool:
        """Queue a JSON message on ``topic`` (one of rig.schemas.TOPICS) at camera time t_ns
        (None: at the latest log time written, the recording's start before any)."""
        if topic not in self._channels:
            raise ValueError(f"unknown topic {topic!r}; known: {', '.join(self._channels)}")
        if self._error is not None or self._closed:
            self.buffer.dropped[topic] += 1
            return False
        t = None if t_ns is None else int(t_ns)
        return self.buffer.put("event", (topic, t, payload), topic, self.params.block_when_full)

    def record_decision(self, t_ns: int, counter: int, decision) -> bool:
        """Log a pipeline.control.base.Decision taken at frame ``counter``."""
        return self.record_event(
            "/control/decision",
            t_ns,
            {
                "counter": int(counter),
                "fire": bool(decision.fire),
                "output": str(decision.output),
                "delay_s": float(decision.delay_s),
                "hold_s": float(decision.hold_s),
                "latency_us": float(decision.latency_us),
                "reason": str(decision.reason),
            },
        )

    def record_command(
        self,
        t_ns: int,
        kind: str,
        output: str | None = None,
        frame: int | None = None,
        delay_s: float | None = None,
        hold_s: float | None = None,
        seq: int | None = None,
    ) -> bool:
        """Log a command sent to the actuator (kind: fire, press, release, cancel, ...)."""
        return self.record_event(
            "/actuator/command",
            t_ns,
            {
                "kind": kind,
                "output": output,
                "frame": frame,
                "delay_s": delay_s,
                "hold_s": hold_s,
                "seq": seq,
            },
        )

    def record_ack(
        self,
        t_ns: int,
        ok: bool,
        seq: int | None = None,
        mcu_time: float | None = None,
        frame: int | None = None,
        error: str = "",
    ) -> bool:
        """Log the actuator's answer to a command."""
        return self.record_event(
            "/actuator/ack",
            t_ns,
            {"seq": seq, "ok": bool(ok), "mcu_time": mcu_time, "frame": frame, "error": error},
        )

    def describe(self, playfield=None, camera=None) -> None:
        """Give Foxglove the scene: ``playfield`` (a pipeline.playfield.Playfield) is drawn
        once (``/playfield/table``) and the ball and bats every frame from now on
        (``/playfield/scene``); ``camera`` (a PlayfieldMapping, or a CameraModel) gives
        ``/camera/calibration`` and, where its pose in the playfield is known, ``/tf``
        (playfield -> camera). They are logged at the recording's first log time (or now,
        when frames were already written)."""
        static: list[tuple[str, object]] = []
        if playfield is not None:
            static.append(("/playfield/table", lambda t, pf=playfield: foxglove.table_scene(pf, t)))
        if camera is not None:
            model = getattr(camera, "camera", camera)  # a mapping's camera model
            static.append(("/camera/calibration", lambda t: foxglove.camera_calibration(model, t)))
            pose = foxglove.camera_pose(camera)
            if pose is not None:
                static.append(("/tf", lambda t: foxglove.camera_transform(*pose, t)))
        if static or playfield is not None:
            self.buffer.put_control(("describe", playfield, static))

    def log(self, t_ns: int | None, message: str, level: str = "INFO", name: str = "rig") -> bool:
        """Log a line (``foxglove.Log``) at camera time ``t_ns`` (None: at the latest log
        time, the start before any message) (level DEBUG, INFO, WARNING, ERROR or FATAL)."""
        payload = foxglove.log_message(0, message, level, name)  # stamped when written
        return self.record_event("/log", t_ns, payload)

    def recent(self, n: int | None = None) -> list[dict]:
        """The last ``n`` (all kept when None) written ball rows, oldest first."""
        rows = list(self.buffer.history)
        return rows if n is None else rows[-n:]

    @property
    def dropped(self) -> dict[str, int]:
        """Items the full buffer refused, by topic ("frame" for whole frames), and the
        frames written without their pixels ("frame_pixels", :class:`RecordingTap`)."""
        return dict(self.buffer.dropped)

    # -- writer thread ---------------------------------------------------------------------

    def _add(self, topic: str, log_ns: int, payload: dict, sequence: int = 0) -> None:
        data = json.dumps(payload, separators=(",", ":")).encode()
        self._writer.add_message(self._channels[topic], log_ns, data, log_ns, sequence)
        self._last_log = max(self._last_log, log_ns)
        self._chunk_bytes += len(data)
        self.written[topic] += 1

    def _log_time(self, t_ns: int) -> int:
        """The log time of camera time ``t_ns``. The first message maps the camera clock
        onto the recording's start (once), and the scene's one-off messages go there."""
        if self._offset_ns is None:
            self._offset_ns = self.start_ns - int(t_ns)
            self._write_static()
        return int(t_ns) + self._offset_ns

    def _write_static(self) -> None:
        static, self._static = self._static, []
        for topic, build in static:
            self._add(topic, self._last_log, build(self._last_log))

    def _describe(self, playfield, static: list) -> None:
        if playfield is not None:
            self._playfield = playfield
        self._static.extend(static)
        if self._offset_ns is not None:
            self._write_static()  # time runs already: now

    def _wall_clock_free(self, topic: str, payload: dict) -> dict:
        drop = WALL_CLOCK_FIELDS.get(topic) if self.params.reproducible else None
        return {k: v for k, v in payload.items() if k not in drop} if drop else payload

    def _write_event(self, topic: str, t_ns: int | None, payload: dict) -> None:
        # No time: now on the recording's clock (which does not set the clock's start).
        t = self._last_log if t_ns is None else self._log_time(t_ns)
        payload = self._wall_clock_free(topic, payload)
        if topic == "/log":
            payload = {**payload, "timestamp": foxglove.stamp(t)}
        self._add(topic, t, payload)

    def _write_frame(self, rec: FrameEntry) -> None:
        f = rec.frame
        n = int(f.counter)
        t = self._log_time(int(f.t_ns) if rec.log_ns is None else int(rec.log_ns))
        if f.truth is not None:
            self._add("/sim/truth", t, _truth_dict(n, f.truth), n)
        if rec.flippers_up is not None or rec.flipper_angles is not None:
            up, ang = rec.flippers_up or {}, rec.flipper_angles or {}
            self._add(
                "/flippers",
                t,
                {
                    "counter": n,
                    "left_up": up.get("left"),
                    "right_up": up.get("right"),
                    "left_angle": ang.get("left"),
                    "right_angle": ang.get("right"),
                },
                n,
            )
        if rec.loop is not None:
            self._add(
                "/rig/loop", t, self._wall_clock_free("/rig/loop", {"counter": n, **rec.loop}), n
            )
        if self._playfield is not None:
            truth = f.truth
            self._add(
                "/playfield/scene",
                t,
                foxglove.frame_scene(
                    self._playfield, t, rec.xy,
                    None if truth is None else truth.ball_xy,
                    rec.flipper_angles or (None if truth is None else truth.flipper_angles),
                    rec.flippers_up or (None if truth is None else truth.flippers_up),
                ),
                n,
            )  # fmt: skip
        every = self.params.image_every
        if every and self._frames_seen % every == 0 and f.image.size:
            p = self.params
            backlog = self.buffer.frames_queued / p.buffer_frames
            # A lockstep run waits for the writer instead: it keeps every image.
            keep_up = not p.block_when_full and p.skip_images_backlog < 1
            if keep_up and backlog > p.skip_images_backlog:
                self.images_skipped += 1
            else:
                self._write_image(t, n, f.image, rec.uv)
        # /ball closes the frame: a reader has the frame's truth and image by then.
        row = _track_row(rec)
        self._add(
            "/ball",
            t,
            {
                "counter": n,
                "t_ns": int(f.t_ns),
                "shot": row["shot"],
                "detected": row["detected"],
                "u": row["u"],
                "v": row["v"],
                "x": row["x"],
                "y": row["y"],
                "state": None if rec.state is None else _floats(np.asarray(rec.state)[:6]),
            },
            n,
        )
        self._frames_seen += 1
        if row["shot"] >= 0:
            self._shots.add(row["shot"])
        self._rows.append(row)
        self.buffer.history.append(row)

    def _write_image(self, t: int, n: int, image: np.ndarray, uv) -> None:
        p = self.params
        if p.image_format == "jpeg":
            ok, enc = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, p.jpeg_quality])
        else:
            ok, enc = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise RecorderError(f"OpenCV could not encode frame {n} as {p.image_format}")
        if uv is not None:
            circle = {
                "timestamp": _time(t),
                "position": {"x": float(uv[0]), "y": float(uv[1])},
                "diameter": 30.0,
                "thickness": 2.0,
                "fill_color": {"r": 0, "g": 0, "b": 0, "a": 0},
                "outline_color": {"r": 1, "g": 0.2, "b": 0.2, "a": 1},
            }
            self._add("/camera/annotations", t, {"circles": [circle], "points": [], "texts": []}, n)
        payload = {
            "timestamp": _time(t),
            "frame_id": "camera",
            "data": base64.b64encode(enc.tobytes()).decode("ascii"),
            "format": p.image_format,
        }
        self._add("/camera/image", t, payload, n)

    def _end_chunk(self) -> None:
        rows, self._rows = self._rows, []
        if rows or self._chunk_bytes:
            self._writer.flush()  # ends the chunk and hands it to the OS: a kill keeps it
            if self.params.fsync:
                os.fsync(self._file.fileno())
            self.chunks += 1
        if rows:
            part = self.path / TRACKS_DIR / f"part-{self.chunks:06d}.parquet"
            table = pa.Table.from_pylist(rows, schema=schemas.TRACKS)
            atomic_write(part, lambda tmp: pq.write_table(table, tmp))
            self.flushed_frames += len(rows)
        self._chunk_bytes = 0
        self._chunk_started = time.monotonic()

    def _chunk_due(self) -> bool:
        p = self.params
        # A reproducible recording's chunks must not end by the wall clock.
        aged = not p.reproducible and time.monotonic() - self._chunk_started >= p.chunk_seconds
        return (
            len(self._rows) >= p.chunk_frames
            or self._chunk_bytes >= p.chunk_bytes
            or bool(aged and self._chunk_bytes)
        )

    def _run(self) -> None:
        try:
            while True:
                got = self.buffer.get(timeout=min(0.05, self.params.chunk_seconds))
                if got is not None:
                    kind, item = got
                    if kind == "control":
                        if item == "stop":
                            break
                        self._describe(*item[1:])
                    elif kind == "frame":
                        self._write_frame(item)
                    else:
                        self._write_event(*item)
                if self._chunk_due():
                    self._end_chunk()
            self._end_chunk()
        except BaseException as e:  # noqa: BLE001 - reported by close(); the loop goes on
            self._error = e
            self.buffer.abort()  # a producer waiting for room must not wait forever

    # -- shutdown --------------------------------------------------------------------------

    def close(self) -> dict:
        """Drain the buffer, finish the MCAP file, write summary.json; returns the summary.
        Safe to call twice. Raises RecorderError if the writer failed."""
        if self._closed:
            return self._summary()
        self._closed = True
        self.buffer.put_control("stop")
        self._thread.join()
        try:
            if self._error is None:
                stats = {
                    "written": dict(self.written),
                    "dropped": self.dropped,
                    "images_skipped": self.images_skipped,
                }
                stats["chunks"] = self.chunks + 1
                self._write_static()  # a recording that never started its clock still has them
                data = json.dumps(stats).encode()
                t = self._last_log
                self._writer.add_message(self._channels["/rig/stats"], t, data, t)
                self._writer.finish()
                self.chunks += 1
        except OSError as e:
            self._error = e
        finally:
            self._file.close()
        summary = self._summary()
        write_json(self.path / SUMMARY_NAME, summary)
        if self._error is not None:
            raise RecorderError(f"recording {self.path} failed: {self._error}") from self._error
        return summary

    def _summary(self) -> dict:
        return {
            "written": dict(self.written),
            "frames": self.flushed_frames,
            "shots": len(self._shots),
            "bytes": self._bytes(),
            "dropped": self.dropped,
            "images_skipped": self.images_skipped,
            "chunks": self.chunks,
            "error": None if self._error is None else repr(self._error),
            # How log times map to the camera's: log = camera (or the session's running
            # clock) + offset; the start is the wall clock's unless clock is "fixed".
            "clock": "fixed" if self.params.reproducible else "wall",
            "start_time_ns": self.start_ns,
            "log_offset_ns": self._offset_ns,
        }

    def _bytes(self) -> int:
        """What the recording takes on disk: the MCAP file and the track parts."""
        files = [self.path / MCAP_NAME, *(self.path / TRACKS_DIR).glob("part-*.parquet")]
        return sum(f.stat().st_size for f in files if f.is_file())

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_LOOP_FIELDS = ("dropped", "capture_us", "track_us", "estimate_us", "decide_us", "send_us")


def _finite(v: float) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


class _Seen:
    """A camera or perception whose frames the tap sees on their way into the loop."""

    def __init__(self, inner, tap: RecordingTap, method: str):
        self._inner, self._tap, self._method = inner, tap, method

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


class _SeenCamera(_Seen):
    def grab(self):
        frame = self._inner.grab()
        if frame is not None:
            self._tap.saw(frame)
        return frame

    def close(self) -> None:
        self._inner.close()


class _SeenPerception(_Seen):
    def measure(self, frame):
        self._tap.saw(frame)
        return self._inner.measure(frame)

    def reset(self) -> None:
        reset = getattr(self._inner, "reset", None)
        if reset is not None:
            reset()


class _SeenActuator(_Seen):
    def fire(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        try:
            self._inner.fire(output, frame, delay_s, hold_s)
        except Exception:
            self._tap.answered(frame, getattr(self._inner, "last_ack", None))
            raise
        self._tap.answered(frame, getattr(self._inner, "last_ack", None))


class RecordingTap:
    """Connects a :class:`Recorder` to :mod:`rig.loop`. The tap is the loop's ``sink``; it
    sees each frame through :meth:`camera` (wrap the loop's camera) or :meth:`perception`
    (wrap its perception, where the camera is built inside, as in ``run_sim_shot``) and
    keeps it until the loop's record of it arrives. Every processed frame is then recorded
    with its image, ball, flippers, the loop's latency split, and any fire decision with
    its command and the actuator's answer.

    ``shot`` (settable) tags the rows of the shot in progress. Hand the loop
    :meth:`actuator` (the wrapped actuator) to record the firmware's acknowledgement of each
    fire (a rig.protocol.Ack: sequence number, MCU time, frame counter) with it.

    The loop's log lines go to ``/log`` (``foxglove.Log``, name ``rig.loop``): each shot's
    first frame, dropped frames, every fire decision and what became of it; :meth:`log`
    adds the session's own lines at the latest frame's time.
    """

    def __init__(self, recorder: Recorder, keep: int = 64, name: str = "rig"):
        self.recorder = recorder
        self.name = name  # the name of the session's own log lines (:meth:`log`)
        self._acks: dict[int, object] = {}  # fire frame -> the firmware's answer
        self.shot = -1
        # Frames seen and not yet recorded, in the order seen. A FIFO, not a map keyed by
        # counter: the simulator restarts the counter every shot, so a counter names a frame
        # only among the frames in flight, never across the session.
        self._pending: deque[Frame] = deque()
        self._keep = keep  # frames in flight it holds (each holds an image)
        self._lock = threading.Lock()
        self._offset_ns = 0  # added to camera time so the log time never runs back
        self._last: tuple[int, int] | None = None  # (counter, log time) of the last record
        self._logged_shot: int | None = None

    def camera(self, camera):
        """``camera`` with each grabbed frame shown to the tap."""
        return _SeenCamera(camera, self, "grab")

    def perception(self, perception):
        """``perception`` with each measured frame shown to the tap."""
        return _SeenPerception(perception, self, "measure")

    def actuator(self, actuator):
        """``actuator`` with the answer to each fire kept for the record."""
        return _SeenActuator(actuator, self, "fire")

    def answered(self, frame: int, ack) -> None:
        """The actuator's acknowledgement of the fire for ``frame`` (only a FIRE's counts:
        a heartbeat from another thread may have answered last)."""
        if ack is not None and getattr(ack, "cmd", None) == _FIRE_CMD:
            with self._lock:
                self._acks[int(frame)] = ack

    def log(self, message: str, level: str = "INFO", name: str | None = None) -> bool:
        """Log a line (``foxglove.Log``, named ``name`` or the tap's) at the latest recorded
        frame's time."""
        t = None if self._last is None else self._last[1]
        return self.recorder.log(t, message, level, name or self.name)

    def saw(self, frame: Frame) -> None:
        """Keep ``frame`` until the loop's record of it arrives. More than ``keep`` frames in
        flight (a loop far behind its camera): the oldest is let go; if the loop takes it
        after all, its record is written without pixels and counted (:meth:`_take`)."""
        with self._lock:
            self._pending.append(frame)
            while len(self._pending) > self._keep:
                self._pending.popleft()

    def _take(self, rec) -> Frame | None:
        """The pending frame of the loop's record ``rec``, and forget every frame seen before
        it: the loop takes frames in the order the tap saw them (a camera's grabs, a
        perception's measures), so those are frames it skipped (a full queue dropped them; the
        loop counts them as the record's counter gap). None when the tap no longer holds it."""
        with self._lock:
            for i, frame in enumerate(self._pending):
                if frame.counter == rec.counter and frame.t_ns == rec.t_ns:
                    for _ in range(i + 1):
                        self._pending.popleft()
                    return frame
        return None

    def __call__(self, rec) -> None:
        """The loop's sink: record ``rec`` (a rig.loop.FrameRecord) with its frame."""
        frame = self._take(rec)
        if frame is None:
            # Its ball, decision, command and ack are the loop's and still recorded; the
            # image and truth are gone: counted, so that the summary says what is missing.
            self.recorder.buffer.count_dropped("frame_pixels")
            frame = Frame(np.zeros((0, 0, 3), np.uint8), int(rec.t_ns), int(rec.counter))
        if self._last is not None and rec.counter <= self._last[0]:
            # A new stream (the simulator's next shot starts a new game at t = 0).
            self._offset_ns = self._last[1] + 1_000_000 - rec.t_ns
        t_log = rec.t_ns + self._offset_ns
        self._last = (rec.counter, t_log)
        truth = frame.truth
        uv = (rec.u, rec.v) if np.isfinite(rec.u) and np.isfinite(rec.v) else None
        xy = (rec.x, rec.y) if rec.found and np.isfinite(rec.x) else None
        loop = {k: getattr(rec, k) for k in _LOOP_FIELDS}
        loop.update(total_us=rec.total_us, stale=rec.stale)
        r = self.recorder
        r.record_frame(
            FrameEntry(
                frame,
                uv=uv,
                xy=xy,
                state=None if rec.state is None else np.asarray(rec.state),
                flippers_up=None if truth is None else dict(truth.flippers_up),
                flipper_angles=None if truth is None else dict(truth.flipper_angles),
                shot=self.shot,
                loop=loop,
                log_ns=t_log,
            )
        )
        self._log_loop(rec, t_log)
        if rec.fire or rec.reason:
            r.record_event(
                "/control/decision",
                t_log,
                {
                    "counter": rec.counter,
                    "fire": bool(rec.fire),
                    "output": rec.output,
                    "delay_s": _finite(rec.delay_s) or 0.0,
                    "hold_s": _finite(rec.hold_s) or 0.0,
                    "latency_us": float(rec.decide_us),
                    "reason": rec.reason,
                },
            )
        if rec.fired or rec.stale.startswith("refused: ") and "outside" not in rec.stale:
            # The command reached the actuator: it either took it or refused it.
            with self._lock:
                ack = self._acks.pop(rec.fire_frame, None)
            r.record_command(
                t_log,
                "fire",
                rec.output,
                rec.fire_frame,
                _finite(rec.delay_s),
                _finite(rec.hold_s),
                seq=None if ack is None else int(ack.seq),
            )
            if ack is not None:
                r.record_ack(
                    t_log,
                    bool(ack.ok),
                    seq=int(ack.seq),
                    mcu_time=float(ack.mcu_time_s),
                    frame=int(ack.frame),
                    error="" if ack.ok else ack.error_text(),
                )
            else:
                r.record_ack(t_log, bool(rec.fired), frame=rec.fire_frame, error=rec.stale)

    def _log_loop(self, rec, t_log: int) -> None:
        """The loop's log lines of the frame record ``rec``."""
        r = self.recorder
        if self.shot != self._logged_shot:
            self._logged_shot = self.shot
            if self.shot >= 0:  # -1: no shot (a dry run over a stream)
                r.log(t_log, f"shot {self.shot}: frame {rec.counter}", name="rig.loop")
        if rec.dropped:
            r.log(t_log, f"{rec.dropped} frame(s) dropped before frame {rec.counter}",
                  "WARNING", "rig.loop")  # fmt: skip
        if not rec.fire:
            return
        what = (
            f"frame {rec.counter}: fire {rec.output} at frame {rec.fire_frame} "
            f"+{(_finite(rec.delay_s) or 0.0) * 1e3:.3f} ms, hold "
            f"{(_finite(rec.hold_s) or 0.0) * 1e3:.0f} ms"
        )
        if rec.reason:
            what += f" ({rec.reason})"
        if rec.fired:
            r.log(t_log, what, name="rig.loop")
        elif rec.stale:
            r.log(t_log, f"{what}: not sent, {rec.stale}", "WARNING", "rig.loop")
        else:
            r.log(t_log, f"{what}: not sent (dry run)", name="rig.loop")


class Interrupt:
    """What :func:`shutdown_guard` yields: whether a stop signal came. Call :meth:`check`
    between steps: a KeyboardInterrupt raised inside a C callback (the physics engine's
    collision handlers) is swallowed there, the flag is not."""

    def __init__(self) -> None:
        self.signal: int | None = None

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def check(self) -> None:
        """Raise KeyboardInterrupt if a stop signal came."""
        if self.signal is not None:
            raise make_stop(self.signal)


@contextmanager
def shutdown_guard(actuator=None, recorder: Recorder | None = None):
    """Run a session so that Ctrl-C (SIGINT) or SIGTERM first releases every actuator output,
    then flushes the recording. KeyboardInterrupt still propagates (exit status 130).

    Yields an :class:`Interrupt`. SIGTERM is turned into KeyboardInterrupt while the block
    runs (SIGINT too, unless the process was started with it ignored); a second Ctrl-C
    during the cleanup is ignored, so that it cannot cut the release or the flush short. A
    stop notes on its KeyboardInterrupt what was released and saved (rig.stop.note_saved),
    for the one line the command line ends with.
    """
    main = threading.current_thread() is threading.main_thread()
    state = Interrupt()
    stopped: list[BaseException] = []

    def _interrupt(signum, frame):
        state.signal = signum
        if in_c_callback(frame):
            return  # raising there would be swallowed (and printed): Interrupt.check raises
        raise_stop(signum)

    previous: dict[int, object] = {}
    if main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) != signal.SIG_IGN:
                previous[sig] = signal.signal(sig, _interrupt)
    try:
        yield state
    except KeyboardInterrupt as stop:
        stopped.append(stop)
        raise
    finally:
        old_int = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            if actuator is not None:
                try:
                    actuator.release()
                finally:
                    actuator.close()
                for stop in stopped:
                    note_saved(stop, "every actuator output released")
        finally:
            try:
                if recorder is not None:
                    summary = recorder.close()
                    for stop in stopped:
                        note_saved(stop, f"recorded {summary['frames']} frames into "
                                         f"{recorder.path} (closed)")  # fmt: skip
            finally:
                if main:
                    signal.signal(signal.SIGINT, old_int)
                    for sig, handler in previous.items():
                        signal.signal(sig, handler)


# -- reading -------------------------------------------------------------------------------


def _truth_of(d: dict) -> FrameTruth:
    def pair(v):
        return None if v is None else tuple(v)

    return FrameTruth(
        ball_visible=d["ball_visible"],
        ball_xy=pair(d["ball_xy"]),
        ball_uv=pair(d["ball_uv"]),
        ball_velocity=pair(d["ball_velocity"]),
        flippers_up=d["flippers_up"],
        flipper_angles=d["flipper_angles"],
    )


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording, its JSON payload decoded (images stay base64)."""

    topic: str
    t_ns: int
    sequence: int
    data: dict


@dataclass(frozen=True)
class LostStretch:
    """One stretch of a recording that could not be read.

    No frame was read between ``start_ns`` (the log time of the last frame read before the
    stretch; None: none before it and the start is unknown) and ``end_ns`` (the first frame
    read after it, or the recording's last frame where the stretch runs to the end; None:
    unknown).
    """

    offset: int  # first unreadable byte
    length: int  # bytes skipped
    reason: str
    frames: int | None  # frames lost in it; None where the recording's accounts cannot say
    start_ns: int | None
    end_ns: int | None
    to_end: bool  # nothing after it could be read

    @property
    def lost_s(self) -> float | None:
        """The time span lost, in seconds (None where an end is unknown)."""
        if self.start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class RecordingReport:
    """What a read of a recording recovered and what it lost (:meth:`Recording.damage`).

    ``frames_expected`` is what the recording's own accounts say it held: the MCAP summary's
    message count, ``summary.json``, the Parquet track parts (one per finished chunk); the
    largest of those, None where none survives. ``frames_lost`` counts the frames those
    accounts prove missing; a recording that was not closed also lost the chunk in progress
    when its writer stopped, which no account records.
    """

    path: Path
    frames_read: int
    frames_expected: int | None
    frames_lost: int | None
    closed: bool  # the MCAP footer is there: the writer finished the file
    summary_written: bool  # summary.json is there: Recorder.close() ran
    stretches: tuple[LostStretch, ...]
    start_ns: int | None  # the recording's first log time: the origin of the message's times
    size: int  # bytes in the .mcap file
    channels_assumed: bool = False  # the channel table was lost; topics from the layout
    images_read: int = 0  # /camera/image messages read (frames with their pixels)
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Closed and read in full: nothing lost."""
        return self.closed and not self.stretches and not self.frames_lost

    @property
    def lost_s(self) -> float | None:
        """Seconds of recording lost in all stretches (None where any end is unknown)."""
        spans = [s.lost_s for s in self.stretches]
        return None if any(s is None for s in spans) else float(sum(spans))

    @property
    def bytes_lost(self) -> int:
        """Bytes that could not be read."""
        return sum(s.length for s in self.stretches)

    def as_dict(self) -> dict:
        """The report as plain JSON-able values (for ``--json`` outputs and logs); times
        in seconds from the recording's start."""

        def rel(ns: int | None) -> float | None:
            return None if ns is None else (ns - (self.start_ns or 0)) / 1e9

        return {
            "path": str(self.path),
            "ok": self.ok,
            "frames_read": self.frames_read,
            "frames_expected": self.frames_expected,
            "frames_lost": self.frames_lost,
            "lost_s": self.lost_s,
            "bytes_lost": self.bytes_lost,
            "closed": self.closed,
            "summary_written": self.summary_written,
            "channels_assumed": self.channels_assumed,
            "stretches": [
                {
                    "offset": s.offset,
                    "length": s.length,
                    "reason": s.reason,
                    "frames": s.frames,
                    "start_s": rel(s.start_ns),
                    "end_s": rel(s.end_ns),
                    "lost_s": s.lost_s,
                    "to_end": s.to_end,
                }
                for s in self.stretches
            ],
            "notes": list(self.notes),
            "message": self.message,
        }

    def _t(self, ns: int | None) -> str:
        origin = self.start_ns or 0
        return "?" if ns is None else f"{(ns - origin) / 1e9:.3f}"

    @property
    def message(self) -> str:
        """One line: what was read, what was lost (frames, when, bytes), whether closed."""
        if self.frames_expected is not None and self.frames_expected != self.frames_read:
            text = f"{self.frames_read} of {self.frames_expected} frames read"
        else:
            text = f"{self.frames_read} frames read"
        if self.ok:
            return f"{self.path}: complete, {text}, file closed"
        if self.frames_lost:
            text += f", {self.frames_lost} lost"
        if self.stretches:
            where = []
            for s in self.stretches[:3]:
                if s.start_ns is None and s.end_ns is not None:
                    at = f"before t {self._t(s.end_ns)} s"
                elif s.to_end and s.end_ns is None:
                    at = f"after t {self._t(s.start_ns)} s"
                else:
                    at = f"t {self._t(s.start_ns)}-{self._t(s.end_ns)} s"
                where.append(at if not s.frames else f"{s.frames} frames at {at}")
            more = len(self.stretches) - 3
            lost_s = self.lost_s
            span = "" if lost_s is None else f"{lost_s:.3f} s; "
            first = self.stretches[0].offset
            text += (
                f" in {len(self.stretches)} unreadable stretch"
                f"{'es' if len(self.stretches) > 1 else ''}: {', '.join(where)}"
                f"{f' and {more} more' if more > 0 else ''}"
                f" ({span}{self.bytes_lost} bytes from byte {first})"
            )
        if self.closed:
            close = "file closed"
        elif self.summary_written:
            close = f"file cut off at {self.size} bytes (summary.json says it was closed)"
        else:
            close = (
                "not closed (the writer was killed or crashed: "
                "the chunk it was writing is not in the file)"
            )
        if self.channels_assumed:
            close += "; channel table lost, topics taken from the recorder's layout"
        notes = "".join(f"; {n}" for n in self.notes)
        return f"{self.path}: {text}; {close}{notes}"


class _Tally:
    """What one full pass over a recording met: its frames (from /ball) and gaps in order."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, int, int, int]] = []  # (log ns, shot, counter, camera ns)
        self.gaps: list[tuple[Gap, int]] = []  # (gap, frames read before it)
        self.stats: Statistics | None = None
        self.ball_channel: int | None = None
        self.channels_assumed = False
        self.images = 0  # /camera/image messages


@dataclass
class Recording:
    """A recording folder (or a bare .mcap file) read back, tolerant of a killed writer and
    of damage: after an unreadable stretch it goes on at the next intact chunk
    (rig/mcap_recover.py); :meth:`damage` says what was lost."""

    path: Path
    mcap_path: Path
    info: dict[str, str] = field(default_factory=dict)
    truncated: bool = False  # set once a read met damage or an unfinished end
    _tally: _Tally | None = field(default=None, repr=False)

    @property
    def summary(self) -> dict | None:
        """summary.json, or None when the recording was not closed (a crash)."""
        p = self.path / SUMMARY_NAME
        return json.loads(p.read_text()) if p.exists() else None

    def messages(self, topics: set[str] | None = None) -> Iterator[RecordedMessage]:
        """Every readable message in file order, optionally only ``topics``."""
        channels: dict[int, str] = {}
        header_ours: bool | None = None  # None: the header was not read
        tally = _Tally()
        reader = RecoveringReader(self.mcap_path)
        for rec in reader.records():
            if isinstance(rec, Gap):
                # What came before is whole; the next intact chunk is read after it.
                self.truncated = True
                tally.gaps.append((rec, len(tally.frames)))
            elif isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                if topic is None and header_ours is not False:
                    topic = self._assumed_topic(rec.channel_id)
                    if topic is not None:
                        tally.channels_assumed = True
                if topic is None:
                    continue
                if topic == "/camera/image":
                    tally.images += 1  # counted undecoded: an image's JSON is large
                if topic == "/ball":
                    d = json.loads(rec.data)
                    tally.frames.append(
                        (rec.log_time, d.get("shot", -1), rec.sequence, d.get("t_ns", 0))
                    )
                    tally.ball_channel = rec.channel_id
                    if topics is None or topic in topics:
                        yield RecordedMessage(topic, rec.log_time, rec.sequence, d)
                elif topics is None or topic in topics:
                    yield RecordedMessage(topic, rec.log_time, rec.sequence, json.loads(rec.data))
            elif isinstance(rec, McapChannel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Metadata) and rec.name == "recording":
                self.info = dict(rec.metadata)
            elif isinstance(rec, Header):
                header_ours = rec.library == LIBRARY
            elif isinstance(rec, Statistics):
                tally.stats = rec
        if not reader.closed:
            self.truncated = True  # a killed writer ends between chunks: no gap, no footer
        self._tally = tally

    def _assumed_topic(self, channel_id: int) -> str | None:
        """The topic of a channel whose record was lost with a damaged first chunk: from the
        recording's metadata, else from this recorder's layout (channel k is the k-th topic
        of rig.schemas.TOPICS, registered in that order)."""
        listed = self.info.get("channels")
        topics = listed.split(",") if listed else list(schemas.TOPICS)
        return topics[channel_id - 1] if 0 < channel_id <= len(topics) else None

    def frames(self) -> Iterator[Frame]:
        """The recorded camera frames (BGR) with the simulator's truth where it was recorded.

        A frame is handed out when its image was stored, or, without an image, when it has
        truth (a truth-only simulated camera): then its image is empty, (0, 0, 3).
        """
        truth: FrameTruth | None = None
        image: np.ndarray | None = None
        for m in self.messages({"/camera/image", "/sim/truth", "/ball"}):
            if m.topic == "/sim/truth":
                truth = _truth_of(m.data)
            elif m.topic == "/camera/image":
                raw = np.frombuffer(base64.b64decode(m.data["data"]), np.uint8)
                image = cv2.imdecode(raw, cv2.IMREAD_COLOR)
                if image is None:
                    raise RecorderError(f"{self.mcap_path}: frame {m.sequence} does not decode")
            else:  # /ball closes a frame
                if image is not None or truth is not None:
                    pixels = image if image is not None else np.zeros((0, 0, 3), np.uint8)
                    yield Frame(pixels, int(m.data["t_ns"]), m.sequence, truth)
                truth = image = None

    def image_format(self) -> str | None:
        """How the frames' images are stored ("png", "jpeg"; None: no image): from the
        recording's metadata, else (an older recording) from its first image."""
        for m in self.messages({"/camera/image"}):
            return self.info.get("image_format") or m.data.get("format")
        return None

    def tracks(self) -> pa.Table:
        """The Parquet track rows of every finished chunk, in frame order."""
        parts = sorted((self.path / TRACKS_DIR).glob("part-*.parquet"))
        if not parts:
            return schemas.TRACKS.empty_table()
        table = pa.concat_tables([pq.read_table(p, schema=schemas.TRACKS) for p in parts])
        return table.sort_by("counter")

    def damage(self) -> RecordingReport:
        """What was read and what was lost: frames, time spans, bytes, whether the file was
        closed. Uses the last full pass of :meth:`messages` (or :meth:`frames`) if there
        was one, else reads the file once."""
        if self._tally is None:
            for _ in self.messages({"/ball"}):
                pass
        assert self._tally is not None
        return _report(self, self._tally)

    def _track_parts(self) -> tuple[list[tuple[int, int, int]], int]:
        """(shot, counter, camera ns) of every row of the track parts in chunk order, and
        how many parts could not be read."""
        rows: list[tuple[int, int, int]] = []
        bad = 0
        if self.mcap_path != self.path / MCAP_NAME:
            return rows, bad  # a bare .mcap file: the folder beside it is not its own
        for part in sorted((self.path / TRACKS_DIR).glob("part-*.parquet")):
            try:
                t = pq.read_table(part, columns=["shot", "counter", "t_ns"]).to_pydict()
            except Exception:  # noqa: BLE001 - a damaged part: counted, the rest still count
                bad += 1
                continue
            rows.extend(zip(t["shot"], t["counter"], t["t_ns"], strict=True))
        return rows, bad


def _same_stream(frame: tuple[int, int, int, int], rows: list[tuple[int, int, int]]) -> bool:
    """Whether the track ``rows`` (in chunk order) follow ``frame`` on one camera clock:
    their stamps never go back (a simulated session restarts its clock with every shot)."""
    stamps = [frame[3], *(r[2] for r in rows)]
    return all(a <= b for a, b in zip(stamps, stamps[1:], strict=False))


def _report(rec: Recording, tally: _Tally) -> RecordingReport:
    """Account for a full pass: match the frames read against the recording's own records
    of what it held (the track parts, summary.json, the MCAP statistics)."""
    frames = tally.frames
    notes: list[str] = []
    try:
        summary = rec.summary
    except (OSError, ValueError):
        summary = None
        notes.append("summary.json unreadable")
    own_folder = rec.mcap_path == rec.path / MCAP_NAME
    summary_written = own_folder and (rec.path / SUMMARY_NAME).exists()
    rows, bad_parts = rec._track_parts()
    if bad_parts:
        notes.append(f"{bad_parts} track part(s) unreadable")
    accounts = [len(rows)] if rows else []  # what the recording says it held
    if summary_written and isinstance(summary, dict) and isinstance(summary.get("frames"), int):
        accounts.append(summary["frames"])
    stats = tally.stats
    if stats is not None and tally.ball_channel in stats.channel_message_counts:
        accounts.append(stats.channel_message_counts[tally.ball_channel])
    expected = max([len(frames), *accounts]) if accounts else None

    # Which gap each missing frame fell into: walk the track rows (chunk order) against the
    # frames read (file order); a row not read is lost in the gap before the next frame read.
    gap_at: dict[int, int] = {}  # frames read before a gap -> its index (the first such gap)
    for i, (_, before) in enumerate(tally.gaps):
        gap_at.setdefault(before, i)
    lost_rows: list[list[tuple[int, int, int]]] = [[] for _ in tally.gaps]
    unplaced = 0
    if rows:
        in_rows = Counter(rows)
        j = 0
        for row in rows:
            while j < len(frames) and in_rows[frames[j][1:]] == 0:
                j += 1  # read, but in no part (a kill between the chunk and its part)
            if j < len(frames) and frames[j][1:] == row:
                in_rows[row] -= 1
                j += 1
            elif j in gap_at:
                lost_rows[gap_at[j]].append(row)
            else:
                unplaced += 1
    if unplaced:
        notes.append(f"{unplaced} frame(s) of the track parts missing from the MCAP file")

    stretches = []
    for i, (gap, before) in enumerate(tally.gaps):
        prev = frames[before - 1] if before > 0 else None
        nxt = frames[before] if before < len(frames) else None
        start = prev[0] if prev else (stats.message_start_time if stats else None)
        n: int | None = len(lost_rows[i]) if rows else None
        if nxt is not None:
            end = nxt[0]
            if n is None and prev and prev[1] == nxt[1] and nxt[2] > prev[2]:
                n = nxt[2] - prev[2] - 1  # no track parts: the frame counter's gap
        elif stats is not None:
            end = stats.message_end_time
        elif prev and lost_rows[i] and _same_stream(prev, lost_rows[i]):
            # The camera clock of the lost frames, carried over from the last frame read.
            end = prev[0] + max(r[2] for r in lost_rows[i]) - prev[3]
        else:
            end = None
        stretches.append(
            LostStretch(gap.offset, gap.length, gap.reason, n, start, end, nxt is None)
        )
    if expected is not None:
        lost: int | None = expected - len(frames)
        tail = stretches[-1] if stretches else None
        if tail is not None and tail.to_end and tail.frames is None:
            # No track parts to place them: what the accounts miss and no counter gap
            # explains was lost at the end.
            known = sum(s.frames or 0 for s in stretches[:-1])
            stretches[-1] = replace(tail, frames=max(lost - known, 0))
    else:
        per = [s.frames for s in stretches]
        lost = None if any(p is None for p in per) else sum(per)
    starts = [t for t in (stats.message_start_time if stats else None,) if t is not None]
    if frames:
        starts.append(frames[0][0])
    return RecordingReport(
        path=rec.path if own_folder else rec.mcap_path,
        frames_read=len(frames),
        frames_expected=expected,
        frames_lost=lost,
        closed=is_closed(rec.mcap_path),
        summary_written=summary_written,
        stretches=tuple(stretches),
        start_ns=min(starts) if starts else None,
        size=rec.mcap_path.stat().st_size,
        channels_assumed=tally.channels_assumed,
        images_read=tally.images,
        notes=tuple(notes),
    )


def size_text(summary: dict, shots: int) -> str:
    """A closed recording's size on disk, and per shot (``summary``: Recorder.close()'s)."""
    mb = summary.get("bytes", 0) / 1e6
    return f"{mb:.1f} MB" + (f", {mb / shots:.2f} MB a shot" if shots else "")


def read_recording(path: str | Path) -> Recording:
    """Open a recording folder written by :class:`Recorder`, or any .mcap file."""
    path = Path(path)
    if path.is_dir():
        mcap_path = path / MCAP_NAME
    elif path.suffix == ".mcap":
        mcap_path, path = path, path.parent
    else:
        raise FileNotFoundError(f"{path}: not a recording folder or .mcap file")
    if not mcap_path.exists():
        raise FileNotFoundError(f"{mcap_path}: no recording here (expected {MCAP_NAME})")
    rec = Recording(path, mcap_path)
    with open(mcap_path, "rb") as f:
        head = f.read(len(MAGIC))
    if not head:
        raise RecorderError(f"{mcap_path}: empty file (its writer stopped before writing)")
    if head != MAGIC:
        raise RecorderError(f"{mcap_path}: not an MCAP file")
    return rec


def check_recording(path: str | Path) -> RecordingReport:
    """Read the recording at ``path`` once and say what it holds and what was lost
    (:class:`RecordingReport`; ``.ok`` is False for anything damaged, cut or not closed,
    ``.message`` the one line to print)."""
    return read_recording(path).damage()


def bench(frames: int = 120, width: int = 2048, height: int = 1140, seed: int = 0) -> dict:
    """Cost of recording at the thesis' resolution: what ``record_frame`` costs the loop
    (p50/p99 us), and how many frames per second the writer thread stores with every image
    (JPEG q90) and with none. Wall-clock numbers: for ``make bench``, never for a test."""
    import tempfile

    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width]
    base = np.stack([(x // 8) % 256, (y // 6) % 256, ((x + y) // 10) % 256], -1)
    image = (base + rng.integers(0, 8, base.shape)).astype(np.uint8)  # texture + sensor noise
    out: dict = {"width": width, "height": height, "frames": frames}
    for label, every in (("images", 1), ("no_images", 0)):
        with tempfile.TemporaryDirectory() as tmp:
            params = RecorderParams(
                image_every=every, buffer_frames=frames + 1, skip_images_backlog=1.0
            )
            rec = Recorder(Path(tmp) / "rec", params)
            submit = []
            t0 = time.perf_counter()
            for k in range(frames):
                f = Frame(image, k * 8_474_576, k)
                s = time.perf_counter_ns()
                rec.record_frame(FrameEntry(f, uv=(100.0, 200.0), xy=(0.1, 0.2)))
                submit.append((time.perf_counter_ns() - s) / 1e3)
            rec.close()
            wall = time.perf_counter() - t0
            size = (Path(tmp) / "rec" / MCAP_NAME).stat().st_size
        p50, p99 = np.percentile(submit, [50, 99])
        out[label] = {
            "submit_us_p50": float(p50),
            "submit_us_p99": float(p99),
            "writer_fps": frames / wall,
            "bytes_per_frame": size / frames,
        }
    # A live camera: 118 fps for 2 s with the default buffer; what is kept.
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(Path(tmp) / "rec")
        n = 236
        start = time.perf_counter()
        for k in range(n):
            while time.perf_counter() < start + k / 118.0:
                time.sleep(0.0005)
            rec.record_frame(Frame(image, k * 8_474_576, k))
        summary = rec.close()
    out["live_118fps"] = {
        "frames": n,
        "dropped": summary["dropped"].get("frame", 0),
        "images_stored": summary["written"].get("/camera/image", 0),
        "images_skipped": summary["images_skipped"],
    }
    return out
