"""Flipper bats driven by a solenoid model.

A flipper is a rigid bat pinned at its pivot. While it moves it is a dynamic pymunk body, so
the ball loads it and it loads the ball; while it rests against a stop (at rest, or held up
at end-of-stroke) it becomes static, which costs the physics step nothing. The coil model
follows Visual Pinball X's defaults (../shared/NOTES.md):

- torque ramps from ``ramp_start_fraction`` to full over ``ramp_s`` after the coil is
  energised (current build-up and the plunger closing the magnetic gap);
- inside the last ``eos_deg`` the end-of-stroke switch cuts the power winding to
  ``eos_torque_fraction``; after the stop only the hold winding pulls (``hold_torque``);
- the stop returns ``-stop_restitution`` of the angular velocity (the bat bounces);
- a return spring pulls the bat down with ``return_torque`` at all times;
- each press draws a coil strength ``1 + strength_sigma * N(0, 1)``, as a real coil's
  force varies with supply voltage and temperature from shot to shot.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp

from pipeline.playfield import Coil, Flipper
from pipeline.sim import kernel


def bat_outline(f: Flipper) -> tuple[list[tuple[float, float]], float]:
    """The bat's blade in its own frame (pivot at origin, pointing along +x).

    Returns ``(vertices, radius)`` of a rounded triangle whose long edges are exactly the
    tangents of the base circle and the tip circle and whose tip is exactly the tip circle.
    Together with a circle of ``base_radius`` at the pivot it makes the bat's outline, the
    hull of the two circles, from two shapes that are cheap to collide against.
    """
    rho = f.tip_radius
    r = max(f.base_radius - rho, 1e-6)
    theta = math.acos(min(1.0, r / f.length))  # the tangent from the tip centre touches here
    return [
        (f.length, 0.0),
        (r * math.cos(theta), r * math.sin(theta)),
        (r * math.cos(theta), -r * math.sin(theta)),
    ], rho


def bat_polygon(f: Flipper, points_per_circle: int = 24) -> list[tuple[float, float]]:
    """The whole outline as a plain convex polygon (counter-clockwise), for drawing."""
    verts, rho = bat_outline(f)
    circles = [(x, y, rho) for x, y in verts] + [(0.0, 0.0, f.base_radius)]
    pts = sorted(
        {
            (
                x + r * math.cos(2 * math.pi * k / points_per_circle),
                y + r * math.sin(2 * math.pi * k / points_per_circle),
            )
            for x, y, r in circles
            for k in range(points_per_circle)
        }
    )

    def half(points):  # Andrew's monotone chain
        hull: list[tuple[float, float]] = []
        for p in points:
            while (
                len(hull) >= 2
                and (
                    (hull[-1][0] - hull[-2][0]) * (p[1] - hull[-2][1])
                    - (hull[-1][1] - hull[-2][1]) * (p[0] - hull[-2][0])
                )
                <= 0
            ):
                hull.pop()
            hull.append(p)
        return hull[:-1]

    return half(pts) + half(pts[::-1])


class FlipperBat:
    """One flipper: its pymunk body, its coil and the state machine between the stops.

    The per-step part of the model (torque, stops, end-of-stroke) runs in the step loop of
    :mod:`pipeline.sim.kernel`, on the state ``self.s``; this class does what happens once
    per press, release or settle.
    """

    def __init__(
        self,
        side: str,
        spec: Flipper,
        coil: Coil,
        space: pymunk.Space,
        material: tuple[float, float],
        state,
    ):
        self.side = side
        self.spec = spec
        self.coil = coil
        self.space = space
        self.dir = spec.direction
        self.rest = math.radians(spec.rest_deg)
        self.up = math.radians(spec.up_deg)
        # A bat on a stop is a static body: Chipmunk then neither moves it nor re-indexes it
        # each step, which halves the cost of a step with the ball in play.
        self.body = pymunk.Body(body_type=pymunk.Body.STATIC)
        self.body.position = spec.pivot
        self.body.angle = self.rest
        verts, radius = bat_outline(spec)
        self.shape = pymunk.Poly(self.body, verts, radius=radius)
        self.base = pymunk.Circle(self.body, spec.base_radius)
        self.shapes = (self.shape, self.base)
        for shape in self.shapes:
            shape.elasticity, shape.friction = material
        self._cbody = self.body._body
        self.pivot: pymunk.PivotJoint | None = None  # in the space only while dynamic
        self._pivot_v = tuple(spec.pivot)
        space.add(self.body, *self.shapes)
        s = self.s = state
        s.body = kernel.body_handle(self.body)
        s.dir = self.dir
        s.rest, s.up = self.rest, self.up
        s.eos = self.up - self.dir * math.radians(coil.eos_deg)
        s.tip_arm = spec.length + spec.tip_radius
        for name in kernel.COIL_FIELDS:
            setattr(s, name, getattr(coil, name))
        s.moving = s.pressed = s.eos_latched = s.hit_stop = s.flags = 0
        s.strength = 1.0
        s.press_time = 0.0
        s.stroke_time = math.nan

    # --- state -------------------------------------------------------------------------
    @property
    def pressed(self) -> bool:
        return bool(self.s.pressed)

    @property
    def moving(self) -> bool:
        """True while the bat swings (a dynamic body between its stops)."""
        return bool(self.s.moving)

    @property
    def hit_stop(self) -> bool:
        """True once the bat has reached the end-of-stroke stop under this press."""
        return bool(self.s.hit_stop)

    @property
    def strength(self) -> float:
        """This press's coil strength relative to nominal."""
        return self.s.strength

    @property
    def stroke_time(self) -> float | None:
        """Time from the press to first reaching the stop, s (None before that)."""
        t = self.s.stroke_time
        return None if math.isnan(t) else t

    # --- commands ----------------------------------------------------------------------
    def press(self, t: float, rng: np.random.Generator) -> bool:
        """Energise the coil. Returns False when it was already pressed."""
        s = self.s
        if s.pressed:
            return False
        s.pressed = 1
        s.press_time = t
        s.eos_latched = s.hit_stop = 0
        s.stroke_time = math.nan
        s.strength = max(0.0, 1.0 + self.coil.strength_sigma * rng.standard_normal())
        self._start_moving()
        return True

    def release(self) -> bool:
        """De-energise the coil; the return spring takes the bat down."""
        if not self.s.pressed:
            return False
        self.s.pressed = 0
        self._start_moving()
        return True

    def reset(self) -> None:
        """Back to rest at once (new game, teleported ball)."""
        self.s.pressed = 0
        self._stop_at(self.rest)

    def hold_up(self) -> None:
        """Put the bat at the held-up stop at once (used to cradle a ball)."""
        s = self.s
        s.pressed = s.eos_latched = s.hit_stop = 1
        s.strength = 1.0
        self._stop_at(self.up)

    def take_flags(self) -> list[str]:
        """State changes the step loop flagged since the last call; settles the bat."""
        fl = self.s.flags
        if not fl:
            return []
        self.s.flags = 0
        changes = []
        if fl & kernel.EOS:
            changes.append("eos")
        if fl & kernel.UP:
            changes.append("up")
        if fl & kernel.SETTLE_UP and self.s.pressed:
            self._stop_at(self.up)
        elif fl & kernel.SETTLE_REST and not self.s.pressed:
            self._stop_at(self.rest)
            changes.append("rest")
        return changes

    def torque(self, t: float) -> float:
        """Net coil and spring torque on the bat (N m, counter-clockwise) at time ``t``."""
        return kernel.bat_torque(self.s, t)

    # --- body type switching ------------------------------------------------------------
    # Type switches happen at every press, release and settle, many times a second under an
    # agent: Chipmunk's setters directly, and one pivot joint kept for the bat's lifetime.
    def _start_moving(self) -> None:
        if self.s.moving:
            return
        self.s.moving = 1
        cb = self._cbody
        _cp.cpBodySetType(cb, pymunk.Body.DYNAMIC)
        _cp.cpBodySetMass(cb, self.coil.mass)
        _cp.cpBodySetMoment(cb, self.coil.moment)
        _cp.cpBodySetAngularVelocity(cb, 0.0)
        if self.pivot is None:
            self.pivot = pymunk.PivotJoint(self.space.static_body, self.body, self.spec.pivot)
        self.space.add(self.pivot)

    def _stop_at(self, angle: float) -> None:
        cb = self._cbody
        if self.s.moving:
            self.space.remove(self.pivot)
            _cp.cpBodySetType(cb, pymunk.Body.STATIC)
            self.s.moving = 0
        _cp.cpBodySetPosition(cb, self._pivot_v)
        _cp.cpBodySetAngle(cb, angle)
        self.space.reindex_shapes_for_body(self.body)

    @property
    def angle(self) -> float:
        return self.body.angle

    @property
    def is_up(self) -> bool:
        """True while the bat is raised past a tenth of its stroke (the observation's 'up')."""
        return self.dir * (self.body.angle - self.rest) > 0.1 * abs(self.up - self.rest)

    def surface_distance(self, point) -> float:
        """Distance from ``point`` to the bat's outline, m (negative inside it)."""
        # In the bat's frame the outline is the hull of the base and tip circles: the distance
        # to it is that to the nearer of the circles, or to a tangent edge where the point
        # projects onto one.
        f = self.spec
        a = _cp.cpBodyGetAngle(self._cbody)
        dx, dy = point[0] - f.pivot[0], point[1] - f.pivot[1]
        c, sn = math.cos(a), math.sin(a)
        x, y = dx * c + dy * sn, abs(-dx * sn + dy * c)
        d = min(math.hypot(x, y) - f.base_radius, math.hypot(x - f.length, y) - f.tip_radius)
        # Outward normal of the upper tangent edge, and its offset from the pivot.
        phi = math.asin((f.base_radius - f.tip_radius) / f.length)
        nx, ny = math.sin(phi), math.cos(phi)
        t0, t1 = f.base_radius * nx, f.length + f.tip_radius * nx  # edge's extent along x
        if t0 <= x - (x * nx + y * ny - f.base_radius) * nx <= t1:
            d = min(d, x * nx + y * ny - f.base_radius) if d > 0 else d
        return d

    def tip_speed(self) -> float:
        """Speed of the tip's outer edge, m/s."""
        return abs(_cp.cpBodyGetAngularVelocity(self._cbody)) * self.s.tip_arm
