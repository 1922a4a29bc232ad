"""A simple scripted player: plunges the ball, then flips when the ball comes down onto a flipper.

It is the baseline that plays games for the ``simulate`` stage and the benchmark. It sees
what a camera would (ball position and velocity), holds buttons like a person does, and
draws its human-like variation (plunge strength, how long it holds a flip) from its own
generator, so that a seeded player plays the same game every time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.sim.events import Event
from pipeline.sim.game import SIDES, PinballGame
from pipeline.sim.realtime import run_headless

# A ball counts as resting on the plunger this close to its rest spot and this slow.
_PLUNGER_REACH = 0.02
_PLUNGER_STILL = 0.05  # m/s
# A ball slower than this lies still (on a flipper: cradled).
_BALL_STILL = 0.05  # m/s


@dataclass(frozen=True)
class Buttons:
    """Which buttons are held down: the whole of a player's action at one instant."""

    left: bool = False
    right: bool = False
    plunger: bool = False


@dataclass
class ScriptedPlayer:
    """Auto-plunge, then flip a flipper while the ball is close to it and moving down
    (or lying still on it).

    Call it with a game at every decision step (it is a :func:`run_headless` policy), or call
    :meth:`decide` to get the buttons it would hold without touching the game.
    """

    rng: np.random.Generator
    #: Extra distance beyond the bat's tip (and the ball's radius) at which it flips, m.
    reach_margin: float = 0.025
    #: Angle beyond the bat's swing, on either side, in which the ball counts as over it, deg.
    sweep_margin_deg: float = 25.0
    #: Range of a flip's hold time, s: a person holds a flip for a moment, not one frame.
    hold_s: tuple[float, float] = (0.10, 0.25)
    #: Pause after a flip before the same flipper flips again, s.
    cooldown_s: float = 0.10
    #: Range of the plunge strength, as a fraction of a full pull.
    plunge_strength: tuple[float, float] = (0.75, 1.0)

    def __post_init__(self) -> None:
        self._held_until = {side: -math.inf for side in SIDES}
        self._ready_at = {side: -math.inf for side in SIDES}
        self._pull_until: float | None = None
        self._pulling = False
        self._last_t = math.inf

    def decide(self, game: PinballGame) -> Buttons:
        """The buttons to hold now, given the game's state."""
        t = game.t
        if t < self._last_t:  # a new game restarted the clock: forget the old timers
            self.__post_init__()
        self._last_t = t
        x, y, vx, vy = game.ball_state()
        in_play = game.ball_in_play
        flips = {}
        for side in SIDES:
            if t < self._held_until[side]:
                flips[side] = True
                continue
            # Coming down, or lying still on the bat (a cradled ball is shot, not left).
            coming = vy < 0 or vx * vx + vy * vy < _BALL_STILL**2
            if in_play and t >= self._ready_at[side] and coming and self._over(game, side, x, y):
                hold = self.rng.uniform(*self.hold_s)
                self._held_until[side] = t + hold
                self._ready_at[side] = t + hold + self.cooldown_s
                flips[side] = True
            else:
                flips[side] = False
        return Buttons(flips["left"], flips["right"], self._plunger(game, t, x, y, vx, vy))

    def __call__(self, game: PinballGame) -> None:
        """Decide and work the game's controls."""
        buttons = self.decide(game)
        apply_buttons(game, buttons, self._pulling)
        self._pulling = buttons.plunger

    def _plunger(self, game: PinballGame, t: float, x, y, vx, vy) -> bool:
        if self._pull_until is not None:
            if t < self._pull_until:
                return True
            self._pull_until = None
            return False
        if not (game.game_running and game.ball_in_play):
            return False
        rx, ry = game.pf.plunger.ball_rest
        if math.hypot(x - rx, y - ry) < _PLUNGER_REACH and math.hypot(vx, vy) < _PLUNGER_STILL:
            strength = self.rng.uniform(*self.plunge_strength)
            self._pull_until = t + strength * game.pf.plunger.pull_s
            return True
        return False

    def _over(self, game: PinballGame, side: str, x: float, y: float) -> bool:
        """True when the ball is within the bat's reach and over its swing."""
        spec = game.pf.flippers[side]
        px, py = spec.pivot
        reach = spec.length + spec.tip_radius + game.pf.ball.radius + self.reach_margin
        dx, dy = x - px, y - py
        if dx * dx + dy * dy > reach * reach:
            return False
        mid = math.radians(0.5 * (spec.rest_deg + spec.up_deg))
        half = math.radians(0.5 * abs(spec.up_deg - spec.rest_deg) + self.sweep_margin_deg)
        off = math.atan2(dy, dx) - mid
        off = (off + math.pi) % (2 * math.pi) - math.pi
        return abs(off) <= half


def apply_buttons(game: PinballGame, buttons: Buttons, pulling: bool) -> None:
    """Work the game's controls to match ``buttons``; ``pulling`` is whether the plunger
    was held at the previous call (a release launches with the pulled distance)."""
    game.set_flippers(buttons.left, buttons.right)
    if buttons.plunger and not pulling:
        game.pull_plunger()
    elif pulling and not buttons.plunger:
        game.release_plunger()


@dataclass(frozen=True)
class GameTask:
    """One scripted game to play: which table, which seed, how long at most."""

    playfield: str
    seed: int
    game: int = 0  # index of the game within its playfield's batch
    max_seconds: float = 120.0
    decision_hz: float = 50.0
    dt: float | None = None  # physics step; None takes the playfield's


@dataclass
class GameResult:
    """What a scripted game produced: its full event log and its totals."""

    task: GameTask
    events: list[Event]
    score: int
    sim_s: float
    wall_s: float
    game_over: bool
    steps: int


def play_scripted_game(task: GameTask) -> GameResult:
    """Play one game of ``task.playfield`` with a :class:`ScriptedPlayer`, headless.

    The table and the player draw from separate streams of ``task.seed``, so the result
    depends on the task alone (this is what makes parallel runs reproducible).
    """
    game = PinballGame(task.playfield, seed=task.seed, dt=task.dt)
    player = ScriptedPlayer(np.random.default_rng([task.seed, 1]))
    game.start()
    run = run_headless(game, task.max_seconds, player, decision_hz=task.decision_hz)
    # start() cleared the log, so it holds this game's events and nothing else.
    return GameResult(
        task, list(game.events), game.score, run.sim_s, run.wall_s, game.game_over, run.steps
    )
