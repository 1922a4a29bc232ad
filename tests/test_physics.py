"""The simulator against the real thing: rolling, flipper strokes, shots, no tunnelling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.playfield import load_playfield
from pipeline.sim.game import PinballGame
from pipeline.sim.table import DRAIN, GATE, RAMP, RAMP_LAYER

PLAYFIELDS = ["default", "wide_body"]


def speed(state) -> float:
    return math.hypot(state[2], state[3])


@pytest.fixture(params=PLAYFIELDS)
def game(request) -> PinballGame:
    return PinballGame(request.param, seed=7)


def test_rolling_acceleration_is_five_sevenths_g_sin_theta(game):
    # An open stretch of playfield: nothing within reach for 0.25 s of rolling.
    x0, y0 = game.pf.starts["open_incline"]
    game.place_ball((x0, y0))
    game.advance(0.1)
    _, ya, _, va = game.ball_state()
    game.advance(0.25)
    _, yb, _, vb = game.ball_state()
    measured = -(vb - va) / 0.25
    expected = 5 / 7 * game.pf.table.slope_gravity
    assert measured == pytest.approx(expected, rel=0.03)
    assert yb < ya  # it went down the slope


def test_ball_on_resting_flipper_rolls_down_it(game):
    bat = game.bats["left"]
    spec = bat.spec
    a = bat.rest
    normal = a + bat.dir * math.pi / 2
    s, off = 0.3 * spec.length, spec.base_radius + game.pf.ball.radius + 0.0005
    game.place_ball(
        (
            spec.pivot[0] + s * math.cos(a) + off * math.cos(normal),
            spec.pivot[1] + s * math.sin(a) + off * math.sin(normal),
        )
    )
    game.advance(0.3)
    x, y, vx, vy = game.ball_state()
    along = (x - spec.pivot[0]) * math.cos(a) + (y - spec.pivot[1]) * math.sin(a)
    assert along > s + 0.005  # moved towards the tip
    assert vx * math.cos(a) + vy * math.sin(a) > 0.05


def _stroke(game, side):
    game.press(side)
    tip = 0.0
    for _ in range(60):
        game.advance(0.001)
        tip = max(tip, game.bats[side].tip_speed())
    return game.bats[side].stroke_time, tip


@pytest.mark.parametrize("side", ["left", "right"])
def test_flipper_stroke_and_tip_speed(game, side):
    stroke, tip = _stroke(game, side)
    assert 0.020 <= stroke <= 0.035
    assert 4.0 <= tip <= 7.0
    # Held: it stays up; released: the spring brings it back to rest.
    game.advance(0.5)
    assert game.flipper_up(side)
    game.release(side)
    game.advance(0.2)
    assert not game.flipper_up(side)
    assert game.flipper_angle(side) == pytest.approx(game.bats[side].rest)


def test_coil_strength_varies_shot_to_shot():
    strokes = set()
    for seed in range(6):
        g = PinballGame("default", seed=seed)
        g.press("left")
        strokes.add(round(g.bats["left"].strength, 6))
    assert len(strokes) == 6


def test_cradled_ball_stays_cradled_while_held(game):
    x, y = game.cradle("left")
    game.advance(2.0)
    x2, y2, vx, vy = game.ball_state()
    assert math.hypot(x2 - x, y2 - y) < 0.001
    assert speed((x2, y2, vx, vy)) < 0.01


def test_full_flip_from_the_cradle_launches_4_to_10_m_s(game):
    # Release the cradle, let the ball roll down the bat to the middle of the flipper (the
    # shot a player makes from a cradle) and flip.
    game.cradle("left")
    game.release("left")
    spec = game.bats["left"].spec
    for _ in range(2000):
        x, y, *_ = game.ball_state()
        if math.hypot(x - spec.pivot[0], y - spec.pivot[1]) >= 0.6 * spec.length:
            break
        game.advance(0.001)
    game.press("left")
    vmax = 0.0
    for _ in range(120):
        game.advance(0.001)
        vmax = max(vmax, speed(game.ball_state()))
    assert 4.0 <= vmax <= 10.0


@pytest.mark.parametrize("point", ["upper", "middle", "lower"])
def test_ramp_drop_arrives_rolling_onto_the_left_flipper(game, point):
    game.drop(f"left.{point}")
    bat = game.bats["left"]
    spec = bat.spec
    touched = None
    for _ in range(300):
        for e in game.advance(0.01):
            if e.kind == "contact" and e.element == "flipper_left" and touched is None:
                touched = e.t
        if touched is not None:
            break
    assert touched is not None, "the ball never reached the left flipper"
    # For the next 0.1 s it rolls along the bat towards the tip, never more than a small hop
    # (3 mm) off its surface.
    a = bat.rest
    along = 0.0
    while along < 0.9 * spec.length:
        game.advance(0.005)
        x, y, vx, vy = game.ball_state()
        along = (x - spec.pivot[0]) * math.cos(a) + (y - spec.pivot[1]) * math.sin(a)
        assert bat.surface_distance((x, y)) - game.pf.ball.radius < 0.003
        assert vx * math.cos(a) + vy * math.sin(a) > 0.1


def _segments(game):
    """Every solid segment of the table with the ball's collision side data."""
    import pymunk

    out = []
    for shape, name in game.table.names.items():
        # One-way gates are crossed on purpose; test_gate_is_one_way covers them.
        if (
            isinstance(shape, pymunk.Segment)
            and not shape.sensor
            and shape.collision_type not in (DRAIN, RAMP, GATE)
        ):
            a, b = shape.a, shape.b
            if (b - a).length > 0.02:
                on_ramp = shape.filter.categories == RAMP_LAYER
                out.append((name, (a.x, a.y), (b.x, b.y), shape.radius, on_ramp))
    return out


