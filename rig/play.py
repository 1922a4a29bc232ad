"""``rig play``: play a simulated table by hand in a pygame window, in real time.

Keys: Left Shift / Z / Left = left flipper, Right Shift / slash / Right = right flipper,
Space / Down = plunger (hold to pull, release to launch), Enter / S = start a game,
R = reset the table, Esc / Q = quit. A game pad works too: buttons 4 and 5 (or the
triggers) are the flippers, button 0 the plunger, button 7 start.

In a window the simulation runs in step with the wall clock (times ``--speed``) through
:class:`~pipeline.sim.realtime.RealTimeRunner`; the window only shows it. With ``--headless``
it runs as fast as the CPU allows (``--realtime`` paces it as a window does), and with
``--seconds`` a scripted player presses the keys, by posting key events into pygame's queue,
so an unattended run exercises the same input path as a person.

The scripted player decides on simulated time: every :data:`DECISION_HZ`-th of a simulated
second, wherever the frames fall, the physics stops at that instant, the player decides and
its key events are handled, then the physics runs on. The game therefore depends on the
table and ``--seed`` alone: any ``--speed``, paced or not, plays the same game.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import numpy as np  # noqa: E402
import pygame  # noqa: E402

from pipeline.sim.game import SIDES, PinballGame  # noqa: E402
from pipeline.sim.realtime import RealTimeRunner  # noqa: E402
from pipeline.sim.render import render_rgb, table_view  # noqa: E402
from pipeline.sim.scripted import Buttons, ScriptedPlayer  # noqa: E402
from rig.stop import note_saved  # noqa: E402

WINDOW_HEIGHT = 800
HUD_HEIGHT = 40  # status bar above the table
MARGIN = 0.012  # m of cabinet shown around the table's inner edges
FPS = 60
DECISION_HZ = 60  # the scripted player's decisions per simulated second

LEFT, RIGHT, PLUNGER, START, RESET, QUIT = "left", "right", "plunger", "start", "reset", "quit"
KEYS = {
    pygame.K_LSHIFT: LEFT, pygame.K_z: LEFT, pygame.K_LEFT: LEFT,
    pygame.K_RSHIFT: RIGHT, pygame.K_SLASH: RIGHT, pygame.K_RIGHT: RIGHT,
    pygame.K_SPACE: PLUNGER, pygame.K_DOWN: PLUNGER,
    pygame.K_RETURN: START, pygame.K_KP_ENTER: START, pygame.K_s: START,
    pygame.K_r: RESET,
    pygame.K_ESCAPE: QUIT, pygame.K_q: QUIT,
}  # fmt: skip
JOY_BUTTONS = {4: LEFT, 5: RIGHT, 0: PLUNGER, 7: START}
# Trigger axes of common pads (SDL's xpad mapping): -1 released, +1 fully pulled.
JOY_AXES = {2: LEFT, 5: RIGHT}
AXIS_PRESSED = 0.5
# The keys the scripted player "presses" in unattended runs.
AUTO_KEYS = {LEFT: pygame.K_LSHIFT, RIGHT: pygame.K_RSHIFT, PLUNGER: pygame.K_SPACE}

COLOURS = {"bg": (18, 22, 30), "text": (235, 235, 235), "plunger": (170, 120, 70)}


class Controls:
    """Turns key, button and axis events into held actions and one-shot commands.

    An action stays held while any of its inputs is held, so rolling from Left Shift to Z
    never drops the flipper.
    """

    def __init__(self) -> None:
        self._held: dict[str, set] = {LEFT: set(), RIGHT: set(), PLUNGER: set()}

    def held(self, action: str) -> bool:
        return bool(self._held[action])

    def handle(self, event) -> list[tuple[str, bool]]:
        """Feed one pygame event; returns ``(action, down)`` changes (commands: down only)."""
        source = action = None
        down = False
        if event.type in (pygame.KEYDOWN, pygame.KEYUP):
            action = KEYS.get(event.key)
            source = ("key", event.key)
            down = event.type == pygame.KEYDOWN
        elif event.type in (pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP):
            action = JOY_BUTTONS.get(event.button)
            source = ("button", getattr(event, "instance_id", 0), event.button)
            down = event.type == pygame.JOYBUTTONDOWN
        elif event.type == pygame.JOYAXISMOTION:
            action = JOY_AXES.get(event.axis)
            source = ("axis", getattr(event, "instance_id", 0), event.axis)
            down = event.value > AXIS_PRESSED
        elif event.type == pygame.QUIT:
            return [(QUIT, True)]
        if action is None:
            return []
        if action not in self._held:  # start, reset, quit act once, on the press
            return [(action, True)] if down else []
        inputs = self._held[action]
        before = bool(inputs)
        (inputs.add if down else inputs.discard)(source)
        return [(action, bool(inputs))] if bool(inputs) != before else []


class TableView:
    """Shows a game in a pygame window, 800 px tall: the table drawn by the simulator's own
    renderer (:func:`pipeline.sim.render.render_rgb`, the same pictures the Gymnasium env and
    the reports see), with target labels, the plunger's pull and a status bar on top."""

    def __init__(self, game: PinballGame, height: int = WINDOW_HEIGHT):
        tb = game.pf.table
        h = height - HUD_HEIGHT
        w = int(round(h * (tb.width + 2 * MARGIN) / (tb.length + 2 * MARGIN)))
        self.size = (w, height)
        self.table_size = (w, h)
        self.view = table_view(game, w, h)
        self.pf = game.pf
        self.font = pygame.font.Font(None, 26)
        self.table = pygame.Surface(self.table_size)

    def px(self, x: float, y: float) -> tuple[int, int]:
        """Window pixel of a playfield point (y up the playfield is up the screen)."""
        x0, x1, y0, y1 = self.view
        w, h = self.table_size
        return int((x - x0) / (x1 - x0) * w), HUD_HEIGHT + int((y1 - y) / (y1 - y0) * h)

    def draw(self, surf: pygame.Surface, game: PinballGame, pulled: float, hud: str) -> None:
        """One frame: table, flippers and ball, labels, plunger pull (0..1), status bar."""
        c = COLOURS
        img = render_rgb(game, *self.table_size)
        pygame.surfarray.blit_array(self.table, img.swapaxes(0, 1))
        surf.fill(c["bg"])
        surf.blit(self.table, (0, HUD_HEIGHT))
        for name, t in self.pf.targets.items():
            f = math.radians(t.facing_deg)
            # The label sits behind the face, away from where the ball comes from.
            label = self.font.render(name, True, c["text"])
            pos = self.px(t.center[0] - 0.03 * math.cos(f), t.center[1] - 0.03 * math.sin(f))
            surf.blit(label, label.get_rect(center=pos))
        if pulled > 0:
            bx, by = self.pf.plunger.ball_rest
            top, bottom = self.px(bx, by), self.px(bx, by - 0.06 * pulled)
            pygame.draw.line(surf, c["plunger"], top, bottom, 4)
        surf.blit(self.font.render(hud, True, c["text"]), (8, 10))


