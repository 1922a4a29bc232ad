"""The ball: a solid sphere that rolls and slides on the inclined playfield.

pymunk is two-dimensional: its bodies live in the playfield plane and know nothing of the
playfield surface under them. Rolling on that surface is modelled with a second body, the
*roll proxy* R, whose velocity u is the ball's rolling velocity r * (omega x n) about the
in-plane axes, and whose mass is the sphere's rolling inertia I / r^2 = 2/5 m. The playfield's
friction couples the ball B to R through a pivot joint with no position correction and a
force limit of mu m g cos(theta): exactly Coulomb friction at the contact patch. While the
joint holds, B and R move together and gravity m g sin(theta) accelerates 7/5 m, which is
the rolling acceleration 5/7 g sin(theta); after an impact B slides until friction has
brought the slip to zero, as a real ball skids off a flipper.

Gravity acts on B alone, through a second force-limited joint to a kinematic body that moves
away at 1e6 m/s: the joint always saturates, so it pulls with a constant force m g sin(theta)
along -y, computed inside Chipmunk's solver and costing no Python per step.
"""

from __future__ import annotations

import pymunk

from pipeline.playfield import Playfield
from pipeline.sim.table import BALL, RAMP_LAYER

_GRAVITY_SINK_SPEED = 1.0e6  # m/s: far beyond any ball speed, so the joint stays saturated
_ON_PLAYFIELD = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ RAMP_LAYER)
_ON_RAMP = pymunk.ShapeFilter()


class BallBody:
    """The ball's bodies, shape and joints; added to or taken out of a space as a whole."""

    def __init__(self, pf: Playfield, space: pymunk.Space):
        m, r = pf.ball.mass, pf.ball.radius
        self.space = space
        self.radius = r
        self.mass = m
        self.body = pymunk.Body(m, 0.4 * m * r * r)  # solid sphere about its vertical axis
        self.shape = pymunk.Circle(self.body, r)
        # Element materials carry the pair's values: the ball multiplies by one.
        self.shape.elasticity = 1.0
        self.shape.friction = 1.0
        self.shape.collision_type = BALL
        self.roll = pymunk.Body(0.4 * m, float("inf"))
        self.contact = pymunk.PivotJoint(self.body, self.roll, (0, 0), (0, 0))
        self.contact.max_bias = 0.0
        self.contact.max_force = pf.physics.slide_friction * m * pf.table.normal_gravity
        self.sink = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.gravity = pymunk.PivotJoint(self.body, self.sink, (0, 0), (0, 0))
        self.gravity.max_bias = 0.0
        self.gravity.max_force = m * pf.table.slope_gravity
        self.in_space = False
        self.set_on_ramp(False)

    def place(
        self, pos, vel=(0.0, 0.0), rolling: bool = True, spin: float = 0.0, on_ramp: bool = False
    ) -> None:
        """Put the ball at ``pos`` with velocity ``vel``; ``rolling`` sets no slip at the patch,
        ``on_ramp`` puts it on a ramp's layer rather than on the playfield."""
        self.set_on_ramp(on_ramp)
        if not self.in_space:
            self.space.add(self.body, self.shape, self.roll, self.contact, self.sink, self.gravity)
            self.in_space = True
        self.body.position = pos
        self.body.velocity = vel
        self.body.angular_velocity = spin
        self.roll.position = pos
        self.roll.velocity = vel if rolling else (0.0, 0.0)
        # Reset the sink so its coordinates stay small in long games.
        self.sink.position = (pos[0], pos[1] - 1.0)
        self.sink.velocity = (0.0, -_GRAVITY_SINK_SPEED)
        self.space.reindex_shapes_for_body(self.body)

    def set_on_ramp(self, on_ramp: bool) -> None:
        """Move the ball to a ramp's layer (it meets ramp walls) or to the playfield."""
        self.on_ramp = on_ramp
        self.shape.filter = _ON_RAMP if on_ramp else _ON_PLAYFIELD

    def remove(self) -> None:
        """Take the ball off the playfield (drained, or travelling along a ramp)."""
        if self.in_space:
            self.space.remove(
                self.body, self.shape, self.roll, self.contact, self.sink, self.gravity
            )
            self.in_space = False

    @property
    def slip(self) -> tuple[float, float]:
        """Velocity of the contact patch over the playfield, m/s (zero while rolling)."""
        v, u = self.body.velocity, self.roll.velocity
        return (v.x - u.x, v.y - u.y)