def _side(p, a, b) -> float:
    return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])


def _within(p, a, b) -> bool:
    ab = (b[0] - a[0], b[1] - a[1])
    t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / (ab[0] ** 2 + ab[1] ** 2)
    return 0.05 < t < 0.95


@pytest.mark.parametrize("playfield", PLAYFIELDS)
def test_no_tunnelling_through_walls_at_15_m_s(playfield):
    rng = np.random.default_rng(11)
    game = PinballGame(playfield, seed=1)
    segs = _segments(game)
    r = game.pf.ball.radius
    crossed = []
    trials = 0
    for k in range(160):
        name, a, b, rad, on_ramp = segs[k % len(segs)]
        t = rng.uniform(0.2, 0.8)
        px, py = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
        nx, ny = -(b[1] - a[1]), b[0] - a[0]
        n = math.hypot(nx, ny)
        nx, ny = nx / n, ny / n
        sgn = 1 if rng.random() < 0.5 else -1
        dist = rad + r + rng.uniform(0.001, 0.02)  # random phase of the step against the wall
        start = (px + sgn * nx * dist, py + sgn * ny * dist)
        tb = game.pf.table
        if not (tb.x_min + r < start[0] < tb.x_max - r and tb.y_min + r < start[1] < tb.y_max - r):
            continue
        ang = rng.uniform(-0.6, 0.6)  # up to ~35 deg off the normal
        dx, dy = -sgn * nx, -sgn * ny
        vx = 15.0 * (dx * math.cos(ang) - dy * math.sin(ang))
        vy = 15.0 * (dx * math.sin(ang) + dy * math.cos(ang))
        game.reset(1)
        try:
            game.place_ball(start, (vx, vy), rolling=False, on_ramp=on_ramp)
        except ValueError:
            continue
        if _overlaps_other(game, start, r):
            continue
        trials += 1
        side0 = _side(start, a, b)
        for _ in range(15):
            game.advance(0.001)
            if not game.ball_in_play:
                break
            x, y, *_ = game.ball_state()
            if (
                _within((x, y), a, b)
                and _side((x, y), a, b) * side0 < 0
                and _dist_to_line((x, y), a, b) < rad + r
            ):
                crossed.append((name, start, (vx, vy)))
                break
    assert trials > 80
    assert not crossed, f"ball crossed walls: {crossed[:3]}"


@pytest.mark.parametrize("playfield", PLAYFIELDS)
def test_gate_is_one_way(playfield):
    game = PinballGame(playfield, seed=1)
    gate = game.pf.gates[0]
    (ax, ay), (bx, by) = gate.points
    mx, my = (ax + bx) / 2, (ay + by) / 2
    px, py = math.cos(math.radians(gate.pass_deg)), math.sin(math.radians(gate.pass_deg))
    a, b = (ax, ay), (bx, by)
    below = (mx - 0.03 * px, my - 0.03 * py)
    # Along the pass direction the ball goes through...
    game.place_ball(below, (3 * px, 3 * py), rolling=False)
    game.advance(0.03)
    assert _side(game.ball_state()[:2], a, b) * _side(below, a, b) < 0
    # ...against it, even at 15 m/s, it bounces back.
    above = (mx + 0.03 * px, my + 0.03 * py)
    for _ in range(3):
        game.reset(1)
        game.place_ball(above, (-15 * px, -15 * py), rolling=False)
        for _ in range(20):
            game.advance(0.001)
            p = game.ball_state()[:2]
            assert not _within(p, a, b) or _side(p, a, b) * _side(above, a, b) > 0

    # ...and a ball on its face rolling or bouncing along it (partly along the pass
    # direction) stays on the face's side: it used to drop through into the shooter lane.
    ux, uy = bx - ax, by - ay
    n = math.hypot(ux, uy)
    for along in (0.1, 0.3, -0.3):
        game.reset(1)
        r = game.pf.ball.radius + 0.0035  # touching the 4 mm gate
        on_face = (mx + r * px, my + r * py)
        game.place_ball(on_face, (along * ux / n, along * uy / n), rolling=False)
        for _ in range(300):
            game.advance(0.001)
            p = game.ball_state()[:2]
            assert not _within(p, a, b) or _side(p, a, b) * _side(on_face, a, b) > 0, along


