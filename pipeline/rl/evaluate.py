"""Greedy evaluation games (the save-point evaluations of Figures 3.3 and 3.4).

Game ``i`` of an evaluation is reset with seed ``seed + i``: every save point of a run,
and any other policy given the same ``seed``, plays the very same games, so differences
between save points are the policy's, not the draw of games'.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import pipeline.sim  # noqa: F401  (registers pinball/Pinball-v0)
from pipeline.sim import events as ev

ENV_ID = "pinball/Pinball-v0"
Policy = Callable[[np.ndarray], int]


def greedy_policy(q_network: nn.Module, device: str | torch.device | None = None) -> Policy:
    """``obs -> argmax_a Q(obs, a)`` for one observation (eq. 3.5 with epsilon 0).

    ``device`` defaults to the network's; a network elsewhere is copied there, never moved.
    Ties go to the lowest action index.
    """
    here = next(q_network.parameters()).device
    device = here if device is None else torch.device(device)
    if device != here:
        q_network = copy.deepcopy(q_network).to(device)

    def act(obs: np.ndarray) -> int:
        with torch.inference_mode():
            q = q_network(torch.as_tensor(obs, device=device).unsqueeze(0))
        return int(q.argmax(dim=1).item())

    return act


def random_policy(seed: int, n_actions: int = 4) -> Policy:
    """Uniformly random actions from its own generator: the baseline of an untrained agent."""
    rng = np.random.default_rng(seed)
    return lambda obs: int(rng.integers(n_actions))


def evaluate(
    q_network_or_policy: nn.Module | Policy,
    env_kwargs: dict[str, Any],
    games: int,
    seed: int,
    device: str | torch.device | None = None,
    epsilon: float = 0.0,
) -> dict[str, Any]:
    """Play ``games`` games of ``pinball/Pinball-v0(**env_kwargs)`` with a greedy Q-network
    (or any ``obs -> action`` policy) and summarise them.

    ``epsilon`` > 0 replaces each action by a uniformly random one with that probability (the
    Nature DQN's evaluation, 0.05), drawn from a stream of its own seeded by ``seed``: the
    games themselves stay those of ``seed``, whatever ``epsilon`` is.

    Returns per-game means (and standard deviations) of the ``return`` (sum of rewards),
    the game ``score`` at the end, the ``hit_rate`` (target hits per game), ``flips``
    (flipper swings, each a press of a button) and ``flipper_hits`` per game, the game
    ``length`` in decision steps and the fraction of games that ``terminated`` (the ball
    drained, the ball cradled, the target hit where that ends the task) rather than ran out
    of time; and the per-game ``returns``.
    """
    if games < 1:
        raise ValueError(f"games must be >= 1, got {games}")
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
    explore = np.random.default_rng([seed, 1])
    net = q_network_or_policy if isinstance(q_network_or_policy, nn.Module) else None
    if net is not None:
        was_training = net.training
        net.eval()
        policy = greedy_policy(net, device)
    else:
        policy = q_network_or_policy
    env = gym.make(ENV_ID, **env_kwargs)
    per_game = {k: [] for k in ("return", "score", "hits", "flips", "flipper_hits", "length")}
    ended = 0
    try:
        for i in range(games):
            obs, info = env.reset(seed=seed + i)
            ret, hits, flips, fhits, length = 0.0, 0, 0, 0, 0
            terminated = truncated = False
            while not (terminated or truncated):
                action = policy(obs)
                if epsilon and explore.random() < epsilon:
                    action = int(explore.integers(env.action_space.n))
                obs, reward, terminated, truncated, info = env.step(action)
                ret += reward
                hits += info["target_hits"]
                flips += count_flips(info["events"])
                fhits += len(info["flipper_hits"])
                length += 1
            ended += bool(terminated)
            for k, v in zip(
                per_game, (ret, info["score"], hits, flips, fhits, length), strict=True
            ):
                per_game[k].append(v)
    finally:
        env.close()
        if net is not None:
            net.train(was_training)
    a = {k: np.asarray(v, np.float64) for k, v in per_game.items()}
    return {
        "games": games,
        "mean_return": float(a["return"].mean()),
        "std_return": float(a["return"].std()),
        "mean_score": float(a["score"].mean()),
        "std_score": float(a["score"].std()),
        "hit_rate": float(a["hits"].mean()),
        "std_hits": float(a["hits"].std()),
        "mean_flips": float(a["flips"].mean()),
        "mean_flipper_hits": float(a["flipper_hits"].mean()),
        "mean_length": float(a["length"].mean()),
        "terminated_fraction": ended / games,
        "returns": [float(r) for r in a["return"]],
    }


def count_flips(events) -> int:
    """Flipper swings among a step's events: presses of a button, as Table 3.2 charges them."""
    return sum(1 for e in events if e.kind == ev.FLIPPER and e.detail == "pressed")
