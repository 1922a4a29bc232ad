"""The rig loop: latency split, dropped frames, stale decisions, exact fire times, runners."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from pipeline.camera.frame import Frame, FrameTruth
from pipeline.control.base import Controller, Decision
from pipeline.playfield import load_playfield
from pipeline.sim import events as ev
from pipeline.sim.game import PinballGame
from rig.actuators.base import ActuatorError
from rig.actuators.sim import TICK_S, SimActuator
from rig.cameras.sim import EMPTY_IMAGE, ReplayCamera, SimCamera
from rig.loop import LATENCY_FIELDS, ClockMap, RigLoop, ThreadedRunner, run_lockstep
from rig.perception import TruthNoisePerception
from rig.session import SimRig

PF = load_playfield("default")


def at(profile, rate_hz: float):
    """``profile`` (the project's loop profile) at camera rate ``rate_hz`` (validated)."""
    return type(profile).model_validate({**profile.model_dump(), "camera_hz": float(rate_hz)})


class FireAt(Controller):
    """Fires once, at frame ``frame`` (camera counter), with ``delay_s``."""

    def __init__(self, frame: int, delay_s: float = 0.0, need_state: bool = False, nap_s=0.0):
        self.frame, self.delay_s, self.need_state, self.nap_s = frame, delay_s, need_state, nap_s

    def reset(self) -> None:
        pass

    def decide(self, t_ns, frame, state, period_s):
        if frame != self.frame:
            return None
        if self.nap_s:
            time.sleep(self.nap_s)  # a decision that takes longer than its deadline
        return Decision(True, "left", self.delay_s, 0.2, 0.0, "test")


def _rig(seed=1, rate=100.0, ppm=0.0, drop="left.upper"):
    game = PinballGame(PF, seed=seed)
    if drop:
        game.drop(drop)
    act = SimActuator(game, seed=seed, clock_ppm=ppm)
    cam = SimCamera(game, act, rate)
    return game, act, cam


def _truth_frame(counter: int, t_ns: int, xy=(0.05, 0.2)) -> Frame:
    truth = FrameTruth(True, xy, None, (0.0, 0.0), {"left": False, "right": False})
    return Frame(EMPTY_IMAGE, t_ns, counter, truth)


class ListCamera:
    """A recorded stream: hands out the frames it was given, then None."""

    def __init__(self, frames):
        self.frames = list(frames)

    def grab(self):
        return self.frames.pop(0) if self.frames else None

    def close(self):
        pass


def test_latency_split_is_recorded_for_every_frame(profile):
    shot = SimRig(PF, at(profile, 100.0)).shot("ramp_middle", FireAt(100), seed=3)
    assert shot.records and shot.fire is not None
    for r in shot.records:
        parts = [getattr(r, k) for k in LATENCY_FIELDS]
        assert all(p >= 0 and math.isfinite(p) for p in parts)
        # the total covers the capture and every stage of the processing
        assert r.total_us >= r.capture_us + r.track_us + r.estimate_us + r.decide_us - 1e-6
    lat = shot.summary["latency_us"]
    assert set(lat) == set(LATENCY_FIELDS)
    assert lat["total_us"]["p99"] >= lat["total_us"]["p50"] > 0
    assert shot.summary["frames"] == len(shot.records)


def test_dropped_frames_are_counted_from_counter_gaps(profile):
    counters = [0, 1, 2, 5, 6, 9, 10]
    frames = [_truth_frame(c, 1_000_000 + c * 10_000_000) for c in counters]
    loop = RigLoop(TruthNoisePerception(0.0, 0), None, None, at(profile, 100.0))
    assert run_lockstep(loop, ListCamera(frames)) == "end_of_stream"
    assert [r.dropped for r in loop.records] == [0, 0, 0, 2, 0, 2, 0]
    assert loop.summary()["dropped_frames"] == 4
    with pytest.raises(ValueError, match="went back"):
        loop.process(_truth_frame(3, 2_000_000_000))


def test_a_decision_without_a_ball_fires_nothing(profile):
    game, act, cam = _rig(drop=None)  # no ball on the table: nothing is tracked
    loop = RigLoop(TruthNoisePerception(0.0, 0), FireAt(5), act, at(profile, cam.rate_hz))
    run_lockstep(loop, cam, max_frames=20)
    rec = loop.records[5]
    assert rec.fire and not rec.fired and rec.stale == "ball_lost"
    assert act.fired == [] and loop.summary()["stale"] == {"ball_lost": 1}
    assert not game.bats["left"].pressed


@pytest.mark.parametrize("fire_at, stale", [(11, ""), (13, "ball_lost")])
def test_a_decision_on_a_ball_unseen_for_frames_fires_nothing(profile, fire_at, stale):
    game, act, cam = _rig()
    frames = []
    for k in range(16):
        f = _truth_frame(k, k * 10_000_000, (0.01 + 0.001 * k, 0.2))
        if 10 <= k < 14:  # hidden for four frames: the filter only predicts
            f = Frame(EMPTY_IMAGE, f.t_ns, k, FrameTruth(False, None, None, None))
        frames.append(f)
    for k in range(16):
        act.sync(k, k * 0.01)
    loop = RigLoop(TruthNoisePerception(0.0, 0), FireAt(fire_at), act, at(profile, 100.0))
    run_lockstep(loop, ListCamera(frames))
    rec = loop.records[fire_at]
    assert rec.state is not None and rec.stale == stale and rec.fired == (not stale)


def test_a_decision_after_its_deadline_fires_nothing(profile):
    game, act, cam = _rig(rate=500.0)  # a 2 ms period
    ctl = FireAt(10, nap_s=0.01)  # the decision takes 10 ms: five periods late
    loop = RigLoop(
        TruthNoisePerception(0.0, 0), ctl, act, at(profile, 500.0), enforce_deadline=True
    )
    run_lockstep(loop, cam, max_frames=30)
    rec = loop.records[10]
    assert rec.over_deadline and rec.stale.startswith("late") and not rec.fired
    assert act.fired == []


def test_a_delay_outside_the_frame_period_is_refused(profile):
    game, act, cam = _rig()
    loop = RigLoop(TruthNoisePerception(0.0, 0), FireAt(3, delay_s=0.02), act, at(profile, 100.0))
    run_lockstep(loop, cam, max_frames=10)
    assert loop.records[3].stale.startswith("refused") and act.fired == []


def test_the_actuator_refuses_a_fire_in_the_past():
    game, act, cam = _rig()
    for _ in range(5):
        cam.grab()
    with pytest.raises(ActuatorError, match="past"):
        act.fire("left", 1, 0.001, 0.1)  # frame 1's edge + 1 ms was 30 ms ago
    with pytest.raises(ActuatorError, match="unknown output"):
        act.fire("middle", 6, 0.0, 0.1)
    with pytest.raises(ActuatorError, match="hold_s"):
        act.fire("left", 6, 0.0, 120.0)  # over the longest press any command may ask (60 s)
    assert act.refused == 1


@pytest.mark.parametrize("delay_s", [0.0, 0.00123425, 0.0071234])
def test_fire_time_in_the_game_is_the_edge_plus_the_delay(profile, delay_s):
    game, act, cam = _rig(rate=125.0)  # an 8 ms period: a whole number of physics steps
    loop = RigLoop(TruthNoisePerception(0.0, 0), FireAt(40, delay_s), act, at(profile, 125.0))
    run_lockstep(loop, cam, max_frames=60)
    (fire,) = act.fired
    rec = loop.records[40]
    assert rec.fired and rec.fire_frame == 41
    edge = loop.records[41].t_ns * 1e-9  # frame 41's capture instant
    assert fire.edge_s == pytest.approx(edge, abs=1e-12)
    # below the firmware's minimum delay a fire goes at edge + the minimum, as on the MCU
    want = edge + max(delay_s, act.min_delay_s)
    assert abs(fire.t_s - want) <= TICK_S / 2 + 1e-12
    # the coil's ramp in the game is timed from that instant
    assert abs(game.bats["left"].s.press_time - want) <= TICK_S / 2 + 1e-12
    pressed = [e for e in game.events if e.kind == ev.FLIPPER and e.detail == "pressed"]
    assert pressed and pressed[0].t <= fire.t_s < pressed[0].t + game.dt
    # the record keeps the commanded (nominal) instant: edge + delay
    assert rec.fire_time_ns(loop.period_ns, loop.lead_frames) == pytest.approx(
        (edge + delay_s) * 1e9, abs=1e3
    )


def test_a_later_fire_within_one_physics_step_swings_the_bat_later():
    """Sub-step fire instants are not rounded to the 1 ms grid: the bat moves continuously."""
    angles = []
    for delay in (0.0001, 0.0004, 0.0007):
        game = PinballGame(PF, seed=2)
        act = SimActuator(game)
        act.sync(0, 0.0)
        act.fire("left", 0, 0.010 + delay, 0.2)
        act.advance_to(0.025)
        angles.append(game.flipper_angle("left"))
    assert angles[0] > angles[1] > angles[2]  # the left bat swings up counter-clockwise


def test_the_same_seed_gives_the_same_shot(profile):
    rig = SimRig(PF, profile)  # the profile's 50 Hz: frame 34 is 0.68 s into the shot
    a = rig.shot("ramp_lower", FireAt(34, 0.003), seed=9)
    b = rig.shot("ramp_lower", FireAt(34, 0.003), seed=9)
    assert [(r.x, r.y, r.state) for r in a.records] == [(r.x, r.y, r.state) for r in b.records]
    assert a.fire is not None and a.fire == b.fire and a.end == b.end
    other = rig.shot("ramp_lower", FireAt(34, 0.003), seed=10)
    assert [r.x for r in other.records] != [r.x for r in a.records]


def test_clock_map_reports_the_actuator_drift(profile):
    game, act, cam = _rig(ppm=50.0)
    loop = RigLoop(TruthNoisePerception(0.0, 0), None, act, at(profile, 100.0), clock_every=10)
    run_lockstep(loop, cam, max_frames=300)
    clock = loop.summary()["clock"]
    assert clock["samples"] == 30 and clock["offset"] == 0 and clock["slips"] == 0
    assert clock["drift_ppm"] == pytest.approx(50.0, abs=0.5)
    cm = ClockMap()
    cm.observe(10, 0, 110, 0.0)
    cm.observe(11, 10_000_000, 112, 0.01)  # one pulse counted twice: a slip
    assert cm.slips == 1 and cm.to_actuator_frame(20) == 121


def test_the_perception_choices_are_named(profile):
    from pipeline.profile import LoopProfile

    doc = profile.model_dump(mode="json")
    doc["perception"]["kind"] = "oracle"
    with pytest.raises(ValueError, match="truth_noise"):
        LoopProfile.model_validate(doc)
    with pytest.raises(TypeError, match="LoopProfile"):
        RigLoop(TruthNoisePerception(0.0, 0), None, None, 0.01)  # a bare period: no profile
    real = Frame(np.zeros((4, 4, 3), np.uint8), 0, 0, None)
    with pytest.raises(ValueError, match="perception tracker"):
        TruthNoisePerception(0.0, 0).measure(real)


def test_threaded_runner_processes_a_stream_in_order(profile):
    frames = [_truth_frame(0, 0, (0.01 * i, 0.2)) for i in range(5)]
    cam = ReplayCamera(frames, rate_hz=1000.0, count=40)
    loop = RigLoop(TruthNoisePerception(0.0, 0), None, None, at(profile, 1000.0))
    out = ThreadedRunner(loop, cam, queue_size=64).run()
    assert out["reason"] == "end_of_stream" and out["frames"] == 40
    assert [r.counter for r in loop.records] == list(range(40))
    assert out["dropped_frames"] == 0 and out["queue_overflow"] == 0
    assert all(r.found for r in loop.records)


class _BurstCamera:
    """Frame 0, then a burst of 1..8 while the loop is stuck on frame 0, then frame 9."""

    def __init__(self):
        self.k = 0
        self.got0 = threading.Event()
        self.burst_done = threading.Event()
        self.got2 = threading.Event()

    def grab(self):
        k = self.k
        if k == 1:
            self.got0.wait(5)
        if k == 9:
            self.burst_done.set()
            self.got2.wait(5)
        if k > 9:
            return None
        self.k += 1
        return _truth_frame(k, k * 10_000_000)

    def close(self):
        self.burst_done.set()


class _BlockingPerception(TruthNoisePerception):
    def __init__(self, cam):
        super().__init__(0.0, 0)
        self.cam = cam

    def measure(self, frame):
        if frame.counter == 0:
            self.cam.got0.set()
            self.cam.burst_done.wait(5)
        if frame.counter == 2:
            self.cam.got2.set()
        return super().measure(frame)


def test_threaded_runner_drops_frames_when_the_queue_is_full(profile):
    cam = _BurstCamera()
    loop = RigLoop(_BlockingPerception(cam), None, None, at(profile, 100.0))
    out = ThreadedRunner(loop, cam, queue_size=2).run()
    assert [r.counter for r in loop.records] == [0, 1, 2, 9]
    assert out["queue_overflow"] == 6 and out["dropped_frames"] == 6


class _Exploding(TruthNoisePerception):
    def measure(self, frame):
        if frame.counter == 3:
            raise RuntimeError("tracker crashed")
        return super().measure(frame)


def test_threaded_runner_releases_the_outputs_on_an_error(profile):
    game, act, _ = _rig()
    act.press("left")
    assert game.bats["left"].pressed
    frames = [_truth_frame(0, 0)]
    loop = RigLoop(_Exploding(0.0, 0), None, act, at(profile, 100.0))
    with pytest.raises(RuntimeError, match="tracker crashed"):
        ThreadedRunner(loop, ReplayCamera(frames, 1000.0, count=10)).run()
    assert not game.bats["left"].pressed


@pytest.mark.slow
def test_bench_runs_and_reports(tmp_path):
    from rig import bench

    r = bench.bench(seconds=0.5, frames=8, passes=1)
    assert r["image_shape"][:2] in ([1140, 2048], [0, 0])
    assert set(r["process_latency_us"]) == set(LATENCY_FIELDS)
    th = r["threaded"]
    # Whether a busy machine keeps up at 118 fps is the bench's figure, not this test's: here
    # every replayed frame is either processed or counted as a queue overflow.
    assert th["expected_frames"] == 59
    assert th["frames"] + th["queue_overflow"] == th["expected_frames"]


def test_sim_actuator_press_release_cancel_and_close():
    game, act, cam = _rig(drop=None)
    cam.grab()
    act.press("left", hold_s=0.05)
    assert game.bats["left"].pressed
    for _ in range(6):
        cam.grab()
    assert game.t == pytest.approx(0.06)
    assert not game.bats["left"].pressed  # released after its hold
    act.fire("right", 10, 0.002, 0.1)  # frame 10's edge has not come yet: it waits
    assert act.status()["pending"] == 1
    act.cancel("right")
    assert act.status()["pending"] == 0 and act.cancelled == 1
    for _ in range(10):
        cam.grab()
    assert not game.bats["right"].pressed and len(act.fired) == 1
    game.place_ball(PF.plunger.ball_rest)
    act.press("start")  # the plunger: pulled while pressed, launches on release
    for _ in range(50):
        cam.grab()
    act.release("start")
    assert any(e.kind == ev.PLUNGER and e.detail == "release" and e.value > 0 for e in game.events)
    act.press("left")
    act.close()
    act.close()
    assert not game.bats["left"].pressed
    with pytest.raises(ActuatorError, match="closed"):
        act.fire("left", 20, 0.0, 0.1)
