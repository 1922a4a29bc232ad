"""The data buffer and recorder: round trip, Foxglove schemas, SIGKILL and SIGINT in real
subprocesses, and a buffer that overflows without blocking."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline.camera.frame import Frame, FrameTruth
from pipeline.control.base import Decision
from rig.recorder import (
    MCAP_NAME,
    DataBuffer,
    FrameEntry,
    Recorder,
    RecorderError,
    RecorderParams,
    read_recording,
)

ROOT = Path(__file__).resolve().parent.parent
PERIOD_NS = 8_474_576  # 118 fps


def _image(rng, h=48, w=64):
    # Smooth content: JPEG of noise would decode too far from the original to compare.
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([x * 4, y * 5, (x + y) * 2], axis=-1) % 256
    return (base + rng.integers(0, 3, (h, w, 3))).astype(np.uint8)


def _record(i: int, rng) -> FrameEntry:
    truth = FrameTruth(
        ball_visible=True,
        ball_xy=(0.1 + i * 1e-3, 0.5),
        ball_uv=(20.0 + i, 30.0),
        ball_velocity=(0.2, -1.0),
        flippers_up={"left": i % 2 == 0, "right": False},
        flipper_angles={"left": 0.5, "right": -0.5},
    )
    return FrameEntry(
        Frame(_image(rng), i * PERIOD_NS, i, truth),
        uv=(20.0 + i, 30.0),
        xy=(0.1 + i * 1e-3, 0.5),
        state=np.array([0.1, 0.2, 0.0, 0.5, -1.0, -9.8]),
        flippers_up={"left": i % 2 == 0, "right": False},
        shot=i // 10,
    )


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    params = RecorderParams(chunk_frames=7, image_format="png")
    records = [_record(i, rng) for i in range(25)]
    with Recorder(tmp_path / "rec", params, info={"camera": "test"}) as rec:
        for r in records:
            assert rec.record_frame(r)
        rec.record_decision(3 * PERIOD_NS, 3, Decision(True, "left", 0.002, 0.3, 12.5, "aim A"))
        rec.record_command(3 * PERIOD_NS, "fire", "left", 3, 0.002, 0.3, seq=1)
        rec.record_ack(3 * PERIOD_NS + 1000, True, seq=1, mcu_time=123.5, frame=3)
    recording = read_recording(tmp_path / "rec")
    frames = list(recording.frames())
    assert [f.counter for f in frames] == list(range(25))
    assert [f.t_ns for f in frames] == [i * PERIOD_NS for i in range(25)]
    for f, r in zip(frames, records, strict=True):
        np.testing.assert_array_equal(f.image, r.frame.image)  # PNG is lossless
        assert f.truth == r.frame.truth
    by_topic: dict[str, list] = {}
    for m in recording.messages():
        by_topic.setdefault(m.topic, []).append(m)
    assert by_topic["/control/decision"][0].data["reason"] == "aim A"
    assert by_topic["/actuator/command"][0].data == {
        "kind": "fire",
        "output": "left",
        "frame": 3,
        "delay_s": 0.002,
        "hold_s": 0.3,
        "seq": 1,
    }
    assert by_topic["/actuator/ack"][0].data["mcu_time"] == 123.5
    assert len(by_topic["/flippers"]) == 25
    assert by_topic["/ball"][4].data["state"] == [0.1, 0.2, 0.0, 0.5, -1.0, -9.8]
    assert recording.info["camera"] == "test"
    assert not recording.truncated
    tracks = recording.tracks().to_pandas()
    assert list(tracks["counter"]) == list(range(25))
    assert list(tracks["shot"]) == [i // 10 for i in range(25)]
    assert tracks["u"].iloc[5] == 25.0 and bool(tracks["left_up"].iloc[4])
    assert recording.summary["frames"] == 25 and recording.summary["dropped"] == {}
    # 25 frames at 7 per chunk: 3 full chunks + the rest + the closing stats chunk.
    assert len(list((tmp_path / "rec" / "tracks").glob("part-*.parquet"))) == 4


def test_foxglove_schemas_and_image_every(tmp_path):
    rng = np.random.default_rng(1)
    # JPEG, asked for (PNG is the default): its magic bytes are checked below.
    with Recorder(tmp_path / "rec", RecorderParams(image_every=3, image_format="jpeg")) as rec:
        for i in range(9):
            rec.record_frame(_record(i, rng))
    with open(tmp_path / "rec" / MCAP_NAME, "rb") as f:
        reader = make_reader(f)  # a closed recording has its summary: the seeking reader works
        summary = reader.get_summary()
        names = {s.name: s for s in summary.schemas.values()}
        assert names["foxglove.CompressedImage"].encoding == "jsonschema"
        assert "foxglove.ImageAnnotations" in names
        topics = {c.topic: c for c in summary.channels.values()}
        image_channel = topics["/camera/image"]
        assert image_channel.message_encoding == "json"
        assert summary.schemas[image_channel.schema_id].name == "foxglove.CompressedImage"
        schema = json.loads(names["foxglove.CompressedImage"].data)
        assert schema["properties"]["data"]["contentEncoding"] == "base64"
        images = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/camera/image"])]
    assert len(images) == 3  # frames 0, 3, 6
    first = images[0]
    assert set(first) == {"timestamp", "frame_id", "data", "format"}
    # Frame 0 (camera time 0) is logged at the recorder's start on the wall clock.
    start = rec.start_ns
    assert abs(start - time.time_ns()) < 60e9
    assert first["format"] == "jpeg"
    assert first["timestamp"] == {"sec": start // 10**9, "nsec": start % 10**9}
    assert base64.b64decode(first["data"])[:2] == b"\xff\xd8"  # a JPEG
    # Every frame's facts are kept even where its image is not.
    assert read_recording(tmp_path / "rec").tracks().num_rows == 9


def test_reader_survives_any_cut(tmp_path):
    """A file cut at any byte yields whole frames 0..m-1 and never raises."""
    rng = np.random.default_rng(2)
    with Recorder(tmp_path / "rec", RecorderParams(chunk_frames=4)) as rec:
        for i in range(20):
            rec.record_frame(_record(i, rng))
    data = (tmp_path / "rec" / MCAP_NAME).read_bytes()
    counts = []
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    for cut in np.linspace(8, len(data) - 1, 60).astype(int):
        path = cut_dir / "cut.mcap"
        path.write_bytes(data[:cut])
        recording = read_recording(path)
        counters = [m.sequence for m in recording.messages({"/ball"})]
        assert counters == list(range(len(counters)))
        assert recording.truncated
        counts.append(len(counters))
    assert counts == sorted(counts) and counts[-1] == 20 and counts[0] == 0
    assert len(set(counts)) >= 5  # chunk by chunk


def test_data_buffer_overflow_counts_and_keeps_events():
    buf = DataBuffer(frames=4, events=2)
    accepted = [buf.put("frame", i, "frame") for i in range(10)]
    assert accepted == [True] * 4 + [False] * 6
    assert buf.dropped["frame"] == 6
    # A full frame queue does not push out commands and acks.
    assert buf.put("event", "ack", "/actuator/ack") and buf.put("event", "cmd", "/actuator/command")
    assert not buf.put("event", "x", "/actuator/ack")
    assert buf.dropped["/actuator/ack"] == 1
    assert [buf.get(0)[1] for _ in range(6)] == [0, 1, 2, 3, "ack", "cmd"]
    assert buf.get(0.01) is None
    assert buf.put("frame", 10, "frame")  # room again once drained


def test_recorder_overflow_is_reported_not_blocking(tmp_path):
    rng = np.random.default_rng(3)
    # Large noise PNGs take the writer tens of ms each; 60 puts take microseconds.
    image = rng.integers(0, 256, (700, 700, 3), dtype=np.uint8)
    params = RecorderParams(buffer_frames=3, image_format="png")
    rec = Recorder(tmp_path / "rec", params)
    results = [rec.record_frame(Frame(image.copy(), i, i)) for i in range(60)]
    summary = rec.close()
    dropped = results.count(False)
    assert dropped > 0
    assert summary["dropped"] == {"frame": dropped}
    assert summary["frames"] == 60 - dropped
    stats = [m.data for m in read_recording(tmp_path / "rec").messages({"/rig/stats"})]
    assert stats[0]["dropped"] == {"frame": dropped}
    # Frames the writer could not keep up with the images of kept their ball data.
    images = summary["written"].get("/camera/image", 0)
    assert summary["images_skipped"] > 0
    assert images + summary["images_skipped"] == summary["frames"]


def test_refuses_existing_recording_and_unknown_topic(tmp_path):
    Recorder(tmp_path / "rec").close()
    with pytest.raises(RecorderError, match="already holds a recording"):
        Recorder(tmp_path / "rec")
    with Recorder(tmp_path / "rec2") as rec, pytest.raises(ValueError, match="unknown topic"):
        rec.record_event("/nope", 0, {})
    with pytest.raises(FileNotFoundError, match="no recording"):
        read_recording(tmp_path)


# -- real subprocesses ------------------------------------------------------------------------

CHILD = """
import json, sys, time
import numpy as np
from pipeline.camera.frame import Frame
from rig.actuators.base import Actuator
from rig.recorder import Recorder, RecorderParams, shutdown_guard

