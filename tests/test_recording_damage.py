"""Damaged recordings: read as far as they go, later intact chunks recovered, and an exact
account of what was lost (rig.recorder.check_recording / Recording.damage)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from pipeline.camera.frame import Frame, FrameTruth
from rig.recorder import (
    MCAP_NAME,
    SUMMARY_NAME,
    FrameEntry,
    Recorder,
    RecorderError,
    RecorderParams,
    check_recording,
    read_recording,
)

ROOT = Path(__file__).resolve().parent.parent
PERIOD_NS = 8_474_576  # 118 fps
FRAMES = 150
CHUNK = 10  # frames per chunk: 15 chunks, so damage can fall between intact ones


def _entry(i: int, rng) -> FrameEntry:
    y, x = np.mgrid[0:24, 0:32]
    image = (np.stack([x * 4, y * 5, (x + y) * 2], -1) + rng.integers(0, 3, (24, 32, 3))) % 256
    truth = FrameTruth(
        ball_visible=True,
        ball_xy=(0.1, 0.5),
        ball_uv=(10.0, 12.0),
        ball_velocity=(0.2, -1.0),
        flippers_up={"left": False, "right": False},
        flipper_angles={"left": 0.5, "right": -0.5},
    )
    frame = Frame(image.astype(np.uint8), i * PERIOD_NS, i, truth)
    return FrameEntry(frame, uv=(10.0, 12.0), xy=(0.1, 0.5), shot=i // 50)


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> Path:
    """A closed recording of FRAMES frames in chunks of CHUNK."""
    path = tmp_path_factory.mktemp("original") / "rec"
    rng = np.random.default_rng(0)
    # block_when_full: the writer keeps every image instead of skipping some to keep up.
    with Recorder(path, RecorderParams(chunk_frames=CHUNK, block_when_full=True)) as rec:
        for i in range(FRAMES):
            rec.record_frame(_entry(i, rng))
    return path


def _copy(original: Path, dest: Path, data: bytes) -> Path:
    shutil.copytree(original, dest)
    (dest / MCAP_NAME).write_bytes(data)
    return dest


def _garble(data: bytes, at: int, n: int, seed: int = 1) -> bytes:
    junk = np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
    return data[:at] + junk + data[at + n :]


def _chunks(path: Path) -> list[tuple[int, int, list[int]]]:
    """(start, end, frame counters) of each chunk of an intact recording, from its index."""
    with open(path / MCAP_NAME, "rb") as f:
        reader = make_reader(f)
        index = reader.get_summary().chunk_indexes
        counters = {
            m.log_time: m.sequence for _, c, m in reader.iter_messages() if c.topic == "/ball"
        }
    out = []
    for c in index:
        inside = [n for t, n in counters.items() if c.message_start_time <= t <= c.message_end_time]
        out.append((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, sorted(inside)))
    return out


def _counters(recording) -> list[int]:
    return [m.sequence for m in recording.messages({"/ball"})]


def test_an_intact_recording_is_reported_complete_and_closed(original):
    report = check_recording(original)
    assert report.ok and report.closed and report.summary_written
    assert report.frames_read == report.frames_expected == FRAMES
    assert report.frames_lost == 0 and report.stretches == ()
    assert report.message == f"{original}: complete, {FRAMES} frames read, file closed"


def test_a_recording_cut_in_half_keeps_its_whole_chunks_and_says_it_was_cut(original, tmp_path):
    data = (original / MCAP_NAME).read_bytes()
    cut = len(data) // 2
    whole = [n for start, end, frames in _chunks(original) if end <= cut for n in frames]
    rec = read_recording(_copy(original, tmp_path / "half", data[:cut]))
    assert _counters(rec) == whole == list(range(len(whole)))
    report = rec.damage()
    m = len(whole)
    assert not report.ok and not report.closed and report.summary_written
    assert (report.frames_read, report.frames_expected, report.frames_lost) == (
        m,
        FRAMES,
        FRAMES - m,
    )
    (stretch,) = report.stretches
    assert stretch.to_end and stretch.frames == FRAMES - m
    # From the last frame read to the last frame recorded (the track parts' stamps).
    assert stretch.lost_s == pytest.approx((FRAMES - m) * PERIOD_NS / 1e9)
    assert f"{m} of {FRAMES} frames read, {FRAMES - m} lost" in report.message
    assert f"file cut off at {cut} bytes (summary.json says it was closed)" in report.message


def test_4kb_garbled_a_third_of_the_way_in_loses_only_the_chunks_it_touches(original, tmp_path):
    data = (original / MCAP_NAME).read_bytes()
    at, n = len(data) // 3, 4096
    hit = [
        f for start, end, frames in _chunks(original) if start < at + n and end > at for f in frames
    ]
    rec = read_recording(_copy(original, tmp_path / "garbled", _garble(data, at, n)))
    read = _counters(rec)
    assert read == [i for i in range(FRAMES) if i not in hit]
    assert len([i for i in read if i > max(hit)]) == FRAMES - 1 - max(hit)  # all that follows
    report = rec.damage()
    assert report.closed and not report.ok  # the footer is intact, the middle is not
    assert (report.frames_read, report.frames_lost) == (FRAMES - len(hit), len(hit))
    (stretch,) = report.stretches
    assert stretch.offset <= at and stretch.offset + stretch.length >= at + n
    assert stretch.frames == len(hit)
    # No frame read between the neighbours of the lost ones (log times run from frame 0's).
    origin = report.start_ns
    assert stretch.start_ns - origin == (min(hit) - 1) * PERIOD_NS
    assert stretch.end_ns - origin == (max(hit) + 1) * PERIOD_NS
    assert f"{FRAMES - len(hit)} of {FRAMES} frames read, {len(hit)} lost" in report.message
    assert report.message.endswith("file closed")
    facts = json.loads(json.dumps(report.as_dict()))
    assert facts["frames_lost"] == len(hit) and facts["stretches"][0]["frames"] == len(hit)


def test_mcaps_own_stream_reader_stops_at_the_garbled_stretch(original):
    # The reason for rig/mcap_recover.py: the library gives up at the first bad chunk.
    data = (original / MCAP_NAME).read_bytes()
    at = len(data) // 3
    hit = [
        f
        for start, end, frames in _chunks(original)
        if start < at + 4096 and end > at
        for f in frames
    ]
    with open(original / MCAP_NAME, "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    (ball,) = [c.id for c in channels if c.topic == "/ball"]
    got = 0
    with pytest.raises(Exception):  # noqa: B017 - whichever error the library raises there
        for record in StreamReader(BytesIO(_garble(data, at, 4096)), validate_crcs=True).records:
            got += isinstance(record, Message) and record.channel_id == ball
    assert got <= min(hit)


def test_a_damaged_first_chunk_loses_the_channel_table_but_not_the_later_frames(original, tmp_path):
    data = (original / MCAP_NAME).read_bytes()
    first_start, first_end, first = _chunks(original)[0]
    rec = read_recording(_copy(original, tmp_path / "head", _garble(data, first_start + 40, 200)))
    frames = list(rec.frames())
    assert [f.counter for f in frames] == list(range(len(first), FRAMES))
    assert all(f.image.shape == (24, 32, 3) and f.truth is not None for f in frames)
    report = rec.damage()
    assert report.channels_assumed and report.frames_lost == len(first)
    # The MCAP statistics give the start: the recorder's (the metadata record survives).
    assert report.stretches[0].start_ns == int(rec.info["start_time_ns"])


def test_a_bare_mcap_file_counts_its_losses_from_the_frame_counter(original, tmp_path):
    # No summary.json and no track parts beside it: only the file itself can tell.
    data = (original / MCAP_NAME).read_bytes()
    start, end, hit = _chunks(original)[2]  # frames 20-29, all of one shot
    path = tmp_path / "bare.mcap"
    path.write_bytes(_garble(data, start + 50, 100))
    report = check_recording(path)
    assert report.frames_expected == FRAMES  # from the MCAP summary section, which survived
    assert report.frames_lost == report.stretches[0].frames == len(hit) == CHUNK
    assert report.message.startswith(f"{path}: {FRAMES - CHUNK} of {FRAMES} frames read")
    # Cut as well: the end of the file said what it held; now nothing does.
    path.write_bytes(_garble(data[: len(data) // 2], start + 50, 100))
    report = check_recording(path)
    middle, cut = report.stretches
    assert middle.frames == CHUNK and cut.to_end and cut.frames is None
    assert report.frames_lost is None and report.frames_expected is None
    assert f"{CHUNK} frames at t" in report.message and "not closed" in report.message


def test_random_damage_never_invents_or_reorders_a_frame(original, tmp_path):
    data = (original / MCAP_NAME).read_bytes()
    rng = np.random.default_rng(7)
    for trial in range(30):
        at = int(rng.integers(8, len(data) - 1))
        n = int(rng.integers(1, 8192))
        rec = read_recording(_copy(original, tmp_path / f"t{trial}", _garble(data, at, n, trial)))
        frames = list(rec.frames())
        counters = [f.counter for f in frames]
        assert counters == sorted(set(counters)) and set(counters) <= set(range(FRAMES))
        assert all(f.t_ns == f.counter * PERIOD_NS for f in frames)
        report = rec.damage()
        # The track parts and summary.json beside it always know the whole.
        assert report.frames_read + report.frames_lost == FRAMES == report.frames_expected


def test_an_empty_recording_file_is_refused_with_a_reason(tmp_path):
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / MCAP_NAME).write_bytes(b"")
    with pytest.raises(RecorderError, match="empty file"):
        read_recording(tmp_path / "rec")


# -- SIGKILL at random points ---------------------------------------------------------------

WRITER = """
import sys, time
import numpy as np
from pipeline.camera.frame import Frame
from rig.recorder import Recorder, RecorderParams

