"""``rig play``: play a simulated table by hand in a pygame window, in real time.

Keys: Left Shift / Z / Left = left flipper, Right Shift / slash / Right = right flipper,
Space / Down = plunger (hold to pull, release to launch), Enter / S = start a game,
R = reset the table, Esc / Q = quit. A game pad works too: buttons 4 and 5 (or the
triggers) are the flippers, button 0 the plunger, button 7 start.

The simulation runs in step with the wall clock (times ``--speed``) through
:class:`~pipeline.sim.realtime.RealTimeRunner`; the window only shows it. With ``--headless``
and ``--seconds`` a scripted player presses the keys, by posting key events into pygame's
queue, so an unattended run exercises the same input path as a person.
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

from pipeline.playfield import Playfield  # noqa: E402
from pipeline.sim import flipper  # noqa: E402
from pipeline.sim.game import SIDES, PinballGame  # noqa: E402
from pipeline.sim.realtime import RealTimeRunner  # noqa: E402
from pipeline.sim.scripted import Buttons, ScriptedPlayer  # noqa: E402

WINDOW_HEIGHT = 800
HUD_HEIGHT = 40  # status bar above the table
MARGIN = 0.012  # m of cabinet shown around the table's inner edges
FPS = 60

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

COLOURS = {
    "bg": (18, 22, 30), "cabinet": (40, 44, 56), "wall": (200, 200, 210), "ramp": (120, 170, 230),
    "sling": (230, 120, 60), "bumper": (230, 80, 120), "stand": (250, 220, 60),
    "ramp_entrance": (90, 210, 140), "flipper": (240, 240, 240), "ball": (210, 215, 225),
    "plunger": (170, 120, 70), "drain": (120, 40, 40), "region": (60, 80, 110),
    "text": (235, 235, 235), "dim": (150, 150, 160),
}  # fmt: skip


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
    """Draws a playfield, its flippers and ball into a pygame surface, 800 px tall."""

    def __init__(self, pf: Playfield, height: int = WINDOW_HEIGHT):
        tb = pf.table
        self.pf = pf
        self.x0, self.y1 = tb.x_min - MARGIN, tb.y_max + MARGIN
        span_y = tb.y_max - tb.y_min + 2 * MARGIN
        self.scale = (height - HUD_HEIGHT) / span_y  # px per m
        self.size = (int(round((tb.x_max - tb.x_min + 2 * MARGIN) * self.scale)), height)
        self.font = pygame.font.Font(None, 26)
        self.background = pygame.Surface(self.size)
        self._draw_table(self.background)
        self.outlines = {s: _bat_points(pf.flippers[s]) for s in SIDES}

    def px(self, x: float, y: float) -> tuple[int, int]:
        """Screen pixel of a playfield point (y up the playfield is up the screen)."""
        return (
            int(round((x - self.x0) * self.scale)),
            int(round(HUD_HEIGHT + (self.y1 - y) * self.scale)),
        )

    def width_px(self, metres: float) -> int:
        return max(1, int(round(metres * self.scale)))

    def _draw_table(self, surf: pygame.Surface) -> None:
        pf, c = self.pf, COLOURS
        surf.fill(c["bg"])
        tb = pf.table
        inner = pygame.Rect(self.px(tb.x_min, tb.y_max), (0, 0))
        inner.size = (self.width_px(tb.width), self.width_px(tb.length))
        pygame.draw.rect(surf, c["cabinet"], inner)
        for poly in pf.control_region.values():
            pygame.draw.polygon(surf, c["region"], [self.px(*p) for p in poly], 1)
        # Plunger lane: the channel the ball is launched up, and the drain line below play.
        bx, by = pf.plunger.ball_rest
        w = pf.plunger.lane_width
        lane = pygame.Rect(self.px(bx - w / 2, by + 0.05), (self.width_px(w), self.width_px(0.06)))
        pygame.draw.rect(surf, c["dim"], lane, 1)
        y = pf.drain.y
        for x in np.arange(tb.x_min, tb.x_max, 0.02):
            pygame.draw.line(surf, c["drain"], self.px(x, y), self.px(min(x + 0.01, tb.x_max), y))
        walls = [(w, c["wall"]) for w in pf.walls]
        walls += [(w, c["ramp"]) for r in pf.ramps.values() for w in r.walls]
        for wall, colour in walls:
            pts = [self.px(*p) for p in wall.points] + (
                [self.px(*wall.points[0])] if wall.closed else []
            )
            pygame.draw.lines(surf, colour, False, pts, self.width_px(wall.thickness))
        for s in pf.slingshots:
            pygame.draw.polygon(surf, c["sling"], [self.px(*p) for p in s.points])
            i, j = s.kick_edge
            pygame.draw.line(surf, c["text"], self.px(*s.points[i]), self.px(*s.points[j]), 3)
        for b in pf.bumpers:
            pygame.draw.circle(surf, c["bumper"], self.px(*b.center), self.width_px(b.radius))
            pygame.draw.circle(surf, c["text"], self.px(*b.center), self.width_px(b.radius), 2)
        for name, t in pf.targets.items():
            nx, ny = math.cos(math.radians(t.facing_deg)), math.sin(math.radians(t.facing_deg))
            ux, uy, h = -ny, nx, t.width / 2
            cx, cy = t.center
            a, b = self.px(cx - ux * h, cy - uy * h), self.px(cx + ux * h, cy + uy * h)
            pygame.draw.line(surf, c[t.kind], a, b, 5)
            label = self.font.render(name, True, c[t.kind])
            # The label sits behind the face, away from where the ball comes from.
            lx, ly = self.px(cx - nx * 0.03, cy - ny * 0.03)
            surf.blit(label, label.get_rect(center=(lx, ly)))

    def draw(self, surf: pygame.Surface, game: PinballGame, pulled: float, hud: str) -> None:
        """One frame: table, plunger at ``pulled`` (0..1), flippers, ball and status bar."""
        pf, c = self.pf, COLOURS
        surf.blit(self.background, (0, 0))
        bx, by = pf.plunger.ball_rest
        tip = by - pf.ball.radius - 0.004 - 0.03 * pulled
        w = pf.plunger.lane_width / 2 - 0.004
        pygame.draw.line(surf, c["plunger"], self.px(bx - w, tip), self.px(bx + w, tip), 6)
        pygame.draw.line(surf, c["plunger"], self.px(bx, tip), self.px(bx, tip - 0.04), 4)
        for side in SIDES:
            a = game.flipper_angle(side)
            ca, sa = math.cos(a), math.sin(a)
            px, py = pf.flippers[side].pivot
            pts = [
                self.px(px + ca * x - sa * y, py + sa * x + ca * y) for x, y in self.outlines[side]
            ]
            pygame.draw.polygon(surf, c["flipper"], pts)
        if game.ball_in_play:
            x, y, _, _ = game.ball_state()
            pygame.draw.circle(surf, c["ball"], self.px(x, y), self.width_px(pf.ball.radius))
        pygame.draw.rect(surf, c["bg"], pygame.Rect(0, 0, self.size[0], HUD_HEIGHT))
        surf.blit(self.font.render(hud, True, c["text"]), (8, 10))


def _bat_points(spec) -> list[tuple[float, float]]:
    """The bat's outline as a polygon in its own frame (pivot at origin, along +x)."""
    return flipper.bat_polygon(spec)