out, mode = sys.argv[1], sys.argv[2]

class LoggingActuator(Actuator):
    # A real Actuator whose outputs are lines in a file, so the parent sees what was left on.
    def __init__(self, path):
        self.f = open(path, "a", buffering=1)
    def _log(self, *words):
        self.f.write(" ".join(str(w) for w in words) + "\\n")
    def fire(self, output, frame, delay_s, hold_s): self._log("fire", output)
    def press(self, output, hold_s=None): self._log("press", output)
    def release(self, output=None): self._log("release", output or "all")
    def cancel(self, output=None): self._log("cancel", output or "all")
    def close(self): self._log("close")

rng = np.random.default_rng(0)
image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
chunk = 10 if mode == "pause" else 5
rec = Recorder(out + "/rec", RecorderParams(chunk_frames=chunk, chunk_seconds=60))
act = LoggingActuator(out + "/actuator.log")

def frame(i):
    rec.record_frame(Frame(image.copy(), i * 8_474_576, i))

if mode == "pause":
    for i in range(35):
        frame(i)
    while len(rec.buffer) or rec.flushed_frames < 30:
        time.sleep(0.005)
    print("ready", rec.flushed_frames, flush=True)
    time.sleep(600)
elif mode == "stream":
    i, told = 0, 0
    while True:
        frame(i)
        i += 1
        if rec.flushed_frames != told:
            told = rec.flushed_frames
            print("flushed", told, flush=True)
        time.sleep(0.001)