@pytest.mark.parametrize("playfield", PLAYFIELDS)
def test_random_play_never_traps_the_ball(playfield):
    """In 10 min of random flipping the ball never lies still for 3 s off the flippers.

    A ball at rest elsewhere is lost to the agents (four flipper actions, no plunger): the
    default table had a pocket between ramp D's rail and the shooter gate that caught one
    ball every ~40 s of random play, and the gate let balls drop back into the lane."""
    from pipeline.sim.env import PinballEnv

    env = PinballEnv(playfield, task="direct", decision_hz=10, max_steps=10**9)
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    (lx, _), (rx, _) = (env.game.pf.flippers[s].pivot for s in ("left", "right"))
    still, trapped = 0, []
    for _ in range(6000):
        action = int(rng.integers(4)) if rng.random() < 0.3 else 2  # 2: both bats down
        _, _, terminated, _, info = env.step(action)
        x, y, vx, vy = info["ball"]
        by_the_bats = y < 0.06 and lx - 0.05 < x < rx + 0.05
        still = still + 1 if math.hypot(vx, vy) < 0.01 and not by_the_bats else 0
        if still == 30:
            trapped.append((round(x, 3), round(y, 3)))
        if terminated or still == 30:
            env.reset(seed=int(rng.integers(2**31)))
            still = 0
    assert not trapped, f"ball trapped at {trapped[:5]}"


def _dist_to_line(p, a, b):
    return abs(_side(p, a, b)) / math.hypot(b[0] - a[0], b[1] - a[1])


def _overlaps_other(game, p, r) -> bool:
    hits = game.space.point_query(p, r, __import__("pymunk").ShapeFilter())
    return any(h.shape is not game.ball.shape and not h.shape.sensor for h in hits)


@pytest.mark.parametrize("playfield", PLAYFIELDS)
def test_no_tunnelling_through_flippers_at_15_m_s(playfield):
    rng = np.random.default_rng(5)
    passed = []
    for k in range(60):
        game = PinballGame(playfield, seed=k)
        side = "left" if k % 2 == 0 else "right"
        bat = game.bats[side]
        spec = bat.spec
        a = bat.rest
        normal = a + bat.dir * math.pi / 2
        s = rng.uniform(0.2, 0.9) * spec.length
        dist = spec.base_radius + game.pf.ball.radius + rng.uniform(0.002, 0.03)
        start = (
            spec.pivot[0] + s * math.cos(a) + dist * math.cos(normal),
            spec.pivot[1] + s * math.sin(a) + dist * math.sin(normal),
        )
        v = (-15 * math.cos(normal), -15 * math.sin(normal))
        game.place_ball(start, v, rolling=False)
        if k % 3 == 0:
            game.press(side)  # meet a swinging bat at a random phase
        game.advance(rng.uniform(0, 0.002))
        for _ in range(20):
            game.advance(0.001)
            if not game.ball_in_play:
                break
            x, y, *_ = game.ball_state()
            rel = (x - spec.pivot[0]) * math.cos(normal) + (y - spec.pivot[1]) * math.sin(normal)
            along = (x - spec.pivot[0]) * math.cos(a) + (y - spec.pivot[1]) * math.sin(a)
            if rel < 0 and 0 < along < spec.length and not game.bats[side].moving:
                passed.append((k, start))
                break
    assert not passed, f"ball went through a flipper: {passed[:3]}"


