"""The real firmware binary in simavr (firmware/sim/harness.c), driven from Python.

(a) fire times within +-1 Timer1 tick of the sync edge plus the delay, over 1000 frames;
(b) 10 000 random or corrupted frames produce no output edge at all, while sync pulses that
    the damaged FIREs name keep coming (an undamaged one then fires);
(c) outputs released 1 s +- 10 ms after the last heartbeat (and after a configured timeout);
(d) the pyserial driver talks to the firmware through the harness's pty: status, fire, ack,
    and a retransmission (its acknowledgement lost on the line) that does not fire twice;
(e) a hung firmware is reset by its 120 ms hardware watchdog, all outputs off, and answers;
(f) each of (b), (c), (e) fails on a test-only build without the protection it tests.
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
    build_firmware_without,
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


# ---- (b) garbled frames, with the camera's sync pulses coming --------------------------

SYNC_PERIOD_S = 0.006  # a 167 Hz camera
GARBLED_FIRE_DELAY_S = 0.002  # what the undamaged FIREs ask for: 2 ms after their edge


def corrupted_stream(rng: np.random.Generator, n_frames: int, next_frame: int = 1) -> bytes:
    """n_frames delimited frames, half random bytes, half damaged valid commands; none of
    them a valid frame (checked with the host's own decoder). The damaged FIREs name one of
    the frames next_frame .. next_frame + 3: coming sync edges, so that one taken despite
    its damage would be parked and fire 2 ms after its edge."""
    chunks = []
    seq = 0
    while len(chunks) < n_frames:
        if len(chunks) % 2:
            body = rng.integers(1, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
            frame = P.cobs_encode(body) if rng.random() < 0.5 else body
        else:
            seq += 1
            delay = round(GARBLED_FIRE_DELAY_S * P.TICKS_PER_S)
            fire_frame = next_frame + int(rng.integers(0, 4))
            good = (
                P.encode_command(seq, P.FIRE, int(rng.integers(0, 3)), fire_frame, delay, 2000)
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


def send_garbled_frames_with_sync_pulses(elf=None, n_frames: int = 10_000) -> dict:
    """Feeds n_frames garbled frames to the firmware (``elf``, default the real build) while
    sync pulses keep coming every SYNC_PERIOD_S, then one good FIRE for the next frame: the
    output edges during the garbage, the firmware's counters after it, the sync pulses sent
    and the good FIRE's error against its edge + delay in ticks (None if it did not fire)."""
    rng = np.random.default_rng(11)
    byte_cycles = CPU_HZ * 11 // 1_000_000  # simavr times 11 bits per byte
    with SimavrActuator(build=False, heartbeat_s=None, elf=elf) as act:
        harness, port = act.harness, act._port
        frame = 1  # the firmware counts sync edges from 1: the next pulse's number
        t_pulse = act.time_s + SYNC_PERIOD_S

        def pulses_until(cycle: int) -> None:
            nonlocal frame, t_pulse
            while t_pulse * CPU_HZ < cycle:
                act.frame_pulse(frame, t_pulse)
                frame, t_pulse = frame + 1, t_pulse + SYNC_PERIOD_S

        sent = 0
        while sent < n_frames:
            # Small batches, each aimed at the frames coming while it is on the line.
            n = min(80, n_frames - sent)
            stream = corrupted_stream(rng, n, next_frame=frame)
            sent += n
            for i in range(0, len(stream), 2048):  # a pty holds 4 KB: never block on it
                chunk = stream[i : i + 2048]
                end = harness.cycle + len(chunk) * byte_cycles + 4000
                pulses_until(end)
                port.write(chunk)
                port.flush()
                time.sleep(0.002)
                harness.run_to(end)
        drained = harness.cycle + CPU_HZ // 5  # what is still queued, and parked FIREs' frames
        pulses_until(drained)
        harness.run_to(drained)
        garbled_edges = harness.take_edges()
        act.ack_timeout_s = 0.05
        counters = act.status()["counters"]  # and the firmware still answers
        # The control: an undamaged FIRE of the same kind, for the next frame, does fire.
        act.fire("left", frame, GARBLED_FIRE_DELAY_S, 0.001)
        t_pulse = max(t_pulse, act.time_s + SYNC_PERIOD_S)  # its edge, still to come
        act.frame_pulse(frame, t_pulse)
        ups = rising(act.advance_to(t_pulse + SYNC_PERIOD_S), "left")
        want = harness.pulses[-1] + round(GARBLED_FIRE_DELAY_S * P.TICKS_PER_S) * CYCLES_PER_TICK
        fire_error = (round(ups[0][0] * CPU_HZ) - want) / CYCLES_PER_TICK if ups else None
        n_pulses = len(harness.pulses)
    return {
        "edges": garbled_edges,
        "counters": counters,
        "pulses": n_pulses,
        "fire_error_ticks": fire_error,
        "fires": len(ups),
    }


def check_garbled_frames_never_actuate(elf=None) -> dict:
    got = send_garbled_frames_with_sync_pulses(elf)
    edges, counters = got["edges"], got["counters"]
    assert edges == [], f"{len(edges)} output edges from garbled frames, first {edges[:4]}"
    assert counters["malformed"] >= 9_000, counters  # a lost byte may merge two frames
    assert counters["frames_ok"] == 1 and counters["rx_overruns"] == 0, counters
    # Sync pulses came all along, and an undamaged FIRE among them does fire: the garbled
    # FIREs could have actuated, had one been taken.
    assert got["pulses"] >= 300, got["pulses"]
    assert got["fires"] == 1 and abs(got["fire_error_ticks"]) <= 1.0, got
    return got


def test_garbled_frames_with_sync_pulses_coming_never_actuate():
    check_garbled_frames_never_actuate()


# ---- (c) host silence --------------------------------------------------------------------


def release_after_silence(timeout_s: float, elf=None) -> tuple[dict[str, float], dict]:
    """Presses every output, then the host goes silent: for each output released, the time
    from the last frame the firmware heard to its release, in emulated cycles turned into
    seconds; and STATUS afterwards."""
    with SimavrActuator(build=False, heartbeat_s=None, elf=elf) as act:
        # One sync pulse ties the firmware's clock to the emulator's: ICR1 latches the Timer1
        # tick of the pulse's cycle, so Timer1 started `boot` ticks after cycle 0.
        act.frame_pulse(0, act.time_s + 0.001)
        act.advance_to(act.time_s + 0.002)
        harness = act.harness
        boot = (harness.pulses[0] // CYCLES_PER_TICK - harness.captures[0]) % 0x10000
        if timeout_s != 1.0:
            act.set_limits(timeout_s, {"left": 10.0, "right": 10.0, "start": 2.0})
        act.press("left")
        act.press("right", 5.0)
        act.press("start")
        last = act.last_ack  # the last frame the firmware heard: its last heartbeat
        last_cycle = (last.mcu_ticks + boot) * CYCLES_PER_TICK
        edges = act.advance_to(act.time_s + timeout_s + 0.5)
        facts = act.status()
    released = {e[1]: (round(e[0] * CPU_HZ) - last_cycle) / CPU_HZ for e in edges if not e[2]}
    return released, facts


def check_outputs_released_after_silence(timeout_s: float, elf=None) -> dict[str, float]:
    released, facts = release_after_silence(timeout_s, elf)
    assert set(released) == {"left", "right", "start"}, f"released after silence: {released}"
    for name, after_s in released.items():
        assert after_s == pytest.approx(timeout_s, abs=0.010), (name, after_s)
    assert facts["counters"]["hb_expiries"] == 1  # (STATUS itself is a heartbeat again)
    assert facts["pressed"] == []
    return released


@pytest.mark.parametrize("timeout_s", [1.0, 0.2])
def test_outputs_released_within_10_ms_of_the_heartbeat_timeout(timeout_s):
    check_outputs_released_after_silence(timeout_s)


# ---- (d) the pyserial driver through the pty -------------------------------------------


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


# ---- (e) the hardware watchdog -----------------------------------------------------------

# WDTO_120MS is 16K cycles of the watchdog's 128 kHz oscillator: 128 ms (the datasheet's
# typical 0.125 s); the main loop resets it each time it wakes, at least every 1 ms tick.
WATCHDOG_CYCLES = 16 * 1024 * CPU_HZ // 128_000
LOOP_PERIOD_CYCLES = CPU_HZ // 1000


def hang_and_recover(interrupts: bool, elf=None) -> dict:
    """Presses every output, makes the firmware hang (firmware/sim/harness.c ``hang``: its
    CPU spins in place, with interrupts off or on), runs 300 ms and asks for STATUS:
    the hang's and the resets' cycles, the output edges after the hang, STATUS (None if
    unanswered) and the edges of a press asked for after it."""
    with SimavrActuator(build=False, heartbeat_s=None, elf=elf) as act:
        act.press("left")
        act.press("right", 5.0)
        act.press("start")
        pressed = {e[1] for e in act.advance_to(act.time_s + 0.002) if e[2]}
        assert pressed == {"left", "right", "start"}, pressed
        harness = act.harness
        hang = harness.cycle
        harness.hang(interrupts)
        edges = act.advance_to(act.time_s + 0.3)
        try:
            facts = act.status()
            act.press("left", 0.005)  # and it takes commands again
            again = act.advance_to(act.time_s + 0.01)
        except ActuatorError:
            facts, again = None, []
    return {
        "hang": hang,
        "resets": list(harness.resets),
        "edges": [(round(t * CPU_HZ), name, level) for t, name, level in edges],
        "status": facts,
        "again": again,
    }


def check_watchdog_recovers(interrupts: bool, elf=None) -> dict:
    got = hang_and_recover(interrupts, elf)
    hang, resets = got["hang"], got["resets"]
    assert len(resets) == 1, f"resets after the hang at cycle {hang}: {resets}"
    after = resets[0] - hang
    assert WATCHDOG_CYCLES - 1.1 * LOOP_PERIOD_CYCLES <= after <= WATCHDOG_CYCLES, after
    # Stuck on while it hangs, every output off once the chip restarts (outputs_init, first
    # thing: simavr re-drives a pin when the firmware writes its port, ~0.4 ms on).
    edges = got["edges"]
    assert all(not level and cycle >= resets[0] for cycle, _, level in edges), edges
    assert {name for _, name, _ in edges} == {"left", "right", "start"}, edges
    assert max(cycle for cycle, _, _ in edges) - resets[0] < LOOP_PERIOD_CYCLES, edges
    facts = got["status"]
    assert facts is not None, "the firmware answers no STATUS after the hang"
    assert facts["reset_cause"] == 8 and facts["pressed"] == [], facts  # 8: the watchdog
    assert [(name, level) for _, name, level in got["again"]] == [
        ("left", True),
        ("left", False),
    ]
    return got


@pytest.mark.parametrize("interrupts", [False, True], ids=["interrupts-off", "main-loop-only"])
def test_a_hung_firmware_is_reset_by_the_watchdog_and_answers_again(interrupts):
    check_watchdog_recovers(interrupts)


# ---- (f) each safety test tests its protection -------------------------------------------

# Each protection, the check that tests it, and how that check must fail without it.
SAFETY_CHECKS = {
    "watchdog": (lambda elf: check_watchdog_recovers(False, elf), "resets after the hang"),
    "crc_check": (check_garbled_frames_never_actuate, "output edges from garbled frames"),
    "heartbeat_timeout": (
        lambda elf: check_outputs_released_after_silence(1.0, elf),
        "released after silence",
    ),
}


@pytest.mark.parametrize("protection", sorted(SAFETY_CHECKS))
def test_each_safety_test_fails_on_a_build_without_its_protection(protection):
    # The same checks as above, on a test-only build (firmware/src/config.h) that lacks the
    # one protection: a check that passed there would not be testing it. The match makes
    # sure it fails for that reason, not for another.
    check, why = SAFETY_CHECKS[protection]
    elf = build_firmware_without(protection)
    with pytest.raises(AssertionError, match=why):
        check(elf)
