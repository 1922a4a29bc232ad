"""Gymnasium environment of the thesis' model-free experiments (chapter 3).

:class:`PinballEnv` is registered as ``pinball/Pinball-v0`` when :mod:`pipeline.sim` is
imported. One decision step holds the flipper buttons of the chosen action (Table 3.1) for
``1 / decision_hz`` seconds of simulation. The tasks are those of sections 3.3 and 3.6:

- ``target``: the ball starts at a fixed point above the left flipper (plus ``noise``) and
  the agent scores one target for 300 frames (section 3.3); rewards of Table 3.2;
- ``cradle``: the ball is dropped from a random point above the flippers and the agent has
  4 s to catch it in a cradle; rewards of Table 3.5;
- ``shoot_from_cradle``: the ball starts cradled on a flipper and the agent shoots it at a
  random target; rewards of Table 3.2; the episode ends at the first hit of the target, where
  the modular scheme of section 3.6.2 hands control back to the cradling agent;
- ``direct``: a random target, the ball dropped from a random point, 5 s; Table 3.2.

Every episode ends when the ball drains. ``holding_cost`` c (off, 0, in the thesis' setup)
is the ablation beyond the thesis: -c per decision while a still ball lies on a raised bat, in
every task, so that no agent is paid to keep the ball rather than play it.

Observations are the six motion features of section 3.5, ``(x, y, xdot, ydot, left_up,
right_up)`` in metres, m/s and 0/1, or the stack of the last four 84 x 84 grayscale frames of
the virtual camera over the flippers (section 3.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pymunk
from gymnasium import spaces

from pipeline.playfield import Playfield, load_playfield
from pipeline.sim import events as ev
from pipeline.sim.game import SIDES, PinballGame
from pipeline.sim.render import flipper_view, get_renderer, render_rgb

TASKS = ("target", "cradle", "shoot_from_cradle", "direct")
OBS_KINDS = ("features", "pixels")
INCENTIVES = ("none", "field", "horizontal")
# Table 3.1, in its order: (left flipper up, right flipper up) for actions 0..3.
ACTIONS: tuple[tuple[bool, bool], ...] = (
    (True, False),
    (False, True),
    (False, False),
    (True, True),
)
TARGET_FRAMES = 300  # section 3.3: "the duration of each game episode was set to 300 frames"
DURATION_S = {"cradle": 4.0, "shoot_from_cradle": 5.0, "direct": 5.0}  # sections 3.6.1.x
FRAME_STACK = 4  # section 3.4: four consecutive frames
FRAME_SIZE = 84
# The thesis gives no unit for the incentives' distance (eq. 3.7, 3.8). In decimetres a ball
# 10 cm from the target earns C/2 from eq. 3.7, so C is comparable with the rewards of
# Table 3.2; in metres the incentive would be almost flat over the table, in inches ~0.
INCENTIVE_UNIT_M = 0.1
# A ball is cradled when it rests (slower than this) on a held-up flipper for CRADLE_HOLD_S.
CRADLE_SPEED = 0.05  # m/s
CRADLE_HOLD_S = 0.2
_CRADLE_GAP = 0.004  # m, between ball and bat surface that still counts as lying on it
# A cradled ball lies in the crook by the pivot: on the inner part of the bat, from where a
# flip can aim it. Farther out it is only balanced on the bat, not cradled.
_CRADLE_REACH = 0.6  # fraction of the bat length from the pivot
_BAT_NAMES = {f"flipper_{s}": s for s in SIDES}
_MAX_SPEED = 15.0  # m/s, the features' velocity bound (clipped beyond)


@dataclass(frozen=True)
class Rewards:
    """Reward values: Table 3.2 (``swing``, ``flipper_hit``, ``target``) and Table 3.5
    (``cradled``, ``cradle_flip``). ``drain`` is the penalty for losing the ball that section
    3.3 mentions as a tunable; the thesis' tables have none, hence 0."""

    swing: float = -0.9
    flipper_hit: float = 1.0
    target: float = 10.0
    drain: float = 0.0
    cradled: float = 1.0
    cradle_flip: float = -0.1


