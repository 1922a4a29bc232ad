"""``rig play``: end to end in a subprocess, and its input path driven through pygame's queue."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from pipeline.playfield import PLAYFIELD_DIR  # noqa: E402
from pipeline.sim import PinballGame  # noqa: E402
from pipeline.sim.realtime import RealTimeRunner  # noqa: E402
from pipeline.sim.scripted import ScriptedPlayer  # noqa: E402
from rig import play  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SUMMARY = re.compile(
    r"^rig play: (?P<pf>\w+): (?P<t>[\d.]+) s simulated, score (?P<score>\d+), "
    r"(?P<events>\d+) events, (?P<games>\d+) games$",
    re.MULTILINE,
)


@pytest.mark.parametrize(
    "playfield",
    [
        "default",
        pytest.param(
            "wide_body",
            marks=pytest.mark.skipif(
                not (PLAYFIELD_DIR / "wide_body.yaml").exists(),
                reason="playfields/wide_body.yaml not written yet",
            ),
        ),
    ],
)
def test_rig_play_headless(playfield):
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    cmd = [sys.executable, "-m", "rig.cli", "play", "--headless", "--seconds", "3",
           "--playfield", playfield, "--seed", "5"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    m = SUMMARY.search(proc.stdout)
    assert m, proc.stdout
    assert m["pf"] == playfield
    assert float(m["t"]) == pytest.approx(3.0)
    # The autopilot started a game and plunged: there were events beyond the ball's serve.
    assert int(m["games"]) >= 1 and int(m["events"]) > 2


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def session(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pygame.display.init()
    pygame.font.init()
    game = PinballGame("default", seed=1)
    clock = FakeClock()
    runner = RealTimeRunner(game, clock=clock)
    screen = pygame.display.set_mode(play.TableView(game).size)
    s = play.PlaySession(game, runner, screen)
    s.clock = clock
    pygame.event.clear()
    s.frame()  # starts the runner's clock
    yield s
    pygame.quit()


def _key(kind, key):
    pygame.event.post(pygame.event.Event(kind, key=key, mod=0, unicode="", scancode=0))


def _run(s, seconds, frame=0.02):
    """Run ``seconds`` of frames of the fake clock (the runner caps a single long frame)."""
    n = max(1, round(seconds / frame))
    for _ in range(n):
        s.clock.t += seconds / n
        s.frame()


@pytest.mark.parametrize("key", [pygame.K_LSHIFT, pygame.K_z, pygame.K_LEFT])
def test_left_flipper_keys(session, key):
    g = session.game
    _key(pygame.KEYDOWN, key)
    _run(session, 0.1)
    assert g.flipper_up("left") and not g.flipper_up("right")
    _key(pygame.KEYUP, key)
    _run(session, 0.3)
    assert not g.flipper_up("left")


def test_right_flipper_key_and_rollover(session):
    g = session.game
    _key(pygame.KEYDOWN, pygame.K_RSHIFT)
    _key(pygame.KEYDOWN, pygame.K_SLASH)
    _key(pygame.KEYUP, pygame.K_RSHIFT)  # slash is still held: the flipper stays up
    _run(session, 0.1)
    assert g.flipper_up("right")
    _key(pygame.KEYUP, pygame.K_SLASH)
    _run(session, 0.3)
    assert not g.flipper_up("right")


def test_start_plunge_and_quit(session):
    g = session.game
    _key(pygame.KEYDOWN, pygame.K_RETURN)
    _run(session, 0.01)
    assert g.game_running and g.ball_number == 1
    _key(pygame.KEYDOWN, pygame.K_SPACE)
    _run(session, 0.5)
    assert session.pulled() == pytest.approx(0.5, abs=0.02)
    _key(pygame.KEYUP, pygame.K_SPACE)
    _run(session, 0.05)
    assert g.ball_state()[3] > 0.5  # launched up the shooter lane
    session.view.draw(session.screen, g, session.pulled(), session.hud())
    _key(pygame.KEYDOWN, pygame.K_ESCAPE)
    _run(session, 0.01)
    assert not session.running
    assert session.events >= 3 and "score" in session.summary()


def test_joystick_buttons_and_triggers(session):
    g = session.game
    pygame.event.post(pygame.event.Event(pygame.JOYBUTTONDOWN, button=4, joy=0, instance_id=0))
    _run(session, 0.1)
    assert g.flipper_up("left")
    pygame.event.post(pygame.event.Event(pygame.JOYBUTTONUP, button=4, joy=0, instance_id=0))
    pygame.event.post(
        pygame.event.Event(pygame.JOYAXISMOTION, axis=5, value=1.0, joy=0, instance_id=0)
    )
    _run(session, 0.3)
    assert not g.flipper_up("left") and g.flipper_up("right")


def test_autopilot_starts_and_plunges(session):
    session.autopilot = ScriptedPlayer(np.random.default_rng(0))
    g = session.game
    _run(session, 1.5, frame=0.015)
    assert session.games == 1 and g.game_running
    assert g.ball_state()[1] > g.pf.plunger.ball_rest[1] + 0.05 or g.ball_number > 1


# -- determinism: the game depends on the table and the seed alone ---------------------------

RIG = ROOT / ".venv" / "bin" / "rig"


def _play_summary(*flags: str) -> str:
    """The summary line of ``rig play --headless --seconds 20 --seed 1 FLAGS`` (the real
    entry point, in a subprocess)."""
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    cmd = [str(RIG), "play", "--headless", "--seconds", "20", "--seed", "1", *flags]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = SUMMARY.search(proc.stdout)
    assert m, proc.stdout
    return m.group(0)


@pytest.fixture(scope="module")
def seed_1_game() -> str:
    return _play_summary()


def test_the_same_seed_plays_the_same_game_twice(seed_1_game):
    assert _play_summary() == seed_1_game
    m = SUMMARY.search(seed_1_game)
    # The scripted player really played: a started game, flips and points.
    assert int(m["games"]) >= 1 and int(m["events"]) > 100 and int(m["score"]) > 0


def test_speed_100_plays_the_game_of_speed_1(seed_1_game):
    assert _play_summary("--speed", "100") == seed_1_game


def test_a_run_paced_to_the_wall_clock_plays_the_same_game(seed_1_game):
    assert _play_summary("--realtime", "--speed", "40") == seed_1_game  # 0.5 s of wall time


def _autoplayed_events(frame_s: float, seconds: float = 4.0) -> list[dict]:
    """The event log of a scripted game run in frames of ``frame_s`` wall seconds."""
    pygame.display.init()
    try:
        game = PinballGame("default", seed=3)
        clock = FakeClock()
        runner = RealTimeRunner(game, clock=clock, max_lag_s=1.0)
        pilot = ScriptedPlayer(np.random.default_rng(3))
        s = play.PlaySession(game, runner, None, autopilot=pilot)
        pygame.event.clear()
        while runner.sim_time < seconds - game.dt / 2:
            s.frame(limit_s=seconds - runner.sim_time)
            clock.t += frame_s
        return [e.as_dict() for e in game.events]
    finally:
        pygame.quit()


def test_the_autopilot_decides_on_simulated_time_whatever_the_frame_rate(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    smooth = _autoplayed_events(1 / 240)
    assert len(smooth) > 10
    assert _autoplayed_events(0.5) == smooth  # two frames a second: the same game
    assert _autoplayed_events(0.0137) == smooth  # frames that straddle decision instants


def test_a_headless_run_never_waits_for_the_wall_clock(monkeypatch, capsys):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")

    def no_clock(*_args):
        raise AssertionError("a headless run read or waited for the wall clock")

    monkeypatch.setattr(play.time, "perf_counter", no_clock)
    monkeypatch.setattr(play.pygame.time, "Clock", lambda: type("C", (), {"tick": no_clock})())
    args = argparse.Namespace(
        playfield="default", speed=1.0, seconds=2.0, headless=True, realtime=False, seed=1,
        autoplay=False,
    )  # fmt: skip
    assert play.run(args) == 0
    assert "2.000 s simulated" in capsys.readouterr().out
