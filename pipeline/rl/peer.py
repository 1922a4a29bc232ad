"""The peer: Stable-Baselines3's DQN on the same env, budget, seeds and evaluation as ours.

Its hyper-parameters are mapped one to one from a :class:`~pipeline.rl.config.DQNConfig`
(learning rate, replay size, batch, gamma, learning starts, train frequency, target update
interval as a hard copy, Huber loss, gradient clipping, two hidden layers of the same width
with ReLU). One difference cannot be mapped: SB3 decays epsilon linearly over a fraction of
the run, ours exponentially in the number of games (eq. 3.6); the fraction is chosen so that
SB3's epsilon reaches the floor when ours is within 5 % of it. Save points evaluate the
greedy SB3 policy with :func:`pipeline.rl.evaluate.evaluate` on the very games ours is
evaluated on; their wall time is kept out of the throughput, as in :func:`~pipeline.rl.dqn.train`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import pipeline.sim  # noqa: F401  (registers the env)
from pipeline.rl.config import DQNConfig
from pipeline.rl.dqn import ENV_ID, EVAL_SEED_OFFSET
from pipeline.rl.evaluate import evaluate


def sb3_dqn(cfg: DQNConfig, games_per_sample: float) -> dict[str, Any]:
    """Train SB3's DQN as ``cfg`` says; its save-point history like ours.

    ``games_per_sample`` (from our run: games finished per sample) converts eq. 3.6's decay
    in games into SB3's exploration fraction of the run.
    """
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.torch_threads)
    env = gym.make(ENV_ID, **cfg.env_kwargs)
    # Ours is within 5 % of the floor after decay * ln(20) games.
    games_to_floor = cfg.eps_decay * math.log(20.0)
    fraction = min(1.0, games_to_floor / max(games_per_sample * cfg.total_steps, 1e-9))
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=1.0,
        gamma=cfg.gamma,
        train_freq=cfg.train_frequency,
        gradient_steps=cfg.gradient_steps,
        target_update_interval=cfg.target_update_interval,
        exploration_fraction=fraction,
        exploration_initial_eps=cfg.eps_start,
        exploration_final_eps=cfg.eps_final,
        max_grad_norm=cfg.max_grad_norm or 1e9,
        policy_kwargs={"net_arch": [cfg.hidden, cfg.hidden]},
        seed=cfg.seed,
        device="cpu" if cfg.device == "auto" and not torch.cuda.is_available() else "auto",
        verbose=0,
    )
    history: list[dict[str, Any]] = []
    outside = [0.0]
    t0 = time.perf_counter()

    def policy(obs):
        return int(model.predict(obs, deterministic=True)[0])

    def save_point(samples: int) -> None:
        t = time.perf_counter()
        ev = evaluate(policy, cfg.env_kwargs, cfg.eval_games, cfg.seed + EVAL_SEED_OFFSET)
        history.append({
            "samples": samples,
            "wall_s": t - t0,
            "epsilon": float(model.exploration_rate),
            "eval_mean_return": ev["mean_return"],
            "eval_mean_score": ev["mean_score"],
            "eval_hit_rate": ev["hit_rate"],
            "eval_mean_flips": ev["mean_flips"],
        })  # fmt: skip
        outside[0] += time.perf_counter() - t

    class SavePoints(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % cfg.save_every == 0:
                save_point(self.num_timesteps)
            return True

    try:
        model.learn(total_timesteps=cfg.total_steps, callback=SavePoints())
        if not history or history[-1]["samples"] != cfg.total_steps:
            save_point(cfg.total_steps)
    finally:
        env.close()
        torch.set_num_threads(threads)
    wall = time.perf_counter() - t0
    return {
        "name": "sb3_dqn",
        "history": history,
        "samples": cfg.total_steps,
        "wall_s": wall,
        "samples_per_s": cfg.total_steps / max(wall - outside[0], 1e-9),
        "exploration_fraction": fraction,
    }


def area_under_curve(history: list[dict[str, Any]], key: str = "eval_mean_return") -> float:
    """Mean of ``key`` over the save points: how well a run learned per sample, overall."""
    return float(np.mean([h[key] for h in history])) if history else math.nan