def test_same_seed_same_game_bit_for_bit():
    def play(seed):
        g = PinballGame("default", seed=seed)
        g.start()
        g.pull_plunger()
        g.advance(0.7)
        g.release_plunger()
        trace = []
        for _ in range(600):
            g.advance(0.01)
            x, y, vx, vy = g.ball_state()
            near = g.ball_in_play and y < 0.08 and vy < 0
            g.set_flippers(near and x < 0.08, near and x > 0.06)
            trace.append((x, y, vx, vy, g.flipper_angle("left"), g.score))
        return trace, [e.as_dict() for e in g.events]

    assert play(3) == play(3)
    assert play(3) != play(4)


def test_events_carry_simulation_time_and_score(game):
    game.start()
    launch = game.release_plunger(strength=0.6)
    assert launch == pytest.approx(0.6 * game.pf.plunger.max_speed)
    events = []
    for _ in range(40):
        events += game.advance(0.25)
        if game.game_over:
            break
    kinds = {e.kind for e in events}
    assert "contact" in kinds
    times = [e.t for e in events]
    assert times == sorted(times)
    assert all(0 <= t <= game.t + 1e-9 for t in times)
    scored = sum(e.value for e in events if e.kind == "score")
    assert game.score == scored


def test_slingshot_and_bumper_kicks():
    game = PinballGame("default", seed=2)
    sling = game.pf.slingshots[0]
    i, j = sling.kick_edge
    a, b = sling.points[i], sling.points[j]
    mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    kicker = next(k for k in game.table.kickers.values() if k.name == sling.name)
    nx, ny = kicker.normal
    game.place_ball((mid[0] + nx * 0.03, mid[1] + ny * 0.03), (-nx * 0.5, -ny * 0.5))
    ev = game.advance(0.1)
    kicks = [e for e in ev if e.kind == "kick"]
    assert kicks and kicks[0].element == sling.name
    assert 2.2 <= kicks[0].value <= 2.2 + 0.8 * 0.7
    bumper = game.pf.bumpers[0]
    cx, cy = bumper.center
    game.reset(2)
    d = bumper.radius + game.pf.ball.radius + 0.01
    game.place_ball((cx, cy - d), (0.0, 0.3))
    ev = game.advance(0.1)
    kicks = [e for e in ev if e.kind == "kick"]
    assert kicks and kicks[0].element == bumper.name
    assert kicks[0].value == pytest.approx(bumper.kick_speed + 0.8 * 0.3, abs=0.15)


def test_drain_ends_the_ball_and_the_game():
    game = PinballGame("default", seed=2)
    game.start()
    balls = game.pf.rules.balls_per_game
    for n in range(balls):
        assert game.ball_number == n + 1
        # Put the ball straight into the gap between the flippers.
        mid = (game.pf.flippers["left"].pivot[0] + game.pf.flippers["right"].pivot[0]) / 2
        game.place_ball((mid, -0.04), (0.0, -1.0))
        ev = game.advance(0.2)
        assert any(e.kind == "drain" for e in ev)
    assert game.game_over and not game.game_running


def test_ramp_entrance_returns_the_ball_to_the_left_ramp():
    game = PinballGame("default", seed=2)
    t = game.pf.targets["C"]
    f = math.radians(t.facing_deg)
    start = (t.center[0] + 0.08 * math.cos(f), t.center[1] + 0.08 * math.sin(f))
    game.place_ball(start, (-2.0 * math.cos(f), -2.0 * math.sin(f)), rolling=False)
    ev = game.advance(0.3)
    assert any(e.kind == "ramp_enter" and e.element == "C" for e in ev)
    assert not game.ball_in_play
    ev = game.advance(game.pf.rules.ramp_transit_s + 0.1)
    assert any(e.kind == "ramp_exit" for e in ev)
    x, y, *_ = game.ball_state()
    ux, uy = game.pf.drop_point("left.upper")
    assert math.hypot(x - ux, y - uy) < 0.1


def test_stand_target_hit_is_an_event():
    game = PinballGame("default", seed=2)
    t = game.pf.targets["A"]
    f = math.radians(t.facing_deg)
    start = (t.center[0] + 0.06 * math.cos(f), t.center[1] + 0.06 * math.sin(f))
    game.place_ball(start, (-2.0 * math.cos(f), -2.0 * math.sin(f)), rolling=False)
    ev = game.advance(0.1)
    hits = [e for e in ev if e.kind == "target_hit"]
    assert hits and hits[0].element == "A"
    assert game.score >= game.pf.scoring["A"]


def test_dt_is_configurable_and_bounded():
    pf = load_playfield("default")
    assert PinballGame(pf, dt=0.0005).dt == 0.0005
    with pytest.raises(ValueError, match="physics step"):
        PinballGame(pf, dt=0.002)
