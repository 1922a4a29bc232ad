"""A recorded session loses nothing: every frame, fire decision, command and ack of the loop
is in ``recording.mcap``, and the recording's own summary agrees with what it holds.

The sessions run through the rig's own session code (``run_sim_session``, what ``rig collect
--record`` runs on the simulator: one recorder and tap across all shots, each shot a new game
whose frame counter restarts at 0). Each shot's length is set exactly (a fixed-time flip and
the launch window after it), so that the lengths around the tap's pending-frame bound (63, 64,
65 frames, a run of short shots adding up to 64) and a long one (200) all occur. Issue 27: a
shot after one of exactly 64 frames kept 1-9 of its frames and lost its decision, command
and ack, while summary.json said nothing was dropped.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from shotdata import write_params

from pipeline.control.oracle import FixedTimeController
from pipeline.playfield import load_playfield
from pipeline.profile import load_profile
from pipeline.shots.sessions import SHOTS_NAME, TRACKS_NAME
from pipeline.sim.game import PinballGame
from rig.cameras.sim import SimCamera
from rig.commands.shots import run_sim_session
from rig.loop import RigLoop
from rig.recorder import Recorder, RecorderParams, RecordingTap, read_recording
from rig.session import CollectTask, SimRig, shot_row, track_rows

HZ = 100.0  # a 100 Hz loop: a 200-frame shot (2 s) stays on the table
SEED = 11


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    params = write_params(tmp_path_factory.mktemp("p") / "params.yaml", {}, {"camera_hz": HZ})
    profile = load_profile(params)
    return SimRig(load_playfield(profile.playfield), profile, "sim")


def _controller(rig, t_flip):
    p = rig.profile
    return FixedTimeController(t_flip, hold_s=p.hold_s, lead_frames=p.lead_frames)


def _plan(rig, frames: int) -> tuple[float, float]:
    """(flip time, seconds kept after the flip) that make a ramp_middle shot of ``SEED``
    exactly ``frames`` frames long: the same seed gives the same shot, so a dry run says
    how long it is and the window is moved frame by frame until it fits."""
    t_flip = 0.0 if frames < 140 else 1.0  # a flip on the ramp (short) or at the bat (long)
    after = 0.4
    for _ in range(6):
        n = len(rig.shot("ramp_middle", _controller(rig, t_flip), SEED, after_flip_s=after).records)
        if n == frames:
            return t_flip, after
        after += (frames - n) / HZ
    raise AssertionError(f"no ramp_middle shot of {frames} frames (last try: {n})")


def _session(rig, folder: Path, lengths: list[int]) -> list:
    """Record a session of shots of ``lengths`` frames; returns each shot's SimShot."""
    plans = [_plan(rig, n) for n in lengths]
    tasks = [CollectTask(i, "train", "ramp_middle", i, 0.05, SEED) for i in range(len(lengths))]
    shots = []

    def shoot(task, wrap, sink):
        t_flip, after = plans[task.shot_id]
        shot = rig.shot("ramp_middle", _controller(rig, t_flip), SEED, after_flip_s=after,
                        wrap=wrap, sink=sink)  # fmt: skip
        shots.append(shot)
        flip_t = shot.fire.t_s if shot.fire is not None else float("nan")
        delay = shot.fire.delay_s if shot.fire is not None else float("nan")
        return {
            "row": shot_row(task, SEED, flip_t, delay),
            "tracks": track_rows(task.shot_id, shot.records, flip_t, shot.source),
            "visible": shot.visible,
            "found": sum(r.found for r in shot.records),
        }

    args = argparse.Namespace(record=str(folder), image_every=1, render=None, command="collect")
    run_sim_session(args, rig, "collect", tasks, shoot, lambda task, out: f"shot {task.shot_id}")
    assert [len(s.records) for s in shots] == lengths  # the plan made the lengths it meant
    return shots


def _by_shot(recording, topic: str) -> Counter:
    """Messages of ``topic`` per shot (the /ball message of a frame names its shot)."""
    shot_of: dict[int, int] = {}
    ball = Counter()
    for m in recording.messages({"/ball"}):
        ball[m.data["shot"]] += 1
    if topic == "/ball":
        return ball
    # Decisions, commands and acks name their frame counter, which restarts every shot:
    # they are placed by order (each shot's events come after its first frame).
    out = Counter()
    shot = -1
    for m in recording.messages({"/ball", topic}):
        if m.topic == "/ball":
            shot = m.data["shot"]
            shot_of[m.sequence] = shot
        else:
            out[shot] += 1
    return out


