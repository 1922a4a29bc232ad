"""The real firmware binary in simavr (firmware/sim/harness.c), driven from Python.

(a) fire times within +-1 Timer1 tick of the sync edge plus the delay, over 1000 frames;
(b) 10 000 random or corrupted frames produce no output edge at all;
(c) outputs released 1 s +- 10 ms after the last heartbeat (and after a configured timeout);
(d) the pyserial driver talks to the firmware through the harness's pty: status, fire, ack,
    and a retransmission (its acknowledgement lost on the line) that does not fire twice.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from rig import protocol as P
from rig.actuators.base import ActuatorError
from rig.actuators.serial import SerialActuator
from rig.actuators.simavr import (
    CPU_HZ,
    CYCLES_PER_TICK,
    Harness,
    SimavrActuator,
)

TICK_S = 1 / P.TICKS_PER_S


pytestmark = pytest.mark.usefixtures("firmware")  # tests/conftest.py


def rising(edges, name):
    return [e for e in edges if e[1] == name and e[2]]


def test_fire_time_within_one_tick_over_1000_frames():
    rng = np.random.default_rng(5)
    period = 0.006
    n_frames = 1100
    fires = []  # (frame index, output, delay ticks, hold ticks)
    taken = {"left": [], "right": []}  # press intervals already asked of each output
    with SimavrActuator(build=False) as act:
        edges = []
        t0 = 0.01
        for k in range(n_frames):
            # Pulses at every phase of Timer1's prescaler (8 cycles a tick): ICR1 latches the
            # tick the edge falls in, so the phase is the sub-tick part of the error.
            t = t0 + k * period + (k % CYCLES_PER_TICK) / CPU_HZ
            act.frame_pulse(k, t)
            edges += act.advance_to(t + 0.0002)
            out = "left" if k % 2 == 0 else "right"
            # Delays up to 45 ms cross Timer1's 32.768 ms wrap; every third fire names the
            # next frame (parked until its edge), the others the frame just captured.
            delay = int(rng.integers(2000, 90_000))
            hold = int(rng.integers(2000, 6000))
            ahead = k % 3 == 0 and k + 1 < n_frames
            frame = k + 1 if ahead else k
            start = t0 + frame * period + delay * TICK_S
            end = start + hold * TICK_S
            # Presses of one output are kept 1.5 ms apart (closer than 1 ms they merge);
            # when this frame's output is taken then, the other one fires.
            for name in (out, "right" if out == "left" else "left"):
                if all(end + 1.5e-3 < a or start > b + 1.5e-3 for a, b in taken[name]):
                    act.fire(name, frame, delay * TICK_S, hold * TICK_S)
                    fires.append((frame, name, delay, hold))
                    taken[name] = [(a, b) for a, b in taken[name] if b > t - 0.01]
                    taken[name].append((start, end))
                    break
        edges += act.advance_to(t0 + n_frames * period + 0.06)
        pulses = act.harness.pulses
        counters = act.status()["counters"]
    assert len(pulses) == n_frames and len(fires) >= 1000
    assert counters["late_drops"] == 0 and counters["errors"] == 0
    errors = []
    for name in ("left", "right"):
        ups = sorted(round(e[0] * CPU_HZ) for e in rising(edges, name))
        downs = sorted(round(e[0] * CPU_HZ) for e in edges if e[1] == name and not e[2])
        mine = sorted((pulses[f] + d * CYCLES_PER_TICK, h) for f, o, d, h in fires if o == name)
        assert len(ups) == len(mine) == len(downs), name
        for (want, hold), up, down in zip(mine, ups, downs, strict=True):
            errors.append((up - want) / CYCLES_PER_TICK)
            assert abs((down - up) / CYCLES_PER_TICK - hold) <= 1, (name, want, up, down)
    errors = np.asarray(errors)
    # Firmware 1.2 arms OCR1x one tick before the transition (the compare switches the pin a
    # timer clock after TCNT1 == OCR1x, src/outputs.c write_ocr), so the pin changes at the
    # commanded tick: the error is minus the edge's phase within its tick (ICR1 latches that
    # tick, a floor), up to -7/8 tick, plus simavr's report of the edge (a compare runs
    # between instructions, so it is seen a few cycles after its tick starts).
    assert np.all(np.abs(errors) <= 1.0), np.sort(np.abs(errors))[-10:]
    assert errors.min() < -0.5 and errors.max() > 0  # every phase of the prescaler came up


def test_transitions_around_the_timer1_wrap_fire_on_their_tick():
    """A press aimed (through the captured ICR1, firmware/sim/harness.c) at each Timer1 value
    0xFFFE..3 switches on its tick: OCR1x = tick - 1 (src/outputs.c write_ocr), 0xFFFF
    matching at the wrap. Bar tick 1: simavr 1.6 never matches OCR1x = 0, so the firmware
    writes 1 there and that press comes exactly one tick later than the others."""
    targets = [0xFFFE, 0xFFFF, 0, 1, 2, 3] * 2
    period = 0.04  # 640 000 cycles: every pulse at the same prescaler phase
    results = []  # (target, error in ticks against edge + delay)
    with SimavrActuator(build=False) as act:
        for k, target in enumerate(targets):
            t = 0.01 + k * period
            act.frame_pulse(k, t)
            act.advance_to(t + 0.0002)
            delay = (target - act.harness.captures[k]) % 0x10000
            delay += 0x10000 if delay < 2000 else 0  # the regular path, across a wrap
            out = ("left", "right")[k % 2]
            act.fire(out, k, delay * TICK_S, 0.001)
            edges = [e for e in act.advance_to(t + period - 0.001) if e[1] == out]
            assert [e[2] for e in edges] == [True, False], (target, edges)
            want = act.harness.pulses[k] + delay * CYCLES_PER_TICK
            results.append((target, (round(edges[0][0] * CPU_HZ) - want) / CYCLES_PER_TICK))
        pulses, captures = act.harness.pulses, act.harness.captures
        counters = act.status()["counters"]
    assert counters["late_drops"] == 0 and counters["errors"] == 0
    # The harness reports the capture the firmware sees: one tick per 8 cycles between edges.
    for p, c in zip(pulses, captures, strict=True):
        assert (c - captures[0]) % 0x10000 == (p - pulses[0]) // CYCLES_PER_TICK % 0x10000
    on_time = np.array([e for target, e in results if target != 1])
    late = np.array([e for target, e in results if target == 1])
    assert np.all(np.abs(on_time) <= 1.0), results
    assert np.all(np.abs(late - np.median(on_time) - 1.0) <= 0.5), results


def corrupted_stream(rng: np.random.Generator, n_frames: int) -> bytes:
    """n_frames delimited frames, half random bytes, half damaged valid commands; none of
    them a valid frame (checked with the host's own decoder)."""
    chunks = []
    seq = 0
    while len(chunks) < n_frames:
        if len(chunks) % 2:
            body = rng.integers(1, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
            frame = P.cobs_encode(body) if rng.random() < 0.5 else body
        else:
            seq += 1
            good = (
                P.encode_command(seq, P.FIRE, int(rng.integers(0, 3)), 1, 4000, 2000)
                if rng.random() < 0.5
                else P.encode_command(seq, P.PRESS, 0, 20000)
            )
            raw = bytearray(good[:-1])
            how = rng.integers(0, 3)
            if how == 0:
                for _ in range(int(rng.integers(1, 4))):
                    i = int(rng.integers(0, len(raw)))
                    raw[i] ^= 1 << int(rng.integers(0, 8))
            elif how == 1:
                del raw[int(rng.integers(1, len(raw))) :]
            else:
                raw.insert(int(rng.integers(0, len(raw))), int(rng.integers(1, 256)))
            frame = bytes(raw).replace(b"\x00", b"\x01")
        if frame and not P.Deframer().feed(frame + b"\x00"):
            chunks.append(frame + b"\x00")
    stream = b"".join(chunks)
    assert P.Deframer().feed(stream) == []
    return stream


def test_random_and_corrupted_frames_never_actuate():
    rng = np.random.default_rng(11)
    stream = corrupted_stream(rng, 10_000)
    with SimavrActuator(build=False, heartbeat_s=None) as act:
        port = act._port
        byte_cycles = CPU_HZ * 11 // 1_000_000  # simavr times 11 bits per byte
        for i in range(0, len(stream), 2048):
            chunk = stream[i : i + 2048]
            port.write(chunk)
            port.flush()
            time.sleep(0.002)
            act.harness.run_to(act.harness.cycle + len(chunk) * byte_cycles + 4000)
        act.harness.run_to(act.harness.cycle + CPU_HZ // 5)  # drain what is still queued
        edges = act.harness.take_edges()
        act.ack_timeout_s = 0.05
        facts = act.status()  # and the firmware still answers
    assert edges == []
    counters = facts["counters"]
    assert counters["malformed"] >= 9_000, counters  # a lost byte may merge two frames
    assert counters["frames_ok"] == 1 and counters["rx_overruns"] == 0


@pytest.mark.parametrize("timeout_s", [1.0, 0.2])
def test_outputs_released_after_heartbeat_silence(timeout_s):
    with SimavrActuator(build=False, heartbeat_s=None) as act:
        if timeout_s != 1.0:
            act.set_limits(timeout_s, {"left": 10.0, "right": 10.0, "start": 2.0})
        act.press("left")
        act.press("right", 5.0)
        act.press("start")
        last = act.last_ack  # the last frame the firmware heard: its last heartbeat
        edges = act.advance_to(act.time_s + timeout_s + 0.5)
        facts = act.status()
    downs = {e[1]: e[0] for e in edges if not e[2]}
    assert set(downs) == {"left", "right", "start"}
    for name, t in downs.items():
        assert t - last.mcu_time_s == pytest.approx(timeout_s, abs=0.010), name
    assert facts["counters"]["hb_expiries"] == 1  # (STATUS itself is a heartbeat again)
    assert facts["pressed"] == []


def test_serial_driver_through_pty_retransmit_fires_once():
    harness = Harness(realtime=True, sync_hz=100, build=False)
    try:
        act = SerialActuator(harness.pty, ack_timeout_s=0.1, heartbeat_s=0.2, first_seq=7)
        try:
            deadline = time.monotonic() + 5
            while (facts := act.status())["mcu_frame"] < 3:
                assert time.monotonic() < deadline, "no sync pulses reach the firmware"
                time.sleep(0.02)
            assert facts["protocol"] == P.PROTOCOL_VERSION and facts["firmware"] == "1.2"
            frame = facts["mcu_frame"] + 5
            act.fire("left", frame, 0.002, 0.004)
            harness.drop_tx(17)  # the next acknowledgement is lost on the line
            act.fire("right", frame, 0.003, 0.004)
            assert act.retransmits >= 1  # (a busy machine may add one on its own)
            assert act.last_ack.duplicate and act.last_ack.cmd == P.FIRE
            with pytest.raises(ActuatorError, match="frame gone"):
                act.fire("left", 1, 0.001, 0.001)
            time.sleep(0.15)
            counters = act.status()["counters"]
        finally:
            act.close()
        time.sleep(0.05)
        edges = harness.take_edges()
    finally:
        harness.close()
    assert counters["duplicates"] >= 1
    assert len(rising(edges, "left")) == 1 and len(rising(edges, "right")) == 1
    left, right = rising(edges, "left")[0][0], rising(edges, "right")[0][0]
    assert (right - left) / CYCLES_PER_TICK == pytest.approx(2000, abs=1)
