"""The rolling-shot scenario: every start brings the ball onto the left flipper; the sweep
controller fires where it is told to; shots end with a reason."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.control.mpc import in_polygon
from pipeline.control.sweep import SweepController, along_bat, sweep_positions
from pipeline.playfield import load_playfield
from pipeline.shots.scenario import END_REASONS, ScenarioParams, ShotEnd, start_shot
from pipeline.shots.schema import STARTS
from pipeline.sim.game import PinballGame
from rig.actuators.sim import SimActuator
from rig.cameras.sim import SimCamera
from rig.loop import RigLoop, run_lockstep
from rig.perception import TruthNoisePerception
from rig.session import SimRig

PF = load_playfield("default")
REGION = PF.control_region["left"]


@pytest.mark.parametrize("start", STARTS)
def test_each_start_reaches_the_left_flippers_control_region(start):
    game = PinballGame(PF, seed=4)
    start_shot(game, start)
    inside = []
    for _ in range(400):  # 4 s
        game.advance(0.01)
        x, y, _, _ = game.ball_state()
        if game.ball_in_play and in_polygon(x, y, REGION):
            inside.append(along_bat(PF, (x, y)))
    assert len(inside) >= 5, f"{start}: the ball never rolled over the left flipper"
    # ... and it rolls along the bat, from near the pivot out towards the tip
    assert min(inside) < 0.02 and max(inside) > 0.06


def test_a_cradled_start_lets_the_flipper_down():
    game = PinballGame(PF, seed=1)
    start_shot(game, "cradled")
    game.advance(0.1)
    assert not game.bats["left"].pressed and not game.flipper_up("left")


def test_drop_spread_is_seeded():
    a, b = PinballGame(PF, seed=3), PinballGame(PF, seed=3)
    assert start_shot(a, "ramp_upper") == start_shot(b, "ramp_upper")
    c = PinballGame(PF, seed=5)
    assert start_shot(c, "ramp_upper") != start_shot(a, "ramp_upper")
    with pytest.raises(ValueError, match="ramp_middle"):
        start_shot(a, "ramp_top")


def test_sweep_positions_put_one_shot_in_each_stratum():
    pos = sweep_positions(40, 0.0, 0.08, np.random.default_rng(1))
    strata = np.floor(pos / 0.002).astype(int)
    assert sorted(strata) == list(range(40))
    assert not np.all(np.diff(pos) > 0)  # not in order along the bat


@pytest.mark.parametrize("start, target", [("ramp_middle", 0.03), ("ramp_lower", 0.05)])
def test_the_sweep_controller_fires_when_the_ball_reaches_its_target(profile, start, target):
    game = PinballGame(PF, seed=7)
    start_shot(game, start)
    act = SimActuator(game, seed=7)
    # 125 Hz (8 ms: whole physics steps) and a responsive filter (sigma_a 0.5, gate 5), so
    # that this checks the controller's own timing. The profile's stiff filter (sigma_a
    # 0.005) keeps a velocity that lags the ball's on the bat: it flips 4-5 mm early.
    kalman = profile.kalman.model_copy(update={"sigma_a": 0.5, "gate": 5.0})
    fast = profile.model_copy(update={"camera_hz": 125.0, "kalman": kalman})
    cam = SimCamera(game, act, fast.camera_hz)
    ctl = SweepController(PF, target, hold_s=fast.hold_s, lead_frames=fast.lead_frames)
    loop = RigLoop(TruthNoisePerception(0.0, 7), ctl, act, fast)
    truth = []

    def stop(rec):
        x, y, vx, vy = game.ball_state()
        truth.append((game.t, x, y, vx, vy))
        return "fired" if act.fired and game.t > act.fired[0].t_s + 0.001 else None

    assert run_lockstep(loop, cam, stop, max_frames=600) == "fired"
    (rec,) = [r for r in loop.records if r.fire]
    assert rec.reason == "on_target" and 0 <= rec.delay_s < cam.period_s
    # Where the ball was at the fire instant (the frame just before it, carried forward).
    t_fire = act.fired[0].t_s
    t, x, y, vx, vy = [s for s in truth if s[0] <= t_fire][-1]
    at_fire = along_bat(PF, (x + vx * (t_fire - t), y + vy * (t_fire - t)))
    assert at_fire == pytest.approx(target, abs=0.003)


def test_shots_end_with_a_reason(profile):
    ctl = SweepController(PF, 0.04, hold_s=profile.hold_s, lead_frames=profile.lead_frames)
    fired = SimRig(PF, profile).shot("ramp_upper", ctl, seed=2)
    assert fired.fire is not None and fired.end in END_REASONS
    flip = fired.fire.t_s
    after = profile.after_flip_s
    assert fired.end != "launch_over" or fired.records[-1].t >= flip + after - 1e-9
    pressed = [e for e in fired.events if e.kind == "flipper" and e.detail == "pressed"]
    assert len(pressed) == 1 and pressed[0].t <= flip < pressed[0].t + 0.001
    short = profile.model_copy(update={"timeout_s": 1.0})
    never = SimRig(PF, short).shot("ramp_upper", None, seed=2)
    assert never.fire is None and never.end in ("timeout", "drain")


def test_shot_end_counts_a_drain():
    game = PinballGame(PF, seed=1)
    game.place_ball((0.075, -0.08))  # between the flippers, falling to the drain
    end = ShotEnd(game, ScenarioParams(timeout_s=5.0))
    for _ in range(300):
        game.advance(0.01)
        why = end.reason(game.t, True)
        if why:
            break
    assert why == "drain"