else:  # signal: Ctrl-C / SIGTERM with a button held
    with shutdown_guard(act, rec):
        act.press("left")
        i = 0
        while True:
            frame(i)
            i += 1
            if i == 20:
                print("ready", flush=True)
            time.sleep(0.002)
"""


def _default_sigint():
    # A shell that starts pytest in the background ignores SIGINT, and children inherit
    # that; Python then installs no KeyboardInterrupt handler. Ctrl-C at a terminal is the
    # default disposition: give the child that.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(tmp_path, mode):
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent(CHILD))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, str(script), str(tmp_path), mode],
        preexec_fn=_default_sigint,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def _wait_line(proc, prefix, until=None, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            pytest.fail(f"child ended early: {proc.stderr.read()}")
        if line.startswith(prefix) and (until is None or until(line)):
            return line.split()
    proc.kill()
    pytest.fail(f"no {prefix!r} line within {timeout} s")


def test_sigkill_loses_only_the_chunk_in_progress(tmp_path):
    proc = _spawn(tmp_path, "pause")
    words = _wait_line(proc, "ready")
    assert int(words[1]) == 30
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    recording = read_recording(tmp_path / "rec")
    assert recording.summary is None  # never closed
    counters = [m.sequence for m in recording.messages({"/ball"})]
    # 35 frames recorded in chunks of 10: the 3 finished chunks survive, the 5 in progress not.
    assert counters == list(range(30))
    assert len(list(recording.frames())) == 30
    assert recording.truncated
    assert list(recording.tracks().column("counter").to_pylist()) == list(range(30))
    with open(tmp_path / "rec" / MCAP_NAME, "rb") as f, pytest.raises(Exception):  # noqa: B017
        make_reader(f).get_summary()  # the seeking reader needs the footer a kill never wrote


def test_sigkill_mid_write_leaves_a_readable_prefix(tmp_path):
    proc = _spawn(tmp_path, "stream")
    words = _wait_line(proc, "flushed", until=lambda line: int(line.split()[1]) >= 20)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    flushed = int(words[1])
    recording = read_recording(tmp_path / "rec")
    counters = [m.sequence for m in recording.messages({"/ball"})]
    assert counters == list(range(len(counters)))
    assert len(counters) >= flushed
    rows = recording.tracks().column("counter").to_pylist()
    assert rows == list(range(len(rows))) and len(rows) >= flushed
    # The parquet parts never run ahead of the MCAP chunks they mirror.
    assert len(rows) <= len(counters) + 5


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_releases_outputs_and_flushes(tmp_path, sig):
    proc = _spawn(tmp_path, "signal")
    _wait_line(proc, "ready")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    log = (tmp_path / "actuator.log").read_text().split("\n")
    assert log[:1] == ["press left"]
    assert log[-3:] == ["release all", "close", ""]
    recording = read_recording(tmp_path / "rec")
    summary = recording.summary
    assert summary is not None and summary["frames"] >= 20
    counters = [m.sequence for m in recording.messages({"/ball"})]
    assert counters == list(range(summary["frames"]))  # everything queued was flushed
    assert not recording.truncated
    with open(tmp_path / "rec" / MCAP_NAME, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 20


def test_writer_failure_is_reported_and_never_hangs_the_producer(tmp_path):
    params = RecorderParams(buffer_frames=2, block_when_full=True)
    rec = Recorder(tmp_path / "rec", params)
    bad = np.zeros((8, 8, 5), np.uint8)  # five channels: no JPEG encoder takes it
    results = [rec.record_frame(Frame(bad, i, i)) for i in range(20)]
    assert results[0] and not all(results)  # refused once the writer died, not blocked
    with pytest.raises(RecorderError, match="failed"):
        rec.close()
    assert read_recording(tmp_path / "rec").summary["error"]
