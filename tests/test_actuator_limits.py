"""One source for the actuator's limits: firmware/src/config.h (rig/limits.py). The simulated
actuator, the firmware in simavr and `rig status` must agree with it; each test here fails
if one of them diverges (a number hard-coded again, a firmware literal, a stale build)."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
from pathlib import Path

import pytest

from pipeline.playfield import load_playfield
from pipeline.sim.game import PinballGame
from rig import protocol as P
from rig.actuators import serial as serial_actuator
from rig.actuators.base import OUTPUTS, ActuatorError
from rig.actuators.sim import SimActuator
from rig.limits import (
    CONFIG_H,
    FIRMWARE,
    REPORTED,
    LimitsError,
    firmware_limits,
    limits_from_text,
    parse_defines,
)

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / ".venv" / "bin" / "rig"


def _game() -> PinballGame:
    return PinballGame(load_playfield("default"), seed=1)


def test_defines_are_read_as_the_compiler_reads_them():
    text = """
    #define A 2000000UL /* ticks */
    #define B (10UL * A)   // an expression of an earlier name
    #define HEX 0x0102u
    #ifndef C
    #define C 80u
    #endif
    #define F(x) ((x) + 1)
    #define GUARD
    #define TEXT "not a number"
    """
    assert parse_defines(text) == {"A": 2_000_000, "B": 20_000_000, "HEX": 0x102, "C": 80}


def test_config_h_gives_every_limit_in_seconds():
    lim = firmware_limits(CONFIG_H)
    assert lim == FIRMWARE
    assert lim.outputs == OUTPUTS
    assert lim.max_hold_s["left"] == lim.max_hold_s["right"] > lim.max_hold_s["start"] > 0
    assert 0 < lim.min_hold_s < lim.max_hold_s["start"] <= lim.max_max_hold_s
    assert lim.min_heartbeat_timeout_s <= lim.heartbeat_timeout_s <= lim.max_heartbeat_timeout_s
    assert lim.min_delay_s == lim.min_delay_ticks / lim.ticks_per_s


def test_a_config_h_without_a_limit_is_refused_by_name():
    text = CONFIG_H.read_text().replace("#define DEFAULT_HB_TIMEOUT_MS", "#define HB_GONE")
    with pytest.raises(LimitsError, match="DEFAULT_HB_TIMEOUT_MS"):
        limits_from_text(text, "broken.h")


def test_the_host_protocol_takes_its_numbers_from_config_h():
    assert P.TICKS_PER_S == FIRMWARE.ticks_per_s
    assert P.PROTOCOL_VERSION == FIRMWARE.protocol_version
    assert P.MIN_DELAY_TICKS == FIRMWARE.min_delay_ticks
    assert tuple(sorted(P.OUTPUT_INDEX, key=P.OUTPUT_INDEX.get)) == FIRMWARE.outputs
    assert serial_actuator.MIN_HOLD_S == FIRMWARE.min_hold_s


def test_every_host_pings_well_inside_the_firmwares_silence_timeout():
    from rig.actuators.emulated import EmulatedActuator
    from rig.actuators.simavr import SimavrActuator

    for backend in (serial_actuator.SerialActuator, SimavrActuator, EmulatedActuator):
        default = inspect.signature(backend.__init__).parameters["heartbeat_s"].default
        # Two pings per timeout at least: one lost ping must not release the coils.
        assert 0 < default <= FIRMWARE.heartbeat_timeout_s / 2, backend


def test_the_sim_actuator_reports_the_limits_of_config_h():
    status = SimActuator(_game()).status()
    assert {k: status[k] for k in REPORTED} == FIRMWARE.reported()


def test_the_sim_actuator_follows_a_changed_config_h():
    text = CONFIG_H.read_text().replace(
        "DEFAULT_MAX_HOLD_FLIPPER (10UL * TICKS_PER_S)",
        "DEFAULT_MAX_HOLD_FLIPPER (3UL * TICKS_PER_S)",
    )
    limits = limits_from_text(text)
    assert limits.max_hold_s == {"left": 3.0, "right": 3.0, "start": FIRMWARE.max_hold_s["start"]}
    act = SimActuator(_game(), limits=limits)
    assert act.status()["max_hold_s"]["left"] == 3.0


def test_the_sim_actuator_refuses_what_the_firmware_refuses():
    act = SimActuator(_game())
    act.sync(1, 0.01)
    with pytest.raises(ActuatorError, match="hold_s"):
        act.fire("left", 1, 0.001, FIRMWARE.max_max_hold_s * 2)
    with pytest.raises(ActuatorError, match="hold_s"):
        act.fire("left", 1, 0.001, FIRMWARE.min_hold_s / 2)
    with pytest.raises(ActuatorError, match="too far"):
        act.fire("left", 1, FIRMWARE.max_delay_s * 1.5, 0.01)
    with pytest.raises(ActuatorError, match="too far"):
        act.fire("left", 2 + FIRMWARE.max_frames_ahead, 0.001, 0.01)


def _open(kind: str, game: PinballGame):
    if kind == "simavr":
        from rig.actuators.emulated import EmulatedActuator

        return EmulatedActuator(game, build=False)
    return SimActuator(game)


@pytest.mark.parametrize("kind", ["sim", "simavr"])
def test_a_hold_past_the_longest_press_is_cut_to_it_by_every_backend(kind, request):
    if kind == "simavr":
        request.getfixturevalue("firmware")  # tests/conftest.py: built once
    game = _game()
    flipper, start = FIRMWARE.max_hold_s["left"], FIRMWARE.max_hold_s["start"]
    with _open(kind, game) as act:
        act.sync(1, 0.01)
        act.fire("left", 1, 0.001, flipper + 2.0)  # fires at 11 ms
        act.press("right")  # no hold: the longest press, as the firmware's HOLD
        act.press("start", start + 1.0)
        t0 = game.t
        act.advance_to(t0 + start - 0.05)
        assert game._pull_start is not None
        act.advance_to(t0 + start + 0.05)
        assert game._pull_start is None  # released at the start button's longest press
        act.advance_to(0.011 + flipper - 0.05)
        assert game.bats["left"].pressed and game.bats["right"].pressed
        act.advance_to(0.011 + flipper + 0.05)
        assert not game.bats["left"].pressed and not game.bats["right"].pressed
        status = act.status()
    clamped = status["counters"]["clamped"] if kind == "simavr" else status["clamped"]
    assert clamped == 2  # the fire and the start press; the plain press asked for no hold
    assert {k: status[k] for k in REPORTED} == FIRMWARE.reported()


def _rig_status(actuator: str) -> tuple[dict, list[str]]:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    run = [str(RIG), "status", "--actuator", actuator]
    as_json = subprocess.run([*run, "--json"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert as_json.returncode == 0, as_json.stderr
    assert as_json.stderr == ""  # no "reports ..., config.h ..." mismatch line
    text = subprocess.run(run, capture_output=True, text=True, env=env, cwd=ROOT)
    assert text.returncode == 0, text.stderr
    lines = text.stdout.splitlines()
    at = lines.index("  limits (firmware/src/config.h)")
    return json.loads(as_json.stdout), lines[at : at + 1 + len(REPORTED)]


@pytest.mark.usefixtures("firmware")
def test_rig_status_shows_the_same_limits_for_every_backend():
    sim, sim_lines = _rig_status("sim")
    avr, avr_lines = _rig_status("simavr")
    assert {k: sim[k] for k in REPORTED} == {k: avr[k] for k in REPORTED} == FIRMWARE.reported()
    assert sim_lines == avr_lines
    holds = ", ".join(f"{k} {v:g} s" for k, v in FIRMWARE.max_hold_s.items())
    assert "max_hold_s" in sim_lines[2] and sim_lines[2].endswith(holds)
