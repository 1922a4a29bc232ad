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

# A moving bat is "settled" on a stop when it is this close and this slow, or when it meets
# the stop slower than _SETTLE_IMPACT: the stop's rubber swallows such a small rebound.
_SETTLE_ANGLE = math.radians(0.3)
_SETTLE_SPEED = 2.0  # rad/s
_SETTLE_IMPACT = 8.0  # rad/s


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
    return [(f.length, 0.0), (r * math.cos(theta), r * math.sin(theta)),
            (r * math.cos(theta), -r * math.sin(theta))], rho


def bat_polygon(f: Flipper, points_per_circle: int = 24) -> list[tuple[float, float]]:
    """The whole outline as a plain convex polygon (counter-clockwise), for drawing."""
    verts, rho = bat_outline(f)
    circles = [(x, y, rho) for x, y in verts] + [(0.0, 0.0, f.base_radius)]
    pts = sorted({(x + r * math.cos(2 * math.pi * k / points_per_circle),
                   y + r * math.sin(2 * math.pi * k / points_per_circle))
                  for x, y, r in circles for k in range(points_per_circle)})

    def half(points):  # Andrew's monotone chain
        hull: list[tuple[float, float]] = []
        for p in points:
            while len(hull) >= 2 and ((hull[-1][0] - hull[-2][0]) * (p[1] - hull[-2][1])
                                      - (hull[-1][1] - hull[-2][1]) * (p[0] - hull[-2][0])) <= 0:
                hull.pop()
            hull.append(p)
        return hull[:-1]

    return half(pts) + half(pts[::-1])


class FlipperBat:
    """One flipper: its pymunk body, its coil and the state machine between the stops."""

    def __init__(self, side: str, spec: Flipper, coil: Coil, space: pymunk.Space,
                 material: tuple[float, float]):
        self.side = side
        self.spec = spec
        self.coil = coil
        self.space = space
        self.dir = spec.direction
        self.rest = math.radians(spec.rest_deg)
        self.up = math.radians(spec.up_deg)
        self.eos = self.up - self.dir * math.radians(coil.eos_deg)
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
        self.pivot: pymunk.PivotJoint | None = None  # exists only while the bat is dynamic
        space.add(self.body, *self.shapes)
        self.pressed = False
        self.moving = False
        self.eos_latched = False
        self.hit_stop = False
        self.press_time = 0.0
        self.strength = 1.0
        self.stroke_time: float | None = None  # press -> first reaching the stop, s

    # --- commands ---------------------------------------------------------------------
    def press(self, t: float, rng: np.random.Generator) -> bool:
        """Energise the coil. Returns False when it was already pressed."""
        if self.pressed:
            return False
        self.pressed = True
        self.press_time = t
        self.eos_latched = False
        self.hit_stop = False
        self.stroke_time = None
        self.strength = max(0.0, 1.0 + self.coil.strength_sigma * rng.standard_normal())
        self._start_moving()
        return True

    def release(self) -> bool:
        """De-energise the coil; the return spring takes the bat down."""
        if not self.pressed:
            return False
        self.pressed = False
        self._start_moving()
        return True

    def reset(self) -> None:
        """Back to rest at once (new game, teleported ball)."""
        self.pressed = False
        self._stop_at(self.rest)

    def hold_up(self) -> None:
        """Put the bat at the held-up stop at once (used to cradle a ball)."""
        self.pressed = True
        self.eos_latched = True
        self.hit_stop = True
        self.strength = 1.0
        self._stop_at(self.up)

    # --- per physics step while moving --------------------------------------------------
    def torque(self, t: float) -> float:
        """Net torque on the bat (N m, positive counter-clockwise) at time ``t``."""
        c = self.coil
        tau = -c.return_torque
        if self.pressed:
            if self.hit_stop:
                drive = c.hold_torque
            elif self.eos_latched:
                drive = c.eos_torque_fraction * c.torque
            else:
                ramp = min(1.0, (t - self.press_time) / c.ramp_s)
                drive = c.torque * (c.ramp_start_fraction + (1 - c.ramp_start_fraction) * ramp)
            tau += self.strength * drive
        return self.dir * tau

    # Called every substep while the bat moves: Chipmunk's C accessors directly, since
    # pymunk's property wrappers cost more than the physics step itself.
    def before_step(self, t: float) -> None:
        _cp.cpBodySetTorque(self._cbody, self.torque(t))

    def after_step(self, t: float) -> list[str] | None:
        """Apply the stops and settle; returns the flipper state changes that happened."""
        changes = None
        cb = self._cbody
        a = _cp.cpBodyGetAngle(cb)
        w = _cp.cpBodyGetAngularVelocity(cb)
        d = self.dir
        if self.pressed and not self.eos_latched and d * (a - self.eos) >= 0:
            self.eos_latched = True
            changes = ["eos"]
        if d * (a - self.up) >= 0:  # reached the end-of-stroke stop
            a = self.up
            _cp.cpBodySetAngle(cb, a)
            if d * w > 0:
                w = 0.0 if d * w < _SETTLE_IMPACT else -self.coil.stop_restitution * w
                _cp.cpBodySetAngularVelocity(cb, w)
            if self.pressed and not self.hit_stop:
                self.hit_stop = True
                self.stroke_time = t - self.press_time
                changes = (changes or []) + ["up"]
        elif d * (a - self.rest) <= 0:  # back on the rest stop
            a = self.rest
            _cp.cpBodySetAngle(cb, a)
            if d * w < 0:
                w = 0.0 if -d * w < _SETTLE_IMPACT else -self.coil.rest_restitution * w
                _cp.cpBodySetAngularVelocity(cb, w)
        if abs(w) < _SETTLE_SPEED:
            if self.pressed and self.hit_stop and abs(a - self.up) < _SETTLE_ANGLE:
                self._stop_at(self.up)
            elif not self.pressed and abs(a - self.rest) < _SETTLE_ANGLE:
                self._stop_at(self.rest)
                changes = (changes or []) + ["rest"]
        return changes

    # --- body type switching ------------------------------------------------------------
    def _start_moving(self) -> None:
        if self.moving:
            return
        self.moving = True
        self.body.body_type = pymunk.Body.DYNAMIC
        self.body.mass = self.coil.mass
        self.body.moment = self.coil.moment
        self.body.angular_velocity = 0.0
        self.pivot = pymunk.PivotJoint(self.space.static_body, self.body, self.spec.pivot)
        self.space.add(self.pivot)

    def _stop_at(self, angle: float) -> None:
        if self.moving:
            self.space.remove(self.pivot)
            self.pivot = None
            self.body.body_type = pymunk.Body.STATIC
            self.moving = False
        self.body.position = self.spec.pivot
        self.body.angle = angle
        self.space.reindex_shapes_for_body(self.body)

    # --- state ---------------------------------------------------------------------------
    @property
    def angle(self) -> float:
        return self.body.angle

    @property
    def is_up(self) -> bool:
        """True while the bat is raised past a tenth of its stroke (the observation's 'up')."""
        return self.dir * (self.body.angle - self.rest) > 0.1 * abs(self.up - self.rest)

    def surface_distance(self, point) -> float:
        """Distance from ``point`` to the bat's outline, m (negative inside it)."""
        return min(s.point_query(point).distance for s in self.shapes)

    def tip_speed(self) -> float:
        """Speed of the tip's outer edge, m/s."""
        return abs(_cp.cpBodyGetAngularVelocity(self._cbody)) * (self.spec.length
                                                                 + self.spec.tip_radius)
