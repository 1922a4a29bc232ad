"""The real-time runner against a fake clock, the headless runner and the scripted player."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.sim import PinballGame
from pipeline.sim import events as ev
from pipeline.sim.realtime import RealTimeRunner, run_headless
from pipeline.sim.scripted import GameTask, ScriptedPlayer, play_scripted_game


class FakeClock:
    """A clock that moves only when the test moves it."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


@pytest.fixture(scope="module")
def game() -> PinballGame:
    return PinballGame("default", seed=3)


def test_first_tick_only_starts_the_clock(game):
    clock = FakeClock()
    runner = RealTimeRunner(game, clock=clock)
    t0 = game.t
    assert runner.tick() == []
    assert game.t == t0 and runner.steps == 0


def test_tick_advances_whole_steps_and_carries_the_rest(game):
    clock = FakeClock()
    runner = RealTimeRunner(game, clock=clock)
    runner.tick()
    steps0 = game.steps
    clock.advance(0.0025)  # 2.5 steps of 1 ms
    runner.tick()
    assert runner.steps == 2 and game.steps - steps0 == 2
    clock.advance(0.0025)  # the half step left over makes this tick 3 steps
    runner.tick()
    assert runner.steps == 5
    # Over many jittery ticks the simulation keeps in step with the clock.
    frames = np.random.default_rng(0).uniform(0.001, 0.03, 200)
    for dt in frames:
        clock.advance(dt)
        runner.tick()
    assert abs(runner.sim_time - (0.005 + frames.sum())) < game.dt


def test_speed_scales_time(game):
    clock = FakeClock()
    runner = RealTimeRunner(game, speed=4.0, clock=clock)
    runner.tick()
    clock.advance(0.05)
    runner.tick()
    assert runner.steps == 200


def test_a_stall_is_capped_not_simulated(game):
    clock = FakeClock()
    runner = RealTimeRunner(game, clock=clock, max_lag_s=0.1)
    runner.tick()
    clock.advance(5.0)
    runner.tick()
    assert runner.steps == 100
    assert runner.dropped_s == pytest.approx(4.9)


def test_limit_and_sync(game):
    clock = FakeClock()
    runner = RealTimeRunner(game, clock=clock)
    runner.tick()
    clock.advance(0.05)
    runner.tick(limit_s=0.01)
    assert runner.steps == 10
    clock.advance(0.2)  # a pause: sync() forgives it
    runner.sync()
    clock.advance(0.003)
    runner.tick()
    assert runner.steps == 13


def test_run_headless_counts_and_stops():
    g = PinballGame("default", seed=1)
    g.start()
    ticks = iter(range(10_000))
    run = run_headless(g, 0.5, policy=None, decision_hz=50, clock=lambda: float(next(ticks)))
    assert run.steps == 500 and run.sim_s == pytest.approx(0.5)
    assert run.wall_s == 1.0  # two readings of the fake clock
    assert run.decisions == 0


def test_scripted_player_plunges_and_flips():
    g = PinballGame("default", seed=2)
    player = ScriptedPlayer(np.random.default_rng(2))
    g.start()
    run = run_headless(g, 3.0, player)
    kinds = [(e.kind, e.detail) for e in run.events]
    assert (ev.PLUNGER, "pull") in kinds and (ev.PLUNGER, "release") in kinds
    # A ball dropped onto the left flipper's ramp comes down onto it: the player must flip.
    g.reset(2)
    g.drop("left.upper")
    run = run_headless(g, 2.0, player, stop_on_game_over=False)
    assert any(e.kind == ev.FLIPPER and e.detail == "pressed" for e in run.events)


def test_scripted_games_repeat_exactly():
    task = GameTask("default", seed=11, max_seconds=8.0)
    a, b = play_scripted_game(task), play_scripted_game(task)
    assert a.events == b.events and a.score == b.score and a.steps == b.steps
