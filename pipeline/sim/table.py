"""Static geometry of a playfield in a pymunk space: walls, kickers, targets, sensors."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pymunk

from pipeline.playfield import Playfield

# Collision types: the ball's handler dispatches on the other shape's type.
BALL, WALL, KICKER, TARGET, RAMP, DRAIN, FLIPPER, GATE, RAMP_EXIT = range(1, 10)
# Shape filter category of the ramps' walls: only a ball on a ramp meets them.
RAMP_LAYER = 0b10


@dataclass
class Kicker:
    """A slingshot rubber or a pop bumper: it kicks the ball away when touched."""

    name: str
    kick_speed: float
    cooldown_s: float
    elasticity: float
    normal: tuple[float, float] | None = None  # slingshots: outward normal of the rubber
    center: tuple[float, float] | None = None  # bumpers: kick away from the centre
    last_kick: float = -math.inf


@dataclass
class Table:
    """What the game needs to know about the shapes it put in the space."""

    names: dict[pymunk.Shape, str] = field(default_factory=dict)
    kickers: dict[pymunk.Shape, Kicker] = field(default_factory=dict)
    # One-way gates: a point on the gate and its unit normal towards the side it lets the ball
    # out to (the pass direction's side).
    gates: dict[pymunk.Shape, tuple[tuple[float, float], tuple[float, float]]] = field(
        default_factory=dict
    )
    min_half_thickness: float = math.inf


def _segments(space: pymunk.Space, points, radius: float, closed: bool = False):
    pts = list(points) + ([points[0]] if closed else [])
    return [
        pymunk.Segment(space.static_body, a, b, radius) for a, b in zip(pts, pts[1:], strict=False)
    ]


def build_table(pf: Playfield, space: pymunk.Space) -> Table:
    """Add every static element of ``pf`` to ``space``; returns the shape -> element map."""
    table = Table()
    mats = pf.materials

    def add(shapes, name, material, ctype=WALL, sensor=False):
        m = mats[material] if material else None
        for s in shapes:
            if m is not None:
                s.elasticity, s.friction = m.elasticity, m.friction
            s.collision_type = ctype
            s.sensor = sensor
            table.names[s] = name
            if not sensor and isinstance(s, pymunk.Segment):
                table.min_half_thickness = min(table.min_half_thickness, s.radius)
        space.add(*shapes)
        return shapes

    for w in pf.walls:
        add(_segments(space, w.points, w.thickness / 2, w.closed), w.name, w.material)
    ramp_filter = pymunk.ShapeFilter(categories=RAMP_LAYER)
    for name, r in pf.ramps.items():
        for w in r.walls:
            for seg in add(
                _segments(space, w.points, w.thickness / 2, w.closed), w.name, w.material
            ):
                seg.filter = ramp_filter
        exit_line = add(
            _segments(space, list(r.exit), 0.002), f"{name}_ramp_exit", None, RAMP_EXIT, sensor=True
        )
        exit_line[0].filter = ramp_filter

    for g in pf.gates:
        seg = add(_segments(space, list(g.points), 0.004), g.name, g.material, GATE)[0]
        a = math.radians(g.pass_deg)
        nx, ny = _unit_normal(*g.points)
        if nx * math.cos(a) + ny * math.sin(a) < 0:
            nx, ny = -nx, -ny
        table.gates[seg] = (tuple(g.points[0]), (nx, ny))

    rubber_r = 0.004  # slingshot rubbers are ~8 mm thick
    for s in pf.slingshots:
        i, j = s.kick_edge
        m = mats[s.material]
        for k in range(3):
            a, b = s.points[k], s.points[(k + 1) % 3]
            edge = {k, (k + 1) % 3}
            is_kick = edge == {i, j}
            seg = add(
                _segments(space, [a, b], rubber_r), s.name, s.material, KICKER if is_kick else WALL
            )[0]
            if is_kick:
                table.kickers[seg] = Kicker(
                    s.name,
                    s.kick_speed,
                    s.cooldown_s,
                    m.elasticity,
                    normal=_outward_normal(a, b, s.points),
                )
    for b in pf.bumpers:
        shape = add(
            [pymunk.Circle(space.static_body, b.radius, b.center)], b.name, b.material, KICKER
        )[0]
        table.kickers[shape] = Kicker(
            b.name, b.kick_speed, b.cooldown_s, mats[b.material].elasticity, center=b.center
        )

    for name, t in pf.targets.items():
        nx, ny = math.cos(math.radians(t.facing_deg)), math.sin(math.radians(t.facing_deg))
        ux, uy = -ny, nx  # along the face
        cx, cy = t.center
        h = t.width / 2
        a, b = (cx - ux * h, cy - uy * h), (cx + ux * h, cy + uy * h)
        if t.kind == "stand":
            # The face is the target; it sits 4 mm proud of its mount so the face is what the
            # ball meets.
            add(_segments(space, [a, b], 0.004), name, t.material, TARGET)
        else:
            # A ramp entrance: two posts and side rails, and a sensor across the mouth that
            # takes the ball onto the ramp.
            post_r = 0.005
            depth = 0.06
            for px, py in (a, b):
                back = (px - nx * depth, py - ny * depth)
                add(_segments(space, [(px, py), back], post_r), f"{name}_rail", t.material)
            back_a = (a[0] - nx * depth, a[1] - ny * depth)
            back_b = (b[0] - nx * depth, b[1] - ny * depth)
            add(_segments(space, [back_a, back_b], post_r), f"{name}_rail", t.material)
            mouth = (cx - nx * 0.02 - ux * (h - post_r), cy - ny * 0.02 - uy * (h - post_r))
            mouth2 = (cx - nx * 0.02 + ux * (h - post_r), cy - ny * 0.02 + uy * (h - post_r))
            add(_segments(space, [mouth, mouth2], 0.002), name, None, RAMP, sensor=True)

    # The drain: a sensor box below the drain line across the whole cabinet.
    tb = pf.table
    y = pf.drain.y
    box = pymunk.Poly(
        space.static_body,
        [(tb.x_min, y), (tb.x_max, y), (tb.x_max, y - 0.06), (tb.x_min, y - 0.06)],
    )
    add([box], "drain", None, DRAIN, sensor=True)

    # The plunger tip: the ball rests on it in the shooter lane.
    bx, by = pf.plunger.ball_rest
    r = pf.ball.radius
    tip_y = by - r - 0.004
    w = pf.plunger.lane_width / 2
    add(
        _segments(space, [(bx - w + 0.004, tip_y), (bx + w - 0.004, tip_y)], 0.004),
        "plunger",
        "plunger_tip" if "plunger_tip" in mats else None,
    )
    return table


def _unit_normal(a, b) -> tuple[float, float]:
    """A unit normal of segment a-b (which of the two is the caller's to orient)."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    length = math.hypot(ex, ey)
    return ey / length, -ex / length


def _outward_normal(a, b, triangle) -> tuple[float, float]:
    """Unit normal of edge a-b pointing away from the triangle's third vertex."""
    n = _unit_normal(a, b)
    cx = sum(p[0] for p in triangle) / 3
    cy = sum(p[1] for p in triangle) / 3
    if (a[0] - cx) * n[0] + (a[1] - cy) * n[1] < 0:
        n = (-n[0], -n[1])
    return n