@pytest.mark.parametrize(
    "lengths",
    [
        [64, 70, 63, 65, 64, 200, 64, 64, 66],  # the bound itself, again and back to back
        [40, 24, 70, 30, 34, 65, 63, 1 + 63, 80],  # short shots that add up to 64
    ],
    ids=["around-64", "sums-to-64"],
)
def test_every_frame_decision_command_and_ack_is_recorded(rig, tmp_path, lengths):
    folder = tmp_path / "session"
    shots = _session(rig, folder, lengths)
    recording = read_recording(folder)
    assert recording.damage().ok, recording.damage().message

    # Against the loop's own records of each shot, which the session's tables are made of.
    frames = _by_shot(recording, "/ball")
    assert [frames[i] for i in range(len(shots))] == lengths
    decisions = _by_shot(recording, "/control/decision")
    commands = _by_shot(recording, "/actuator/command")
    acks = _by_shot(recording, "/actuator/ack")
    for i, shot in enumerate(shots):
        assert decisions[i] == sum(bool(r.fire or r.reason) for r in shot.records), i
        assert commands[i] == acks[i] == sum(r.fired for r in shot.records) == 1, i

    # Against the session's tables: every shot flipped, every found frame tracked.
    table = pq.read_table(folder / SHOTS_NAME).to_pandas()
    assert len(table) == len(lengths) and np.isfinite(table["flip_time"]).all()
    tracks = pq.read_table(folder / TRACKS_NAME).to_pandas()
    detected = Counter()
    truth = Counter()
    for m in recording.messages({"/ball", "/sim/truth"}):
        if m.topic == "/ball":
            detected[m.data["shot"]] += bool(m.data["detected"])
        else:
            truth[m.sequence] += 1
    assert dict(tracks.groupby("shot_id").size()) == {i: detected[i] for i in range(len(shots))}
    assert sum(truth.values()) == sum(lengths)  # every frame kept its truth

    # The recording's own accounts say the same.
    summary = recording.summary
    assert summary["dropped"] == {} and summary["frames"] == sum(lengths)
    assert summary["written"]["/ball"] == sum(lengths)
    assert summary["written"]["/actuator/command"] == len(lengths)
    stats = [m.data for m in recording.messages({"/rig/stats"})]
    assert stats[0]["dropped"] == {} and stats[0]["written"] == {
        k: v for k, v in summary["written"].items() if k != "/rig/stats"
    }


def test_a_frame_the_tap_no_longer_holds_is_recorded_without_pixels_and_counted(tmp_path):
    """A loop far behind its camera (more frames in flight than the tap keeps): the frames
    the tap had to let go still get their ball, decision, command and ack; their pixels are
    missing, and summary.json and /rig/stats count them."""
    params = write_params(tmp_path / "params.yaml", {})
    profile = load_profile(params)
    pf = load_playfield(profile.playfield)
    game = PinballGame(pf, seed=3)
    from pipeline.shots.scenario import start_shot
    from rig.actuators.factory import make_actuator

    start_shot(game, "ramp_middle")
    act = make_actuator("sim", game, seed=3)
    camera = SimCamera(game, act, profile.camera_hz)
    recorder = Recorder(tmp_path / "rec", RecorderParams(block_when_full=True))
    tap = RecordingTap(recorder, keep=8)
    seen = tap.camera(camera)
    grabbed = [seen.grab() for _ in range(20)]  # 20 frames in flight, the tap keeps 8
    from rig.perception import TruthNoisePerception

    loop = RigLoop(TruthNoisePerception(0.0, 1), _AlwaysFire(profile), None, profile,
                   dry_run=True, enforce_deadline=False, sink=tap)  # fmt: skip
    loop.new_shot()
    for frame in grabbed:
        loop.process(frame)
    act.close()
    summary = recorder.close()
    recording = read_recording(tmp_path / "rec")
    balls = list(recording.messages({"/ball"}))
    assert [m.sequence for m in balls] == [f.counter for f in grabbed]
    truth = {m.sequence for m in recording.messages({"/sim/truth"})}
    assert truth == {f.counter for f in grabbed[12:]}
    assert summary["dropped"] == {"frame_pixels": 12}
    stats = next(iter(recording.messages({"/rig/stats"}))).data
    assert stats["dropped"] == {"frame_pixels": 12}
    decisions = [m.data["counter"] for m in recording.messages({"/control/decision"})]
    assert decisions == [f.counter for f in grabbed]


class _AlwaysFire:
    """Decides to fire on every frame (a dry run sends nothing): one decision per frame."""

    def __init__(self, profile):
        self.profile = profile

    def reset(self) -> None:
        pass

    def decide(self, t_ns, frame, state, period_s):
        from pipeline.control.base import Decision

        return Decision(True, "left", 0.0, self.profile.hold_s, reason="test")