rec = Recorder(sys.argv[1], RecorderParams(chunk_frames=int(sys.argv[2]), chunk_seconds=60))
image = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)
i = 0
while True:
    rec.record_frame(Frame(image.copy(), i * 8_474_576, i))
    # A writer that keeps up, as the recorder does at 118 fps: what a kill can lose is then
    # the chunk in progress, not a backlog (the first Parquet write alone takes ~0.1 s).
    while rec.buffer.frames_queued:
        time.sleep(0.0005)
    # Frames submitted, in finished chunks, still waiting in the buffer. The queue is read
    # first: the writer only moves frames from it towards the finished count, so
    # submitted - flushed - queued never overstates the chunk in progress.
    queued = rec.buffer.frames_queued
    print(i + 1, rec.flushed_frames, queued, flush=True)
    i += 1
    time.sleep(0.001)
"""


def _kill_after(script: Path, out: Path, chunk: int, frames: int) -> tuple[int, int, int]:
    """Start a writer, SIGKILL it once it has submitted ``frames`` frames; the last line it
    printed: (submitted, flushed, queued)."""
    proc = subprocess.Popen(
        [sys.executable, str(script), str(out), str(chunk)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        cwd=ROOT,
    )
    line = ""
    try:
        for line in proc.stdout:
            if int(line.split()[0]) >= frames:
                break
        proc.send_signal(signal.SIGKILL)
        rest, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    lines = [line.split() for line in (line + rest).splitlines() if len(line.split()) == 3]
    assert lines, f"the writer printed nothing: {err}"
    return tuple(int(w) for w in lines[-1])  # type: ignore[return-value]


@pytest.mark.slow  # 20 writer processes: ~10 s on an idle 2-core machine, ~20 s when busy
def test_sigkill_at_random_points_loses_at_most_the_chunk_in_progress(tmp_path):
    script = tmp_path / "writer.py"
    script.write_text(textwrap.dedent(WRITER))
    chunk = 8
    rng = np.random.default_rng(20)
    kept = []
    for run in range(20):
        out = tmp_path / f"run{run}"
        submitted, flushed, queued = _kill_after(script, out, chunk, int(rng.integers(1, 80)))
        assert not (out / SUMMARY_NAME).exists()  # only close() writes it
        rec = read_recording(out)
        read = _counters(rec)
        report = rec.damage()
        # Every finished chunk is there, whole and in order; only whole chunks are.
        assert read == list(range(len(read))) and len(read) % chunk == 0
        assert len(read) >= flushed
        # Lost: the frames not yet in a finished chunk (the one in progress and the buffer).
        lost = submitted - len(read)
        assert lost <= chunk + queued
        assert not report.closed and not report.ok and report.frames_lost == 0
        assert "not closed" in report.message
        assert report.frames_read == len(read)
        kept.append(len(read))
    assert len(set(kept)) >= 4  # the kills fell in several different chunks
