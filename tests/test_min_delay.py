"""The firmware's minimum delay after a sync edge (firmware/src/config.h MIN_DELAY_TICKS,
rig.protocol.MIN_DELAY_S): a fire parked for the next frame with a shorter delay, 0
included, fires at edge + the minimum instead of being dropped, is counted and flagged in its
ack; the simulated actuator applies the same floor, so both backends press at the same
instants for delay-0 decisions too.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from pipeline.playfield import load_playfield
from pipeline.sim.game import PinballGame
from rig import protocol as P
from rig.actuators.emulated import FIRE_TOLERANCE_S, EmulatedActuator
from rig.actuators.sim import SimActuator
from rig.actuators.simavr import CPU_HZ, CYCLES_PER_TICK, EDGE_LAG_CYCLES, SimavrActuator
from rig.cameras.sim import SimCamera

MIN = P.MIN_DELAY_TICKS


pytestmark = pytest.mark.usefixtures("firmware")  # tests/conftest.py


def test_short_delays_on_the_next_frame_fire_at_the_minimum():
    delays = [0, 1, MIN - 1, MIN, MIN + 1, 200]  # ticks; 200 = 100 us
    results = []  # (asked, error in ticks against edge + max(asked, MIN)) or None: no fire
    with SimavrActuator(build=False) as act:
        t, k = 0.01, 0
        act.frame_pulse(k, t)
        act.advance_to(t + 2e-4)
        assert act.status()["min_delay_s"] == P.MIN_DELAY_S  # one definition, both sides
        for rep in range(4):
            for d in delays:
                out = ("left", "right")[(k // 2) % 2]
                act.fire(out, k + 1, d / P.TICKS_PER_S, 0.002)
                assert act.last_ack.delay_clamped == (d < MIN)
                k += 1
                t += 0.006 + 0.000137 * rep  # edges at varied phases of the 1 kHz tick
                act.frame_pulse(k, t)
                ups = [e for e in act.advance_to(t + 0.0045) if e[2] and e[1] == out]
                want = act.harness.pulses[-1] + max(d, MIN) * CYCLES_PER_TICK
                err = (round(ups[0][0] * CPU_HZ) - want) / CYCLES_PER_TICK if ups else None
                results.append((d, err))
        counters = act.status()["counters"]
    assert all(err is not None for _, err in results), results  # nothing dropped
    assert counters["late_drops"] == 0 and counters["errors"] == 0
    assert counters["delay_clamped"] == 4 * 3 == act.delay_clamped
    tol = 1 + EDGE_LAG_CYCLES / CYCLES_PER_TICK
    late = [(d, e) for d, e in results if abs(e) > tol]
    # Only an "as soon as possible" fire may go later (another interrupt held the capture
    # interrupt back), by at most that interrupt's length, and the firmware counts it.
    assert all(d < MIN and 0 < e < 100 for d, e in late), late
    assert counters["asap_late"] == len(late) <= 2


def test_sim_actuator_applies_the_same_floor():
    game = PinballGame(load_playfield("default"), seed=1)
    act = SimActuator(game)
    assert act.min_delay_s == P.MIN_DELAY_S
    act.sync(1, 0.01)
    act.fire("left", 2, 0.0, 0.01)
    act.fire("right", 2, 2 * P.MIN_DELAY_S, 0.01)
    act.sync(2, 0.02)
    act.advance_to(0.03)
    got = {r.output: r.t_s - r.edge_s for r in act.fired}
    assert got["left"] == pytest.approx(P.MIN_DELAY_S, abs=1e-12)
    assert got["right"] == pytest.approx(2 * P.MIN_DELAY_S, abs=1e-12)
    assert act.status()["delay_clamped"] == 1
    with pytest.raises(ValueError, match="min_delay_s"):
        SimActuator(game, min_delay_s=-1.0)


def _delay_zero_run(kind: str, n: int = 24) -> list[tuple[int, str, float]]:
    """Delay-0 fires for the next frame, as SAC decides them, on a simulated table: each
    press's (frame, output, instant after its edge)."""
    game = PinballGame(load_playfield("default"), seed=3)
    act = EmulatedActuator(game, build=False) if kind == "simavr" else SimActuator(game)
    try:
        cam = SimCamera(game, act, 118.0)
        rng = np.random.default_rng(7)
        for i in range(n):
            frame = cam.grab()
            out = ("left", "right")[i % 2]
            delay = 0.0 if i % 3 else float(rng.uniform(0, 2 * P.MIN_DELAY_S))
            act.fire(out, frame.counter + 1, delay, 0.0015)
            cam.grab()
            cam.grab()
        cam.grab()
        fired = [(r.frame, r.output, r.t_s - r.edge_s) for r in act.fired]
        status = act.status()
    finally:
        act.close()
    if kind == "simavr":
        assert status["counters"]["late_drops"] == 0 and status["unmatched"] == 0
    return fired


def test_delay_zero_fires_land_at_the_same_instants_in_sim_and_simavr():
    emu, sim = _delay_zero_run("simavr"), _delay_zero_run("sim")
    assert len(emu) == len(sim) == 24  # every fire reached the game through both
    assert [e[:2] for e in emu] == [s[:2] for s in sim]
    diff = np.array([e[2] - s[2] for e, s in zip(emu, sim, strict=True)])
    # Within the coupling tolerance, bar a rare "as soon as possible" fire held back by
    # another interrupt (counted by the firmware, asserted in the test above).
    assert np.mean(np.abs(diff) <= FIRE_TOLERANCE_S) >= 0.9, diff
    assert np.all(np.abs(diff) <= 50e-6), diff


def test_host_decodes_the_clamp_flag_and_the_status_layout():
    ack = P.decode_ack(bytes([0xB2, 1, 0, P.FIRE | 0x80, P.ACK_DELAY_CLAMPED]) + bytes(8))
    assert ack.ok and ack.delay_clamped and not ack.duplicate
    dup = P.decode_ack(bytes([0xB2, 1, 0, P.FIRE | 0x80, 0xC5]) + bytes(8))
    assert dup.status == 5 and dup.duplicate and dup.delay_clamped
    counters = list(range(1, len(P.STATUS_COUNTERS) + 1))
    body = struct.pack("<BHBBBH3II11H", 2, 0x0102, 1, 0, 0, 1000, 1, 2, 3, MIN, *counters)
    facts = P.decode_status(body)
    assert facts["protocol"] == P.PROTOCOL_VERSION and facts["firmware"] == "1.2"
    assert facts["min_delay_s"] == P.MIN_DELAY_S
    assert facts["counters"]["delay_clamped"] == 10 and facts["counters"]["asap_late"] == 11
    with pytest.raises(P.ProtocolError, match="expected 46: a protocol 1 firmware"):
        P.decode_status(body[:38])  # a firmware 1.0 status: upgrade the firmware


def test_host_constants_match_the_firmware_source():
    config = (Path(__file__).resolve().parents[1] / "firmware/src/config.h").read_text()
    found = re.search(r"#define MIN_DELAY_TICKS (\d+)u", config)
    assert found and int(found.group(1)) == P.MIN_DELAY_TICKS
    found = re.search(r"#define PROTO_VERSION (\d+)u", config)
    assert found and int(found.group(1)) == P.PROTOCOL_VERSION
    assert P.MIN_DELAY_S == P.MIN_DELAY_TICKS / P.TICKS_PER_S