class PlaySession:
    """The play loop's state: the game, its real-time runner, the controls and the view.

    ``screen`` may be None to run without drawing. ``autopilot`` lets a scripted player
    press the keys (by posting key events), for unattended runs.
    """

    def __init__(
        self,
        game: PinballGame,
        runner: RealTimeRunner,
        screen: pygame.Surface | None = None,
        autopilot: ScriptedPlayer | None = None,
    ):
        self.game = game
        self.runner = runner
        self.screen = screen
        self.view = TableView(game.pf, screen.get_height()) if screen is not None else None
        self.controls = Controls()
        self.autopilot = autopilot
        self._auto = Buttons()
        self.running = True
        self.games = 0
        self.events = 0  # events over all games of the session
        self._seen = 0  # of the current game's log
        self._pull_t: float | None = None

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
        """One frame: inputs, physics for the wall time since the last frame, drawing."""
        if self.autopilot is not None:
            self._drive_autopilot()
        for event in pygame.event.get():
            if event.type in (pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED):
                _open_joysticks()
            self.handle(event)
        self.runner.tick(limit_s)
        self._count()
        if self.screen is not None:
            self.view.draw(self.screen, self.game, self.pulled(), self.hud())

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


def run(args: argparse.Namespace) -> int:
    """Entry point of ``rig play`` (see ``rig play --help``)."""
    if args.headless:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    pygame.display.init()
    pygame.font.init()
    pygame.joystick.init()
    try:
        game = PinballGame(args.playfield, seed=args.seed)
        runner = RealTimeRunner(game, speed=args.speed, clock=time.perf_counter)
        view_size = TableView(game.pf).size
        screen = pygame.display.set_mode(view_size)
        pygame.display.set_caption(f"pinball-lab: {game.pf.name}")
        autoplay = getattr(args, "autoplay", False) or (args.headless and args.seconds is not None)
        pilot = ScriptedPlayer(np.random.default_rng(args.seed)) if autoplay else None
        session = PlaySession(game, runner, screen, autopilot=pilot)
        _open_joysticks()
        clock = pygame.time.Clock()
        try:
            while session.running:
                left = None if args.seconds is None else args.seconds - runner.sim_time
                if left is not None and left < game.dt / 2:
                    break
                session.frame(limit_s=left)
                pygame.display.flip()
                clock.tick(FPS)
        except KeyboardInterrupt:
            pass
        print(session.summary(), flush=True)
    finally:
        pygame.quit()
    return 0
