"""The game: a playfield's physics, its rules and the controls a player or an agent uses.

Everything that happens is an :class:`~pipeline.sim.events.Event` with its simulation time.
The clock only moves in :meth:`PinballGame.advance`, in whole physics steps of ``dt``;
substeps are added under the hood when the ball is fast or a flipper swings, so that no
shape is crossed within one substep (pymunk has no swept collision detection).

Same playfield, same seed and same sequence of calls give the same game, bit for bit.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp

from pipeline.playfield import Playfield, load_playfield
from pipeline.sim import events as ev
from pipeline.sim import kernel
from pipeline.sim.ball import BallBody
from pipeline.sim.events import Event
from pipeline.sim.flipper import FlipperBat
from pipeline.sim.table import DRAIN, FLIPPER, GATE, KICKER, RAMP, RAMP_EXIT, TARGET, build_table

SIDES = ("left", "right")
# A kicker fires only when the ball presses its rubber at least this fast (switch closure).
_KICK_MIN_SPEED = 0.05
# A stand target registers a hit at this approach speed, once per cooldown (switch bounce).
_HIT_MIN_SPEED = 0.05
_HIT_COOLDOWN = 0.1
# A press counts as hitting the ball when the ball is this close to the bat.
_TOUCH = 0.002
# A ball counts as resting on the plunger when it is this close to its rest spot.
_PLUNGER_REACH = 0.02
# Steps run in C between two looks from Python (drains, ramps, substep sizing): 20 ms,
# one decision period at the default 50 Hz.
_CHUNK = 20


class PinballGame:
    """One pinball table with a ball, two flippers, a plunger and the playfield's rules.

    ``playfield`` is a name under ``playfields/``, a path to a YAML file or a loaded
    :class:`~pipeline.playfield.Playfield`. ``dt`` overrides the playfield's physics step.
    """

    def __init__(
        self,
        playfield: str | Path | Playfield = "default",
        seed: int | None = None,
        dt: float | None = None,
    ):
        self.pf = playfield if isinstance(playfield, Playfield) else load_playfield(playfield)
        self.dt = float(dt if dt is not None else self.pf.physics.dt)
        if not 0 < self.dt <= 0.001:
            raise ValueError(f"dt = {self.dt} s: the physics step must lie in (0, 0.001] s")
        self.reset(seed)

    # --- life cycle --------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Rebuild the table from scratch: no ball, flippers down, no game running."""
        if seed is not None or not hasattr(self, "seed"):
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)
        pf = self.pf
        space = pymunk.Space()
        space.iterations = pf.physics.solver_iterations
        # pymunk's default slop of 0.1 is meant for pixels; ours are metres.
        space.collision_slop = 0.0002
        space.damping = math.exp(-pf.physics.rolling_damping)
        self.space = space
        self._cp_space = space._space
        self.table = build_table(pf, space)
        self.bats = {}
        self._bat_of: dict[pymunk.Shape, str] = {}
        self._last_hit: dict[str, float] = {}
        storage, states = kernel.new_bats(len(SIDES))
        for side, state in zip(SIDES, states, strict=True):
            spec = pf.flippers[side]
            mat = pf.materials[spec.material]
            bat = FlipperBat(side, spec, pf.coil, space, (mat.elasticity, mat.friction), state)
            for shape in bat.shapes:
                shape.collision_type = FLIPPER
                self.table.names[shape] = f"flipper_{side}"
                self._bat_of[shape] = side
            self.bats[side] = bat
        # A shapeless kinematic body moving at 1 m/s: its x is the simulation time, which
        # collision callbacks read without Python having to count steps.
        self.clock = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.clock.velocity = (1.0, 0.0)
        space.add(self.clock)
        self.ball = BallBody(pf, space)
        self.loop = kernel.Loop(space, storage, len(SIDES), self.ball.body)
        space.on_collision(self.ball.shape.collision_type, None, begin=self._on_begin)
        half = min(self.table.min_half_thickness, pf.flippers["left"].tip_radius)
        self.max_travel = pf.physics.max_travel_fraction * (pf.ball.radius + half)
        # Kickers score when they kick and targets when hit; the rest score on contact.
        kickers = {k.name for k in self.table.kickers.values()}
        self._scored_on_contact = set(pf.scoring) - kickers - set(pf.targets)
        self.steps = 0
        self.t = 0.0
        self.events: list[Event] = []
        self._pending: list[tuple[str, str, float]] = []
        self._timer: tuple[float, str, str] | None = None  # (due time, action, argument)
        self.score = 0
        self.ball_number = 0
        self.game_running = False
        self.game_over = False
        self._pull_start: float | None = None

    def start(self) -> None:
        """Start a new game: score 0, first ball on the plunger."""
        self.reset(self.seed)
        self.game_running = True
        self._serve(1)

    def _serve(self, number: int) -> None:
        self.ball_number = number
        self.place_ball(self.pf.plunger.ball_rest)
        self._emit(ev.BALL_START, "plunger", number)

    # --- controls ----------------------------------------------------------------------
    def press(self, side: str) -> None:
        """Press a flipper button (``left`` or ``right``)."""
        bat = self._bat(side)
        if bat.press(self.t, self.rng):
            self._emit(ev.FLIPPER, f"flipper_{side}", detail="pressed")
            # A ball already lying on the bat starts no new contact: it is hit all the same.
            if (
                self.ball.in_space
                and bat.surface_distance(self.ball_state()[:2]) < self.ball.radius + _TOUCH
            ):
                self._emit(ev.FLIPPER_HIT, f"flipper_{side}")

    def release(self, side: str) -> None:
        """Release a flipper button."""
        if self._bat(side).release():
            self._emit(ev.FLIPPER, f"flipper_{side}", detail="released")

    def set_flippers(self, left: bool, right: bool) -> None:
        """Hold each flipper button down (True) or let it go (False)."""
        for side, down in (("left", left), ("right", right)):
            (self.press if down else self.release)(side)

    def pull_plunger(self) -> None:
        """Start pulling the plunger back; the longer the pull, the harder the launch."""
        if self._pull_start is None:
            self._pull_start = self.t
            self._emit(ev.PLUNGER, "plunger", detail="pull")

    def release_plunger(self, strength: float | None = None) -> float:
        """Let the plunger go. ``strength`` in [0, 1] overrides the pulled distance.

        Returns the launch speed given to the ball (0 when no ball rests on the plunger).
        """
        if strength is None:
            if self._pull_start is None:
                return 0.0
            strength = (self.t - self._pull_start) / self.pf.plunger.pull_s
        if not 0.0 <= strength:
            raise ValueError(f"plunger strength {strength} must be >= 0")
        strength = min(1.0, strength)
        self._pull_start = None
        speed = 0.0
        if self.ball.in_space:
            (x, y), (rx, ry) = self.ball.body.position, self.pf.plunger.ball_rest
            if math.hypot(x - rx, y - ry) < _PLUNGER_REACH:
                speed = strength * self.pf.plunger.max_speed
                # The plunger strikes the ball: it leaves sliding, without spin.
                self.ball.place((x, y), (0.0, speed), rolling=False)
        self._emit(ev.PLUNGER, "plunger", speed, detail="release")
        return speed

    def place_ball(self, pos, vel=(0.0, 0.0), rolling: bool = True, on_ramp: bool = False) -> None:
        """Put the ball at ``pos`` (m) with velocity ``vel`` (m/s); rolling without slip
        unless ``rolling`` is False; on a ramp's layer when ``on_ramp``."""
        x, y = float(pos[0]), float(pos[1])
        tb = self.pf.table
        if not (tb.x_min < x < tb.x_max and tb.y_min < y < tb.y_max):
            raise ValueError(
                f"ball position ({x:.3f}, {y:.3f}) m is outside the cabinet "
                f"x in ({tb.x_min}, {tb.x_max}), y in ({tb.y_min}, {tb.y_max})"
            )
        self._timer = None
        self.ball.place((x, y), (float(vel[0]), float(vel[1])), rolling, on_ramp=on_ramp)

    def drop(self, point: str = "left.upper", spread: float | None = None) -> tuple[float, float]:
        """Drop the ball at rest at a ramp drop point (``left.upper|middle|lower``), with
        the ramp's spread (or ``spread``, m) drawn from the game's generator."""
        x, y = self.pf.drop_point(point)
        ramp = self.pf.ramps[point.partition(".")[0]]
        s = ramp.spread if spread is None else spread
        pos = (x + s * self.rng.standard_normal(), y + s * self.rng.standard_normal())
        self.place_ball(pos, on_ramp=True)
        return pos

    def cradle(self, side: str = "left", settle_s: float = 0.6) -> tuple[float, float]:
        """Hold ``side``'s flipper up and let the ball come to rest in its cradle.

        The clock runs ``settle_s`` while the ball settles; returns where it came to rest.
        """
        bat = self._bat(side)
        spec = bat.spec
        for other in SIDES:
            if other != side:
                self._bat(other).reset()
        bat.hold_up()
        a = bat.up
        normal = a + bat.dir * math.pi / 2  # the bat's upper face
        s = 0.45 * spec.length
        off = spec.base_radius + self.pf.ball.radius + 0.002
        x = spec.pivot[0] + s * math.cos(a) + off * math.cos(normal)
        y = spec.pivot[1] + s * math.sin(a) + off * math.sin(normal)
        self.place_ball((x, y))
        self.advance(settle_s)
        self.events.clear()
        p = self.ball.body.position
        return (p.x, p.y)

    # --- the clock ---------------------------------------------------------------------
    def advance(self, seconds: float) -> list[Event]:
        """Run the physics for ``seconds`` (rounded to whole steps); returns its events."""
        n = int(round(seconds / self.dt))
        first = len(self.events)
        done = 0
        phys = self.pf.physics
        while done < n:
            # Runs end on a fixed grid of absolute steps, so that where the game services
            # drains and ramps does not depend on how callers slice time.
            k = min(n - done, _CHUNK - self.steps % _CHUNK)
            if self._timer is not None:
                k = max(1, min(k, int(math.ceil((self._timer[0] - self.t) / self.dt - 1e-9))))
            self.loop.set_ball(self.ball.in_space)
            ran = self.loop.run(
                self.steps,
                k,
                self.dt,
                self.max_travel,
                phys.solver_iterations,
                phys.flipper_iterations,
            )
            done += ran
            self.steps += ran
            self.t = self.steps * self.dt
            for bat in self.bats.values():
                for change in bat.take_flags():
                    self._emit(ev.FLIPPER, f"flipper_{bat.side}", bat.angle, detail=change)
            if self._pending or self._timer is not None:
                self._service()
        return self.events[first:]

    # --- collisions --------------------------------------------------------------------
    def _on_begin(self, arbiter: pymunk.Arbiter, space, data) -> None:
        other = arbiter.shapes[1]
        name = self.table.names.get(other, "?")
        ctype = other.collision_type
        if ctype == DRAIN:
            self._pending.append(("drain", name, self.now))
            self.loop.stop[0] = 1
            return
        if ctype == RAMP:
            self._pending.append(("ramp", name, self.now))
            self.loop.stop[0] = 1
            return
        if ctype == RAMP_EXIT:
            self.ball.set_on_ramp(False)  # set down on the playfield
            return
        body = self.ball.body
        n = arbiter.normal  # from the ball towards the other shape
        v = body.velocity
        vn = v.x * n.x + v.y * n.y  # speed into the shape, > 0 when approaching
        self._emit(ev.CONTACT, name, vn)
        if ctype == GATE:
            # The gate swings open for a ball coming from behind it (ignored until they
            # separate). Which side the ball is on decides, not which way it moves: a ball
            # on the gate's face bouncing or rolling along it moves partly along the pass
            # direction too, and a velocity test let it drop through the wrong way.
            (gx, gy), (nx, ny) = self.table.gates[other]
            p = body.position
            if (p.x - gx) * nx + (p.y - gy) * ny < 0:
                arbiter.process_collision = False
            return
        if ctype == TARGET:
            self._target_contact(name, vn)
        elif ctype == FLIPPER:
            bat = self.bats[self._bat_of[other]]
            if bat.pressed and bat.moving and not bat.hit_stop:
                self._emit(ev.FLIPPER_HIT, name, vn)
        elif ctype == KICKER:
            self._kick(arbiter, self.table.kickers[other], v)
        elif name in self._scored_on_contact:
            self._award(name)

    def _target_contact(self, name: str, vn: float) -> None:
        """A stand target scores when the ball strikes its face, not its back or edges."""
        t = self.pf.targets[name]
        f = math.radians(t.facing_deg)
        p = self.ball.body.position
        in_front = (p.x - t.center[0]) * math.cos(f) + (p.y - t.center[1]) * math.sin(f) > 0
        now = self.now
        if (
            in_front
            and vn >= _HIT_MIN_SPEED
            and now - self._last_hit.get(name, -1.0) >= _HIT_COOLDOWN
        ):
            self._last_hit[name] = now
            self._emit(ev.TARGET_HIT, name, vn)
            self._award(name)

    def _kick(self, arbiter, k, v) -> None:
        body = self.ball.body
        if k.normal is not None:
            nx, ny = k.normal
        else:
            dx, dy = body.position.x - k.center[0], body.position.y - k.center[1]
            d = math.hypot(dx, dy) or 1.0
            nx, ny = dx / d, dy / d
        vn = v.x * nx + v.y * ny
        now = self.now
        if now - k.last_kick < k.cooldown_s or vn > -_KICK_MIN_SPEED:
            return
        k.last_kick = now
        out = k.elasticity * -vn + k.kick_speed
        body.velocity = (v.x + (out - vn) * nx, v.y + (out - vn) * ny)
        # The kick has resolved this contact; Chipmunk must not bounce it a second time.
        arbiter.process_collision = False
        self._emit(ev.KICK, k.name, out)
        self._award(k.name)

    def _service(self) -> None:
        self.loop.stop[0] = 0
        pending, self._pending = self._pending, []
        for action, name, when in pending:
            if not self.ball.in_space:
                continue
            if action == "drain":
                self.ball.remove()
                self._emit(ev.DRAIN, name, t=when)
                if self.game_running:
                    if self.ball_number < self.pf.rules.balls_per_game:
                        self._serve(self.ball_number + 1)
                    else:
                        self.game_running = False
                        self.game_over = True
                        self._emit(ev.GAME_OVER, "drain", self.score)
            elif action == "ramp":
                self.ball.remove()
                self._emit(ev.RAMP_ENTER, name, t=when)
                self._emit(ev.TARGET_HIT, name, t=when)
                self._award(name, t=when)
                back = self.pf.targets[name].returns_to
                self._timer = (when + self.pf.rules.ramp_transit_s, "ramp_exit", back)
        if self._timer is not None and self.t >= self._timer[0] - 1e-12:
            _, _, back = self._timer
            self._timer = None
            self.drop(back)
            self._emit(ev.RAMP_EXIT, back)

    # --- bookkeeping -------------------------------------------------------------------
    def _emit(
        self, kind: str, element: str, value: float = 0.0, detail: str = "", t: float | None = None
    ) -> None:
        self.events.append(Event(self.now if t is None else t, kind, element, float(value), detail))

    @property
    def now(self) -> float:
        """Simulation time of the substep being run, s (``t`` is that of the last whole step)."""
        return round(_cp.cpBodyGetPosition(self.clock._body).x, 9)

    def _award(self, element: str, t: float | None = None) -> None:
        points = self.pf.scoring.get(element, 0)
        if points:
            self.score += points
            self._emit(ev.SCORE, element, points, t=t)

    def _bat(self, side: str) -> FlipperBat:
        try:
            return self.bats[side]
        except KeyError:
            raise ValueError(f"flipper side '{side}' unknown; use one of {SIDES}") from None

    # --- state -------------------------------------------------------------------------
    @property
    def ball_in_play(self) -> bool:
        """True while the ball is on the playfield (not drained, not on a ramp)."""
        return self.ball.in_space

    def ball_state(self) -> tuple[float, float, float, float]:
        """(x, y, xdot, ydot) of the ball in the playfield frame; NaN when it is off the table."""
        if not self.ball.in_space:
            return (math.nan, math.nan, math.nan, math.nan)
        cb = self.ball.body._body  # Chipmunk's getters: this is read every decision step
        p, v = _cp.cpBodyGetPosition(cb), _cp.cpBodyGetVelocity(cb)
        return (p.x, p.y, v.x, v.y)

    def flipper_angle(self, side: str) -> float:
        """Bat angle in radians, counter-clockwise from +x."""
        return self._bat(side).angle

    def flipper_up(self, side: str) -> bool:
        return self._bat(side).is_up
