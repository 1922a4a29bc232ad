"""The closed loop through the emulated firmware (issue 5, item 5): the simulated camera's
frame instants pulse the firmware's ICP1 in simavr and its output pins press the simulated
flippers, under the same rig loop as the simulated actuator.

(a) fire instants in the game against the commanded sync edge + delay, within one Timer1
    tick plus the documented coupling quantum, and the same instants as the simulated
    actuator's; close releases and shuts the emulator down; the factory's specs;
(b) the MPC, with a controller bundle trained on a small dataset collected by the rig's
    collection session and labelled by the label stage's code under the project's loop
    profile, aims at target A through the emulated firmware: same decisions and fire
    instants as through the simulated actuator (delay-0 decisions included: both fire those
    at the firmware's minimum delay), same aim errors, and it hits;
(c) ``rig control --camera sim --actuator simavr --target A`` with that bundle hits target A
    (a loop that is not the bundle's, e.g. another camera rate or Kalman filter, misses it
    every time: issue 19).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from pipeline.playfield import load_playfield
from pipeline.sim.game import PinballGame
from rig.actuators.base import ActuatorError
from rig.actuators.emulated import COUPLING_QUANTUM_S, FIRE_TOLERANCE_S, EmulatedActuator
from rig.actuators.emulated_bench import fire_errors_ticks, fire_schedule
from rig.actuators.factory import make_actuator
from rig.actuators.sim import TICK_S, SimActuator
from rig.actuators.simavr import CPU_HZ
from rig.cameras.sim import SimCamera
from rig.protocol import MIN_DELAY_S
from rig.session import SimRig

PF = load_playfield("default")
START = "ramp_middle"


pytestmark = pytest.mark.usefixtures("firmware")  # tests/conftest.py


# --- (a) timing, release, factory ------------------------------------------------------------
def test_fire_instants_in_the_game_within_a_tick_of_the_command():
    emu, commands, status = fire_schedule("simavr", n_fires=90, seed=4)
    sim, _, _ = fire_schedule("sim", n_fires=90, seed=4)
    assert status["counters"]["late_drops"] == 0 and status["unmatched"] == 0
    # Every command reached the game once, matched to its own frame and delay.
    assert [(r.frame, r.output, r.delay_s) for r in emu] == commands
    assert [(r.frame, r.output, r.delay_s) for r in sim] == commands
    tol_ticks = FIRE_TOLERANCE_S / TICK_S
    assert tol_ticks == pytest.approx(1 + (COUPLING_QUANTUM_S + 0.5 / CPU_HZ) / TICK_S)
    err = fire_errors_ticks(emu)
    assert np.all(np.abs(err) <= tol_ticks), err[np.abs(err) > tol_ticks]
    assert np.all(np.abs(fire_errors_ticks(sim)) < 1e-6)  # exact ticks without jitter
    diff = np.array([(a.t_s - b.t_s) for a, b in zip(emu, sim, strict=True)])
    assert np.all(np.abs(diff) <= FIRE_TOLERANCE_S)


def test_close_releases_the_game_and_stops_the_emulator():
    game = PinballGame(PF, seed=1)
    act = EmulatedActuator(game, build=False)
    cam = SimCamera(game, act, 100.0)
    cam.grab()
    act.fire("left", cam.counter, 2e-3, 5.0)
    for _ in range(3):
        cam.grab()
    assert game.bats["left"].pressed and act.fired[0].frame == 1
    assert act.status()["pressed"] == ["left"]
    act.close()
    assert not game.bats["left"].pressed
    assert act.mcu.harness._proc.poll() is not None  # the emulator is gone
    act.close()  # twice is fine
    with pytest.raises(ActuatorError, match="closed"):
        act.fire("left", cam.counter, 1e-3, 0.1)


def test_press_and_release_through_the_firmware():
    game = PinballGame(PF, seed=1)
    with EmulatedActuator(game, build=False) as act:
        cam = SimCamera(game, act, 100.0)
        cam.grab()
        act.press("left")  # held until released
        act.press("right", 0.015)
        t_call = game.t
        cam.grab()  # 10 ms later: the firmware drove both pins after the link's latency
        assert game.bats["left"].pressed and game.bats["right"].pressed
        assert [r.frame for r in act.fired] == [None, None]
        assert all(t_call < r.t_s < t_call + 2e-3 for r in act.fired)
        cam.grab()
        assert not game.bats["right"].pressed  # its 15 ms are over
        act.release("left")
        assert game.bats["left"].pressed  # the pin falls after the command's latency
        cam.grab()
        assert not game.bats["left"].pressed
        assert act.status()["pressed"] == []


def test_refusals_are_actuator_errors_the_loop_understands():
    game = PinballGame(PF, seed=1)
    with EmulatedActuator(game, build=False) as act:
        with pytest.raises(ActuatorError, match="before any sync edge"):
            act.fire("left", 0, 1e-3, 0.1)
        cam = SimCamera(game, act, 100.0)
        for _ in range(3):
            cam.grab()
        with pytest.raises(ActuatorError, match="unknown output"):
            act.fire("middle", cam.counter, 1e-3, 0.1)
        with pytest.raises(ActuatorError, match="late"):  # the firmware's own refusal
            act.fire("left", cam.counter - 2, 1e-3, 0.1)
        assert act.refused == 1


def test_factory_specs():
    game = PinballGame(PF, seed=1)
    assert type(make_actuator("sim", game)) is SimActuator
    with make_actuator("simavr", game) as act:
        assert isinstance(act, EmulatedActuator) and act.game is game
    with pytest.raises(ActuatorError, match="needs the simulator"):
        make_actuator("simavr")
    with pytest.raises(ActuatorError, match="real machine"):
        make_actuator("serial:/dev/ttyUSB0", game)
    with pytest.raises(ValueError, match="sim, simavr, serial:PORT"):
        make_actuator("simavr:3", game)


# --- (b) the closed loop with the MPC ----------------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory, profile):
    """A polynomial TPE fitted on 40 sweep shots from START collected by the rig's collection
    session and labelled by the label stage's code, under the project's loop profile (the
    thesis' collection, 5.1.2, on tiny params), saved as a controller bundle with it."""
    from pipeline.models.bundle import ControllerBundle, playfield_digest
    from pipeline.models.polynomial import PolynomialPredictor
    from pipeline.shots.labels import arrays, label_shots, labelled
    from rig.session import CollectPlan, collect_shot, collect_tasks

    rig = SimRig(PF, profile)
    tasks = collect_tasks(CollectPlan(0, (START,), 40, 0, (0.0, 0.07)))
    outs = [collect_shot(rig, task) for task in tasks]
    shots = pd.DataFrame([o["row"] for o in outs])
    tracks = pd.concat([pd.DataFrame(o["tracks"]) for o in outs], ignore_index=True)
    labels, _, _ = label_shots(shots, tracks, PF, profile)
    Z, Y = arrays(labelled(labels))
    assert len(Z) >= 30
    model = PolynomialPredictor(degree=2).fit(Z, Y)
    path = tmp_path_factory.mktemp("tpe") / "tpe.npz"
    bundle = ControllerBundle(
        "tpe", model, profile, "default", playfield_digest(PF), {"train_shots": len(Z)}
    )
    bundle.save(path)
    return model, path


def _aim(model, profile, actuator: str, mode: str, seed: int):
    from pipeline.control.evaluation import judge_shot
    from rig.session import mpc_for

    # No wall-clock deadline (mpc_for's default): the two runs must make the same
    # decisions on a busy machine.
    shot = SimRig(PF, profile, actuator).shot(START, mpc_for(model, "A", PF, profile, mode), seed)
    decision = next(((r.fire_frame, r.delay_s) for r in shot.records if r.fired), None)
    fire = shot.fire
    t, d = (fire.t_s, fire.delay_s) if fire is not None else (math.nan, math.nan)
    return shot, decision, judge_shot(shot.records, t, d, PF, profile.judging, "A", shot.events)


@pytest.mark.slow
def test_mpc_aims_through_the_emulated_firmware_as_through_the_simulated_actuator(trained, profile):
    model, _ = trained
    exact = profile.model_copy(update={"actuator_jitter_s": 0.0})
    compared = hits = zero = 0
    # A-SAC fires at its sub-frame instant; SAC only at frame edges ("fire at the next edge",
    # delay 0): both backends fire those at edge + the firmware's minimum delay.
    cases = [("asac", s) for s in (50, 52, 55, 57)] + [("sac", s) for s in (1, 5)]
    for mode, seed in cases:
        emu, d_emu, r_emu = _aim(model, exact, "simavr", mode, seed)
        sim, d_sim, r_sim = _aim(model, exact, "sim", mode, seed)
        assert d_emu == d_sim is not None  # the same decision on the same frames
        assert emu.summary["clock"]["slips"] == 0
        assert abs(emu.summary["clock"]["drift_ppm"]) < 1.0  # the emulator's crystal is exact
        zero += d_sim[1] < MIN_DELAY_S
        f_emu, f_sim = emu.fire, sim.fire
        assert f_emu is not None and (f_emu.frame, f_emu.delay_s) == (f_sim.frame, f_sim.delay_s)
        want = f_emu.edge_s + max(f_emu.delay_s, MIN_DELAY_S)
        assert abs(f_emu.t_s - want) <= FIRE_TOLERANCE_S
        assert abs(f_emu.t_s - f_sim.t_s) <= FIRE_TOLERANCE_S
        e_emu, e_sim = r_emu["error_in"], r_sim["error_in"]
        assert math.isfinite(e_emu) and math.isfinite(e_sim)
        assert abs(e_emu - e_sim) * 0.0254 < 0.002  # m: a sub-microsecond fire shift moves no shot
        compared += 1
        hits += mode == "asac" and r_emu["hit"]
    assert compared == len(cases) and zero >= 2
    # The bundle's own loop aims: every A-SAC shot through the firmware hits target A.
    assert hits == 4, f"target A through the emulated firmware: {hits} A-SAC hits of 4"


# --- (c) the command ---------------------------------------------------------------------------
@pytest.mark.slow
def test_rig_control_through_the_emulated_firmware_hits(trained, capsys):
    from rig.cli import main

    _, path = trained
    argv = ["control", "--camera", "sim", "--actuator", "simavr", "--target", "A"]
    argv += ["--shots", "6", "--starts", START, "--predictor", str(path), "--seed", "50"]
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    m = re.search(r"rig control: target A, 6 shots, (\d+) fired, (\d+) hits", out)
    assert m, out
    assert int(m.group(1)) == out.count(" flip at ") == 6
    assert int(m.group(2)) == out.count(", hit")
    # The command drives the bundle with the loop it was trained under: it hits (issue 19:
    # the command's own rate and Kalman filter made 0 hits of 10 with a 100% model).
    assert int(m.group(2)) >= 5, out