def field_incentive(ball_xy, target_xy, c: float = 1.0) -> float:
    """Eq. 3.7: ``C / (d^2 + 1)``, ``d`` the ball-target distance in decimetres."""
    d = math.hypot(ball_xy[0] - target_xy[0], ball_xy[1] - target_xy[1]) / INCENTIVE_UNIT_M
    return c / (d * d + 1.0)


def horizontal_incentive(prev_xy, ball_xy, target_xy, c: float = 1.0) -> float:
    """Eq. 3.8: ``C / (d + 1)`` when the ball crossed the target's horizontal line
    ``y = y_target`` between ``prev_xy`` and ``ball_xy`` (either way), else 0.

    ``d`` is the distance in decimetres from the crossing point, linearly interpolated
    between the two positions, to the target's centre.
    """
    yt = target_xy[1]
    a, b = prev_xy[1] - yt, ball_xy[1] - yt
    if not (a * b < 0 or (b == 0 and a != 0)):
        return 0.0
    x = prev_xy[0] + (ball_xy[0] - prev_xy[0]) * a / (a - b)
    return c / (abs(x - target_xy[0]) / INCENTIVE_UNIT_M + 1.0)


class PinballEnv(gym.Env):
    """The pinball MDP of thesis chapter 3 on the simulator; see the module docstring.

    ``target``: the target to score; ``None`` is A for task ``target`` and a random target
    per episode for the others, as is ``"random"``. ``max_steps`` (decision steps) overrides
    the task's duration. ``noise`` (m) is the standard deviation of the start position.
    ``end_on_hit`` ends the episode at the first target hit (default: only for
    ``shoot_from_cradle``). ``cradle_side``: ``left``, ``right`` or ``random`` for
    ``shoot_from_cradle``. ``reset(options={"target": name})`` picks an episode's target.

    ``info`` holds the step's ``events`` (:meth:`Event.as_dict` each), the game ``score``,
    the ``target``, the ``ball`` state (x, y, xdot, ydot; NaN off the table), the simulation
    time ``t``, the ``flipper_hits`` (sides) and ``target_hits`` of the step, ``cradled``.

    Neither observation shows which target is wanted, as in the thesis: the six features
    have no slot for it and the targets lie outside the camera's view. Tasks with random
    targets put it in ``info["target"]``; ``target_obs=True`` also appends the wanted
    target's centre ``(x, y)`` (m) to the features, for section 3.6's random targets: an
    agent that is not told the target cannot aim at it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        playfield: str | Path | Playfield = "default",
        obs: str = "features",
        task: str = "target",
        decision_hz: float = 50.0,
        target: str | None = None,
        incentive: str = "none",
        incentive_c: float = 1.0,
        max_steps: int | None = None,
        noise: float = 0.002,
        render_mode: str | None = None,
        rewards: Rewards | None = None,
        end_on_hit: bool | None = None,
        cradle_side: str = "random",
        render_size: tuple[int, int] = (256, 570),
        target_obs: bool = False,
        holding_cost: float = 0.0,
    ):
        _choose("obs", obs, OBS_KINDS)
        _choose("task", task, TASKS)
        _choose("incentive", incentive, INCENTIVES)
        _choose("cradle_side", cradle_side, SIDES + ("random",))
        if render_mode is not None:
            _choose("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        if not decision_hz > 0:
            raise ValueError(f"decision_hz must be > 0, got {decision_hz}")
        if noise < 0:
            raise ValueError(f"noise must be >= 0 m, got {noise}")
        if target_obs and obs != "features":
            raise ValueError("target_obs appends the target to the features; obs is 'pixels'")
        if not (math.isfinite(holding_cost) and holding_cost >= 0):
            raise ValueError(f"holding_cost must be >= 0 per decision, got {holding_cost!r}")
        pf = playfield if isinstance(playfield, Playfield) else load_playfield(playfield)
        self.game = PinballGame(pf, seed=0)
        if target not in (None, "random") and target not in pf.targets:
            raise ValueError(f"target '{target}' unknown; {pf.name} has {sorted(pf.targets)}")
        if task == "cradle" and incentive != "none":
            raise ValueError("incentive needs a target; task 'cradle' has none")
        if task != "cradle" and not pf.targets:
            raise ValueError(f"task '{task}' needs a target; {pf.name} has none")
        self.obs_kind, self.task = obs, task
        self.decision_hz = float(decision_hz)
        self.fixed_target = ("A" if task == "target" else None) if target is None else target
        if self.fixed_target == "random":
            self.fixed_target = None
        self.incentive, self.incentive_c = incentive, float(incentive_c)
        self.holding_cost = float(holding_cost)
        if max_steps is None:
            max_steps = (
                TARGET_FRAMES if task == "target" else round(DURATION_S[task] * self.decision_hz)
            )
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = int(max_steps)
        self.noise = float(noise)
        self.rewards = rewards or Rewards()
        self.end_on_hit = task == "shoot_from_cradle" if end_on_hit is None else end_on_hit
        self.cradle_side = cradle_side
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.metadata = {**self.metadata, "render_fps": self.decision_hz}
        self.targets = sorted(pf.targets)

        self.action_space = spaces.Discrete(len(ACTIONS))
        self.target_obs = bool(target_obs)
        if obs == "features":
            tb = pf.table
            low = [tb.x_min, tb.y_min, -_MAX_SPEED, -_MAX_SPEED, 0, 0]
            high = [tb.x_max, tb.y_max, _MAX_SPEED, _MAX_SPEED, 1, 1]
            if self.target_obs:
                low, high = low + [tb.x_min, tb.y_min], high + [tb.x_max, tb.y_max]
            low, high = np.array(low, np.float32), np.array(high, np.float32)
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        else:
            shape = (FRAME_STACK, FRAME_SIZE, FRAME_SIZE)
            self.observation_space = spaces.Box(0, 255, shape, dtype=np.uint8)
            self._camera = get_renderer(self.game, flipper_view(pf), FRAME_SIZE, FRAME_SIZE)
            self._frames = np.zeros(shape, np.uint8)
        self.target = self.fixed_target or self.targets[0]
        self._reset_state()

    # --- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode of the task; the game is seeded from the env's generator."""
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        g = self.game
        g.reset(int(rng.integers(2**63)))
        pick = options.get("target", self.fixed_target)
        if pick is not None and pick not in g.pf.targets:
            raise ValueError(f"target '{pick}' unknown; {g.pf.name} has {self.targets}")
        self.target = pick if pick is not None else self.targets[rng.integers(len(self.targets))]
        if self.task == "target":
            x, y = self._start_above_left_flipper()
            g.place_ball(
                (x + self.noise * rng.standard_normal(), y + self.noise * rng.standard_normal())
            )
        elif self.task == "shoot_from_cradle":
            side = self.cradle_side if self.cradle_side != "random" else SIDES[rng.integers(2)]
            g.cradle(side)
        else:
            g.place_ball(self._random_drop(rng))
        self._reset_state()
        if self.obs_kind == "pixels":
            self._camera.draw(g, out=self._frames[-1])
            self._frames[:-1] = self._frames[-1]
        return self._observe(), self._info([], 0)

    def step(self, action):
        """Hold action ``action``'s buttons for one decision period; Table 3.2 / 3.5 rewards."""
        try:
            buttons = ACTIONS[action]
        except (IndexError, TypeError):
            raise ValueError(f"action {action!r} is not in {self.action_space}") from None
        g = self.game
        self._steps += 1
        first = len(g.events)
        g.set_flippers(*buttons)
        # Advance to the step's due time, so that rates which are no whole number of physics
        # steps keep in time over an episode instead of drifting by rounding.
        g.advance(self._t0 + self._steps / self.decision_hz - g.t)
        events = g.events[first:]
        self._hit_sides = self._flipper_hits(events)
        rw = self.rewards
        swings = sum(1 for e in events if e.kind == ev.FLIPPER and e.detail == "pressed")
        drained = any(e.kind == ev.DRAIN for e in events)
        terminated = drained
        # Tracked in every task: the modular controller (section 3.6.2) hands over on it.
        cradled = self._update_cradle()
        if self.task == "cradle":
            reward = rw.cradle_flip * swings
            if cradled:
                reward += rw.cradled
                terminated = True
            target_hits = 0
        else:
            target_hits = self._count_target_hits(events)
            reward = (
                rw.swing * swings
                + rw.flipper_hit * len(self._hit_sides)
                + rw.target * target_hits
                + self._incentive()
            )
            if target_hits and self.end_on_hit:
                terminated = True
        if drained:
            reward += rw.drain
        if self._held:
            reward -= self.holding_cost
        self._remember_ball()
        truncated = not terminated and self._steps >= self.max_steps
        if self.obs_kind == "pixels":
            self._frames[:-1] = self._frames[1:]
            self._camera.draw(g, out=self._frames[-1])
        return (
            self._observe(),
            float(reward),
            terminated,
            truncated,
            self._info(events, target_hits),
        )

    def place_ball(self, pos, vel=(0.0, 0.0)) -> np.ndarray:
        """Put the ball at ``pos`` (m) with velocity ``vel`` (m/s) mid-episode, for tests and
        curricula; returns the new observation (the newest frame redrawn)."""
        self.game.place_ball(pos, vel)
        self._remember_ball()
        if self.obs_kind == "pixels":
            self._camera.draw(self.game, out=self._frames[-1])
        return self._observe()

    def render(self):
        """The whole table in colour, ``(height, width, 3)`` uint8, target highlighted."""
        if self.render_mode == "rgb_array":
            return render_rgb(self.game, *self.render_size, highlight=self.target)
        return None

    # --- episode set-up ------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._steps = 0
        self._t0 = self.game.t
        self._hit_sides: list[str] = []
        self._paid = {s: False for s in SIDES}  # this swing's hit already rewarded
        self._cradle_s = 0.0
        self._cradled = False
        self._held = False  # this step ended with the ball still on a raised bat
        self._last_xy = (0.0, 0.0)
        self._prev_xy: tuple[float, float] | None = None
        self._remember_ball()

    def _start_above_left_flipper(self) -> tuple[float, float]:
        """Section 3.3's fixed start: the playfield's ``above_left_flipper`` start point."""
        pf = self.game.pf
        if "above_left_flipper" in pf.starts:
            return pf.starts["above_left_flipper"]
        px, py = pf.flippers["left"].pivot
        return (px + 0.035, py + 0.16)

    def _random_drop(self, rng: np.random.Generator) -> tuple[float, float]:
        """A random point above the flippers where the ball touches nothing.

        x is uniform over the middle 80 % of the span between the pivots, y from 0.15 m to
        0.30 m above them: the ball reaches the flippers with the speeds of a game's
        falling ball (up to ~0.7 m/s), from either side.
        """
        pf = self.game.pf
        (lx, ly), (rx, ry) = pf.flippers["left"].pivot, pf.flippers["right"].pivot
        span = rx - lx
        r = pf.ball.radius
        for _ in range(100):
            p = (lx + span * rng.uniform(0.1, 0.9), max(ly, ry) + rng.uniform(0.15, 0.30))
            near = self.game.space.point_query(p, r, pymunk.ShapeFilter())
            if not any(not q.shape.sensor for q in near):  # sensors (drain, ramps) are air
                return p
        raise RuntimeError(f"{pf.name}: found no free spot above the flippers to drop the ball")

    # --- rewards ---------------------------------------------------------------------------
    def _flipper_hits(self, events) -> list[str]:
        """Sides whose bat hit the ball on its way up in this step, each paid once per swing.

        The game reports a ``flipper_hit`` when a contact begins while a bat swings up, or
        when a bat is pressed under a ball already lying on it (a cradled ball).
        """
        hits = []
        for e in events:
            if e.kind == ev.FLIPPER and e.detail == "pressed":
                self._paid[_BAT_NAMES[e.element]] = False
            elif e.kind == ev.FLIPPER_HIT:
                side = _BAT_NAMES[e.element]
                if not self._paid[side]:
                    self._paid[side] = True
                    hits.append(side)
        return hits

    def _count_target_hits(self, events) -> int:
        """Hits of the episode's target in this step: the game's ``target_hit`` events, which
        count a stand-up target struck on its face (debounced) and a ramp entered."""
        return sum(1 for e in events if e.kind == ev.TARGET_HIT and e.element == self.target)

    def _incentive(self) -> float:
        if self.incentive == "none" or not self.game.ball_in_play:
            return 0.0
        x, y, _, _ = self.game.ball_state()
        tgt = self.game.pf.targets[self.target].center
        if self.incentive == "field":
            return field_incentive((x, y), tgt, self.incentive_c)
        if self._prev_xy is None:
            return 0.0
        return horizontal_incentive(self._prev_xy, (x, y), tgt, self.incentive_c)

    def _update_cradle(self) -> bool:
        """Accumulate the time the ball has lain still on a held-up bat; True once cradled."""
        self._held = self._cradle_side() is not None
        if not self._held:
            # Off the cradle: no longer cradled (the modular controller reads this flag in
            # the direct task's long games; a stale one handed a flying ball to the shooter).
            self._cradle_s = 0.0
            self._cradled = False
            return False
        self._cradle_s += 1.0 / self.decision_hz
        # Half a step of slack: 0.2 s at 50 Hz must take 10 steps, not 11 by round-off.
        self._cradled = self._cradle_s >= CRADLE_HOLD_S - 0.5 / self.decision_hz
        return self._cradled

    def _cradle_side(self) -> str | None:
        """The flipper the ball lies still on while it is held up, if any."""
        g = self.game
        if not g.ball_in_play:
            return None
        x, y, vx, vy = g.ball_state()
        if math.hypot(vx, vy) >= CRADLE_SPEED:
            return None
        r = g.pf.ball.radius
        for side in SIDES:
            bat = g.bats[side]
            if not (bat.pressed and not bat.moving and g.flipper_up(side)):
                continue
            spec = bat.spec
            a = bat.angle
            ux, uy = math.cos(a), math.sin(a)
            qx, qy = x - spec.pivot[0], y - spec.pivot[1]
            s = min(max(qx * ux + qy * uy, 0.0), spec.length)
            if s > _CRADLE_REACH * spec.length:  # e.g. balanced on the tips of both bats
                continue
            # The bat tapers from base_radius to tip_radius along its length.
            half = spec.base_radius + (spec.tip_radius - spec.base_radius) * s / spec.length
            gap = math.hypot(qx - s * ux, qy - s * uy) - half - r
            upper = (-uy * qx + ux * qy) * bat.dir > 0  # on the face that looks up-field
            if gap < _CRADLE_GAP and upper:
                return side
        return None

    # --- observations --------------------------------------------------------------------
    def _remember_ball(self) -> None:
        g = self.game
        if g.ball_in_play:
            x, y, _, _ = g.ball_state()
            self._prev_xy = (x, y)
            self._last_xy = (x, y)
        else:
            self._prev_xy = None

    def _observe(self) -> np.ndarray:
        if self.obs_kind == "pixels":
            return self._frames.copy()
        g = self.game
        if g.ball_in_play:
            x, y, vx, vy = g.ball_state()
        else:  # drained or on a ramp: where it was last seen, not moving
            (x, y), vx, vy = self._last_xy, 0.0, 0.0
        # The table keeps the position in bounds; only the speeds can pass theirs.
        m = _MAX_SPEED
        vx, vy = min(max(vx, -m), m), min(max(vy, -m), m)
        features = [x, y, vx, vy, g.flipper_up("left"), g.flipper_up("right")]
        if self.target_obs:
            features += g.pf.targets[self.target].center
        return np.array(features, np.float32)

    def _info(self, events, target_hits: int) -> dict[str, Any]:
        g = self.game
        return {
            "events": events,  # pipeline.sim.events.Event records; .as_dict() for plain dicts
            "score": g.score,
            "target": self.target,
            "ball": g.ball_state(),
            "t": g.t,
            "flipper_hits": list(self._hit_sides),
            "target_hits": target_hits,
            "cradled": self._cradled,
            "held": self._held,  # the ball lies still on a raised bat (what holding_cost charges)
        }


def _choose(key: str, value, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"{key}={value!r} is not one of {list(allowed)}")