class PlaySession:
    """The play loop's state: the game, its real-time runner, the controls and the view.

    ``screen`` may be None to run without drawing. ``autopilot`` lets a scripted player
    press the keys (by posting key events), for unattended runs; it decides every
    ``1 / decision_hz`` simulated seconds (module docstring).
    """

    def __init__(
        self,
        game: PinballGame,
        runner: RealTimeRunner,
        screen: pygame.Surface | None = None,
        autopilot: ScriptedPlayer | None = None,
        decision_hz: float = DECISION_HZ,
    ):
        if not decision_hz > 0:
            raise ValueError(f"decision_hz must be > 0, got {decision_hz}")
        self.game = game
        self.runner = runner
        self.screen = screen
        self.view = TableView(game, screen.get_height()) if screen is not None else None
        self.controls = Controls()
        self.autopilot = autopilot
        self._auto = Buttons()
        self.running = True
        self.games = 0
        self.events = 0  # events over all games of the session
        self._seen = 0  # of the current game's log
        self._pull_t: float | None = None
        # Physics steps between two decisions of the scripted player (at least one).
        self.decision_steps = max(1, round(1.0 / (decision_hz * game.dt)))
        self._decided_at: int | None = None  # the runner's step count at the last decision

    # --- input --------------------------------------------------------------------------
    def handle(self, event) -> None:
        for action, down in self.controls.handle(event):
            self._act(action, down)

    def _act(self, action: str, down: bool) -> None:
        g = self.game
        if action == LEFT:
            (g.press if down else g.release)("left")
        elif action == RIGHT:
            (g.press if down else g.release)("right")
        elif action == PLUNGER:
            if down:
                g.pull_plunger()
                self._pull_t = g.t
            else:
                g.release_plunger()
                self._pull_t = None
        elif action == START:
            self._restart(g.start)
            self.games += 1
        elif action == RESET:
            self._restart(g.reset)
        elif action == QUIT:
            self.running = False

    def _restart(self, how: Callable[[], None]) -> None:
        # The game's log starts afresh: count what it holds first.
        self._count()
        how()
        self._seen = 0
        self._pull_t = None
        # Buttons still held stay held for the new game.
        for side in SIDES:
            if self.controls.held(side):
                self.game.press(side)
        if self.controls.held(PLUNGER):
            self.game.pull_plunger()
            self._pull_t = self.game.t

    def _drive_autopilot(self) -> None:
        """Post the key events the scripted player's choice of buttons calls for."""
        g = self.game
        if not g.game_running:
            self._post(pygame.KEYDOWN, pygame.K_RETURN)
            self._post(pygame.KEYUP, pygame.K_RETURN)
            return
        want = self.autopilot.decide(g)
        for action in (LEFT, RIGHT, PLUNGER):
            now, before = getattr(want, action), getattr(self._auto, action)
            if now != before:
                self._post(pygame.KEYDOWN if now else pygame.KEYUP, AUTO_KEYS[action])
        self._auto = want

    @staticmethod
    def _post(kind: int, key: int) -> None:
        pygame.event.post(pygame.event.Event(kind, key=key, mod=0, unicode="", scancode=0))

    # --- the loop -------------------------------------------------------------------------
    def frame(self, limit_s: float | None = None) -> None:
        """One frame: inputs, the physics the runner owes (the wall time since the last frame
        times its speed, at most ``limit_s``), drawing. With a scripted player the physics
        runs in slices that end at its decision instants, where it decides."""
        if self.autopilot is None:
            self._events()
            self.runner.tick(limit_s)
        else:
            self._autopilot_frame(limit_s)
        self._count()
        if self.screen is not None:
            self.view.draw(self.screen, self.game, self.pulled(), self.hud())

    def _events(self) -> None:
        for event in pygame.event.get():
            if event.type in (pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED):
                _open_joysticks()
            self.handle(event)

    def _autopilot_frame(self, limit_s: float | None) -> None:
        runner, dt = self.runner, self.game.dt
        start = runner.steps
        while self.running:
            if runner.steps % self.decision_steps == 0 and self._decided_at != runner.steps:
                # A decision instant of simulated time: the same instant at any speed.
                self._decided_at = runner.steps
                self._drive_autopilot()
            self._events()
            to_next = self.decision_steps - runner.steps % self.decision_steps
            budget = to_next * dt
            if limit_s is not None:
                budget = min(budget, limit_s - (runner.steps - start) * dt)
            before = runner.steps
            # Pays what the runner owes, up to the next decision instant; the rest of the
            # debt is carried to the next call (within this frame) or frame.
            runner.tick(max(budget, 0.0))
            if runner.steps == before:
                return

    def _count(self) -> None:
        self.events += len(self.game.events) - self._seen
        self._seen = len(self.game.events)

    def pulled(self) -> float:
        """How far the plunger is pulled back, 0..1."""
        if self._pull_t is None:
            return 0.0
        return min(1.0, (self.game.t - self._pull_t) / self.game.pf.plunger.pull_s)

    def hud(self) -> str:
        g = self.game
        if g.game_running:
            state = f"ball {g.ball_number}/{g.pf.rules.balls_per_game}"
        else:
            state = "GAME OVER - Enter" if g.game_over else "Enter to start"
        speed = f"  x{self.runner.speed:g}" if self.runner.speed != 1 else ""
        return f"{g.score:>8,d}   {state}{speed}"

    def summary(self) -> str:
        """The one line printed at exit."""
        return (
            f"rig play: {self.game.pf.name}: {self.runner.sim_time:.3f} s simulated, "
            f"score {self.game.score}, {self.events} events, {self.games} games"
        )


