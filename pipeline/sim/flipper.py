"""Flipper bats driven by a solenoid model.

A flipper is a rigid bat pinned at its pivot. While it moves it is a dynamic pymunk body, so
the ball loads it and it loads the ball; while it rests against a stop (at rest, or held up
at end-of-stroke) it becomes kinematic, which costs the physics step nothing. The coil model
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

from pipeline.playfield import Coil, Flipper

# A moving bat is "settled" on a stop when it is this close and this slow.
_SETTLE_ANGLE = math.radians(0.3)
_SETTLE_SPEED = 2.0  # rad/s
# Points per rounded end of the bat outline.
_ARC_POINTS = 10


def bat_outline(f: Flipper) -> list[tuple[float, float]]:
    """Convex outline of the bat in its own frame (pivot at origin, pointing along +x)."""
    # Hull of the base circle and the tip circle: the straight edges are their tangents.
    phi = math.asin((f.base_radius - f.tip_radius) / f.length)
    pts = []
    for i in range(_ARC_POINTS + 1):  # tip: from the lower tangent point round to the upper
        a = -(math.pi / 2 - phi) + i * (math.pi - 2 * phi) / _ARC_POINTS
        pts.append((f.length + f.tip_radius * math.cos(a), f.tip_radius * math.sin(a)))
    for i in range(_ARC_POINTS + 1):  # base: the long way round the back
        a = (math.pi / 2 - phi) + i * (math.pi + 2 * phi) / _ARC_POINTS
        pts.append((f.base_radius * math.cos(a), f.base_radius * math.sin(a)))
    return pts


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
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.body.position = spec.pivot
        self.body.angle = self.rest
        self.shape = pymunk.Poly(self.body, bat_outline(spec))
        self.shape.elasticity, self.shape.friction = material
        self.pivot: pymunk.PivotJoint | None = None  # exists only while the bat is dynamic
        space.add(self.body, self.shape)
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

    def before_step(self, t: float) -> None:
        self.body.torque = self.torque(t)

    def after_step(self, t: float) -> list[str]:
        """Apply the stops and settle; returns the flipper state changes that happened."""
        changes = []
        body = self.body
        a = body.angle
        w = body.angular_velocity
        if self.pressed and not self.eos_latched and self.dir * (a - self.eos) >= 0:
            self.eos_latched = True
            changes.append("eos")
        if self.dir * (a - self.up) >= 0:  # reached the end-of-stroke stop
            body.angle = self.up
            if self.dir * w > 0:
                body.angular_velocity = -self.coil.stop_restitution * w
            if self.pressed and not self.hit_stop:
                self.hit_stop = True
                self.stroke_time = t - self.press_time
                changes.append("up")
        elif self.dir * (a - self.rest) <= 0:  # back on the rest stop
            body.angle = self.rest
            if self.dir * w < 0:
                body.angular_velocity = -self.coil.rest_restitution * w
        a = body.angle
        slow = abs(body.angular_velocity) < _SETTLE_SPEED
        if self.pressed and self.hit_stop and abs(a - self.up) < _SETTLE_ANGLE and slow:
            self._stop_at(self.up)
        elif not self.pressed and abs(a - self.rest) < _SETTLE_ANGLE and slow:
            self._stop_at(self.rest)
            changes.append("rest")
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
            self.body.body_type = pymunk.Body.KINEMATIC
            self.moving = False
        self.body.position = self.spec.pivot
        self.body.angle = angle
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(self.body)

    # --- state ---------------------------------------------------------------------------
    @property
    def angle(self) -> float:
        return self.body.angle

    @property
    def is_up(self) -> bool:
        """True while the bat is raised past a tenth of its stroke (the observation's 'up')."""
        return self.dir * (self.body.angle - self.rest) > 0.1 * abs(self.up - self.rest)

    def tip_speed(self) -> float:
        """Speed of the tip's outer edge, m/s."""
        return abs(self.body.angular_velocity) * (self.spec.length + self.spec.tip_radius)
