"""Modular control of thesis section 3.6.2, and the long games that compare it with a direct agent.

The modular scheme chains two agents with a simple rule: the *cradle* agent plays until the
ball lies cradled on a held-up flipper; then the *shoot* agent takes over and shoots; a hit
of the target, or the shot falling back down the playfield (the ball up past the fall line
and then down through it), hands control back to the cradle agent, as does the end of the
shoot agent's turn, as long as the games it was trained on. The direct agent plays alone
throughout.

:func:`long_game` plays one such game for ``seconds`` of simulated time (thesis: 1000 s, 10
points per hit of the target): a drained ball is dropped again at a random point and a hit
target is replaced by a new random one, so that the score counts aimed shots only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.sim.env import DURATION_S, PinballEnv

Policy = Callable[[np.ndarray], int]
POINTS_PER_HIT = 10  # section 3.6.2: "just 10 points for each successful hit to the target"
# The ball is "falling down the playfield" (the shot is over) once it comes down through
# this height above the flipper pivots, moving down.
FALL_LINE_M = 0.25


@dataclass
class ModularController:
    """Rule-based switching between a cradling agent and a shooting agent (section 3.6.2)."""

    cradle: Policy
    shoot: Policy
    mode: str = "cradle"
    switches: int = 0
    shot_up: bool = False  # in shoot mode: the ball has risen past the fall line
    # The shoot agent's turn ends after this many decisions (its training games' length):
    # past it, holding the ball cradled is all it knows. None: no limit.
    max_shoot_steps: int | None = None
    shoot_steps: int = 0

    def reset(self) -> None:
        self.mode = "cradle"

    def act(self, obs: np.ndarray, info: dict, fall_line: float) -> int:
        """The action for ``obs``; ``info`` is the env's last info (cradled, target hits)."""
        if self.mode == "cradle" and info.get("cradled"):
            self._switch("shoot")
        elif self.mode == "shoot":
            _, y, _, vy = info.get("ball", (math.nan,) * 4)
            self.shoot_steps += 1
            over = self.max_shoot_steps is not None and self.shoot_steps >= self.max_shoot_steps
            # "The ball falling down the playfield": the shot's, once it went up. A cradled
            # ball the shoot agent has just taken rolls down its bat, below the line: that
            # handed it straight back (every decision, at the thesis budget).
            self.shot_up = self.shot_up or y > fall_line
            if info.get("target_hits") or over or (self.shot_up and vy < 0 and y < fall_line):
                self._switch("cradle")
        return (self.cradle if self.mode == "cradle" else self.shoot)(obs)

    def _switch(self, mode: str) -> None:
        self.mode = mode
        self.shot_up = False
        self.shoot_steps = 0
        self.switches += 1


def long_game(
    agent: Policy | ModularController,
    seconds: float,
    seed: int,
    playfield: str = "default",
    decision_hz: float = 50.0,
    epsilon: float = 0.0,
    target_obs: bool = False,
) -> dict:
    """Play ``seconds`` of simulated time with random targets and drops; hits x 10 points.

    ``agent`` is a policy (the direct agent) or a :class:`ModularController`; one without
    ``max_shoot_steps`` gets its shoot agent's game length at ``decision_hz``. Besides the
    score: balls drained, the controller's switches, the seconds the ball lay still on a
    raised bat (``held_s``) and the seconds the shoot agent was in control (``shoot_s``).

    ``epsilon`` > 0 replaces each decision by a uniformly random action with that
    probability, from a stream of its own (the drops and targets stay those of ``seed``):
    the Nature DQN's evaluation (epsilon 0.05). A greedy policy on a ball lying still sees
    the same state at every decision and keeps the ball for ever once it holds it there;
    a random action now and then lets it go. ``target_obs``: the agents were trained on
    observations that include the wanted target (:class:`PinballEnv`'s ``target_obs``).
    """
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
    env = PinballEnv(
        playfield=playfield,
        obs="features",
        task="direct",
        decision_hz=decision_hz,
        max_steps=int(round(seconds * decision_hz)),
        end_on_hit=False,
        target_obs=target_obs,
    )
    rng = np.random.default_rng(seed)
    explore = np.random.default_rng([seed, 1])
    modular = isinstance(agent, ModularController)
    if modular and agent.max_shoot_steps is None:
        agent.max_shoot_steps = int(round(DURATION_S["shoot_from_cradle"] * decision_hz))
    fall_line = env.game.pf.flippers["left"].pivot[1] + FALL_LINE_M
    obs, info = env.reset(seed=seed)
    steps = hits = drains = held = shooting = 0
    total = int(round(seconds * decision_hz))
    while steps < total:
        if modular:
            action = agent.act(obs, info, fall_line)
            shooting += agent.mode == "shoot"
        else:
            action = agent(obs)
        if epsilon and explore.random() < epsilon:
            action = int(explore.integers(env.action_space.n))
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        # The ball lying still on a raised bat: kept, not played (a policy from 4-5 s games
        # may hold it for ever; its score then stays where it is).
        held += info["held"]  # the env's own test, the one its holding cost charges
        if info["target_hits"]:
            hits += info["target_hits"]
            env.target = env.targets[rng.integers(len(env.targets))]
        if terminated or truncated:  # the ball drained: a new ball, the clock runs on
            drains += terminated
            env.max_steps = total - steps
            obs, info = env.reset(seed=int(rng.integers(2**31)))
            if modular:
                agent.reset()
    env.close()
    return {
        "seconds": seconds,
        "hits": hits,
        "score": hits * POINTS_PER_HIT,
        "drains": drains,
        "switches": agent.switches if modular else 0,
        "held_s": held / decision_hz,  # the ball still on a raised bat
        "shoot_s": shooting / decision_hz,  # the modular scheme's shoot agent in control
    }