_joysticks: dict[int, pygame.joystick.JoystickType] = {}


def _open_joysticks() -> None:
    """Open every game pad plugged in; pygame only sends events for opened ones."""
    _joysticks.clear()
    for i in range(pygame.joystick.get_count()):
        js = pygame.joystick.Joystick(i)
        _joysticks[js.get_instance_id()] = js


class FrameClock:
    """The clock of an unpaced run: it moves one window frame (``1 / FPS`` s) per
    :meth:`step` and never waits, so the simulation runs as fast as the CPU allows."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def step(self) -> None:
        """One frame later."""
        self.t += 1.0 / FPS


def run(args: argparse.Namespace) -> int:
    """Entry point of ``rig play`` (see ``rig play --help``)."""
    if args.headless:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    # A window is paced to the wall clock (a person plays it); a headless run only when asked.
    paced = not args.headless or getattr(args, "realtime", False)
    pygame.display.init()  # pygame's event queue, which the scripted player's keys go through
    pygame.font.init()
    pygame.joystick.init()
    try:
        game = PinballGame(args.playfield, seed=args.seed)
        frames = None if paced else FrameClock()
        runner = RealTimeRunner(
            game, speed=args.speed, clock=time.perf_counter if frames is None else frames
        )
        view_size = TableView(game).size
        screen = pygame.display.set_mode(view_size)
        pygame.display.set_caption(f"pinball-lab: {game.pf.name}")
        autoplay = getattr(args, "autoplay", False) or (args.headless and args.seconds is not None)
        pilot = ScriptedPlayer(np.random.default_rng(args.seed)) if autoplay else None
        # Headless, nobody sees the frames: drawing them would only slow the run down.
        session = PlaySession(game, runner, None if args.headless else screen, autopilot=pilot)
        _open_joysticks()
        clock = pygame.time.Clock()
        try:
            while session.running:
                left = None if args.seconds is None else args.seconds - runner.sim_time
                if left is not None and left < game.dt / 2:
                    break
                session.frame(limit_s=left)
                if frames is not None:
                    frames.step()
                    continue
                pygame.display.flip()
                clock.tick(FPS)
        except KeyboardInterrupt as stop:
            # One line for the stop (rig.cli): the game so far; a play session saves nothing.
            note_saved(stop, f"{session.summary().removeprefix('rig play: ')}; nothing was saved")
            raise
        print(session.summary(), flush=True)
    finally:
        pygame.quit()
    return 0
