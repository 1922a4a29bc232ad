"""Deep Q-learning on the pinball env (thesis sections 3.2-3.5), in the manner of CleanRL.

:func:`train` reads top to bottom: make the vector env and the networks, then loop: choose
epsilon-greedy actions (eq. 3.5, epsilon by game count as eq. 3.6), step the envs, store the
real transitions in the replay memory, take gradient steps on the TD error (eq. 3.4) against
a target network that is hard-updated every ``target_update_interval`` samples, and every
``save_every`` samples make a save point: evaluate the greedy policy on ``eval_games``
games (:mod:`pipeline.rl.evaluate`) and, with ``checkpoint_dir``, save a verified checkpoint
(:mod:`pipeline.rl.checkpoint`).

Vector envs and autoreset. Gymnasium 1.x vector envs reset a finished sub-env on the *next*
``step`` call ("next-step" autoreset): the step that ends a game returns its true last
observation, reward and ``terminated``/``truncated``; the following step ignores that env's
action and returns the first observation of the new game with reward 0. That step is no
transition of the MDP; it is neither stored nor counted as a sample.

Samples count real transitions summed over the envs. Every schedule (learning start,
gradient steps, target updates, save points, total) is in samples, so ``num_envs`` changes
the wall time of a run, not what it does per sample. Run to run, on the CPU and with the same
config, everything is deterministic given ``seed``.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

import pipeline.sim  # noqa: F401  (registers pinball/Pinball-v0)
from pipeline.rl.buffer import ReplayBuffer
from pipeline.rl.checkpoint import SavePoints
from pipeline.rl.config import DQNConfig
from pipeline.rl.evaluate import count_flips, evaluate
from pipeline.rl.networks import FeatureQNetwork, ImageQNetwork, make_q_network
from pipeline.sim.parallel import start_method

ENV_ID = "pinball/Pinball-v0"
# Evaluation games are seeded from seed + EVAL_SEED_OFFSET on, far from the training envs'
# seed .. seed + num_envs - 1, so the agent is never evaluated on its own training games.
EVAL_SEED_OFFSET = 1_000_000


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    q_network: nn.Module
    """The online Q-network after the last sample (the last save point's model)."""
    history: list[dict[str, Any]]
    """One record per save point: samples, wall_s, epsilon, episodes, eval_* and learner
    statistics (td_loss, q_mean: means over the gradient steps since the previous point)."""
    episodes: list[dict[str, Any]]
    """One record per finished training game: samples (at its end), return, length,
    target_hits, flips, score, terminated, epsilon."""
    wall_s: float
    """Wall time of the whole run, evaluations and checkpoints included."""
    samples_per_s: float
    """Throughput of acting, env stepping and learning: samples over the wall time spent
    outside the save points' evaluations and checkpoints."""
    samples: int
    """Samples trained on (>= ``total_steps``; a vector step may overshoot by < num_envs)."""
    config: DQNConfig


def make_envs(cfg: DQNConfig) -> gym.vector.VectorEnv:
    """``cfg.num_envs`` pinball envs in one vector env (next-step autoreset).

    ``async`` workers start by forkserver, which re-imports the main module: a script that
    trains with them needs the ``if __name__ == "__main__":`` guard.
    """
    vector_kwargs = {}
    if cfg.vectorization == "async":
        # Not a plain fork: the workers would inherit locks held by this process' threads.
        vector_kwargs["context"] = start_method()
    return gym.make_vec(
        ENV_ID,
        num_envs=cfg.num_envs,
        vectorization_mode=cfg.vectorization,
        vector_kwargs=vector_kwargs,
        **cfg.env_kwargs,
    )


@torch.no_grad()
def td_target(target_network, rewards, next_obs, terminated, gamma: float) -> torch.Tensor:
    """Eq. 3.4's target ``r + gamma * max_a Q(s', a; theta^-)``, without the bootstrap
    term where the game terminated (a truncated game keeps it; see pipeline.rl.buffer)."""
    next_q = target_network(next_obs).max(dim=1).values
    return rewards + gamma * next_q * (1.0 - terminated)


def train(
    cfg: DQNConfig,
    progress: bool = True,
    on_save_point: Callable[[dict[str, Any], nn.Module], None] | None = None,
) -> TrainResult:
    """Train a DQN agent as ``cfg`` says; see the module docstring.

    ``progress`` shows a tqdm bar of samples. ``on_save_point(record, q_network)`` is called
    after each save point with its history record and the online network (e.g. to plot).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.torch_threads)  # process-wide: restored below
    envs = make_envs(cfg)
    try:
        return _train(cfg, envs, progress, on_save_point)
    finally:
        envs.close()
        torch.set_num_threads(threads)


def _train(cfg, envs, progress, on_save_point) -> TrainResult:
    # --- seeding: torch (network initialisation), exploration, replay sampling, envs ------
    torch.manual_seed(cfg.seed)
    explore_seed, replay_seed = np.random.SeedSequence(cfg.seed).spawn(2)
    rng = np.random.default_rng(explore_seed)
    device = cfg.resolved_device()
    n_envs = cfg.num_envs
    n_actions = int(envs.single_action_space.n)
    obs_space = envs.single_observation_space

    # --- networks, optimiser, replay memory -----------------------------------------------
    network = cfg.resolved_network()
    q_network = make_q_network(network, obs_space, n_actions, cfg.hidden).to(device)
    target_network = copy.deepcopy(q_network)
    target_network.requires_grad_(False)
    # fused: one kernel for all parameters; the per-tensor loop is ~2x slower on a CPU.
    optimizer = torch.optim.Adam(q_network.parameters(), lr=cfg.learning_rate, fused=True)
    rb = ReplayBuffer(
        obs_space.shape,
        obs_space.dtype,
        cfg.buffer_size,
        seed=int(replay_seed.generate_state(1)[0]),
        frame_stack=cfg.obs == "pixels",  # stacks overlap: store the newest frame only
    )
    save_points = SavePoints(cfg.checkpoint_dir) if cfg.checkpoint_dir else None

    # --- bookkeeping ----------------------------------------------------------------------
    samples = games = 0
    next_train = max(cfg.learning_starts, cfg.batch_size)
    next_target_update = cfg.target_update_interval
    next_save = cfg.save_every
    history: list[dict[str, Any]] = []
    episodes: list[dict[str, Any]] = []
    ep_return = np.zeros(n_envs)
    ep_length, ep_hits, ep_flips = (np.zeros(n_envs, np.int64) for _ in range(3))
    loss_sum = torch.zeros((), device=device)
    q_sum = torch.zeros((), device=device)
    n_updates = 0  # gradient steps since the last save point
    total_updates = 0
    summarised = 0  # training episodes already summarised by a save point
    outside_s = 0.0  # wall time in save points (evaluation, checkpoint): not throughput
    bar = tqdm(total=cfg.total_steps, disable=not progress, unit="sample", desc="dqn")
    t0 = time.perf_counter()

    def save_point() -> None:
        nonlocal outside_s, loss_sum, q_sum, n_updates, summarised
        t = time.perf_counter()
        record: dict[str, Any] = {
            "samples": samples,
            "wall_s": t - t0,
            "epsilon": cfg.epsilon(games),
            "episodes": games,
            "gradient_steps": total_updates,
            "td_loss": float(loss_sum / n_updates) if n_updates else None,
            "q_mean": float(q_sum / n_updates) if n_updates else None,
            "train_mean_return": _mean([e["return"] for e in episodes[summarised:]]),
        }
        if cfg.eval_games:
            ev = evaluate(
                q_network, cfg.env_kwargs, cfg.eval_games, cfg.seed + EVAL_SEED_OFFSET, device
            )
            record.update(
                eval_mean_return=ev["mean_return"],
                eval_std_return=ev["std_return"],
                eval_mean_score=ev["mean_score"],
                eval_hit_rate=ev["hit_rate"],
                eval_mean_flips=ev["mean_flips"],
                eval_mean_flipper_hits=ev["mean_flipper_hits"],
                eval_mean_length=ev["mean_length"],
            )
            if cfg.eval_epsilon:
                eval_seed = cfg.seed + EVAL_SEED_OFFSET  # the greedy evaluation's very games
                ev = evaluate(q_network, cfg.env_kwargs, cfg.eval_games, eval_seed, device,
                              epsilon=cfg.eval_epsilon)  # fmt: skip
                record.update(
                    eval_eps_mean_return=ev["mean_return"],
                    eval_eps_hit_rate=ev["hit_rate"],
                    eval_eps_mean_flips=ev["mean_flips"],
                )
        if save_points is not None:
            bundle = {
                "network": network,
                "q_network": q_network.state_dict(),
                "target_network": target_network.state_dict(),
                "optimizer": optimizer.state_dict(),
                "config": cfg.to_dict(),
                "samples": samples,
                "games": games,
            }
            evals = {k: v for k, v in record.items() if k.startswith("eval_")}
            save_points.save(samples, bundle, extra=evals)
        history.append(record)
        loss_sum, q_sum, n_updates = loss_sum * 0, q_sum * 0, 0
        summarised = len(episodes)
        shown = {"eps": f"{record['epsilon']:.3f}", "games": games}
        if "eval_mean_return" in record:
            shown["eval_return"] = f"{record['eval_mean_return']:.2f}"
        bar.set_postfix(shown)
        if on_save_point is not None:
            on_save_point(record, q_network)
        outside_s += time.perf_counter() - t

    # --- the loop -------------------------------------------------------------------------
    obs, _ = envs.reset(seed=cfg.seed)  # sub-env i is seeded with seed + i
    autoreset = np.zeros(n_envs, bool)  # envs whose next step() only resets them
    while samples < cfg.total_steps:
        # Eq. 3.5 with eq. 3.6's epsilon. The draws do not depend on the network, so the
        # exploration stream is the same whether or not the greedy actions are computed.
        eps = cfg.epsilon(games)
        explore = rng.random(n_envs) < eps
        actions = rng.integers(0, n_actions, n_envs)
        if not explore.all():
            with torch.no_grad():
                q = q_network(torch.as_tensor(obs, device=device))
            actions = np.where(explore, actions, q.argmax(dim=1).cpu().numpy())

        next_obs, rewards, terminated, truncated, infos = envs.step(actions)

        # Store the real transitions. A truncated game bootstraps from next_obs (the time
        # limit is not in the state); only termination is stored (see pipeline.rl.buffer).
        real = ~autoreset
        if real.any():
            rb.add(obs[real], actions[real], rewards[real], next_obs[real], terminated[real])
        n_real = int(real.sum())
        samples += n_real
        bar.update(n_real)

        # Training games' statistics; a finished game advances eq. 3.6's game count.
        ep_return[real] += rewards[real]
        ep_length[real] += 1
        ep_hits[real] += np.asarray(infos["target_hits"])[real]
        for i in np.flatnonzero(real):
            ep_flips[i] += count_flips(infos["events"][i])
        for i in np.flatnonzero(real & (terminated | truncated)):
            games += 1
            episodes.append(
                {
                    "samples": samples,
                    "return": float(ep_return[i]),
                    "length": int(ep_length[i]),
                    "target_hits": int(ep_hits[i]),
                    "flips": int(ep_flips[i]),
                    "score": int(infos["score"][i]),
                    "terminated": bool(terminated[i]),
                    "epsilon": eps,
                }
            )
            ep_return[i], ep_length[i], ep_hits[i], ep_flips[i] = 0.0, 0, 0, 0
        autoreset = terminated | truncated
        obs = next_obs

        # Learn: gradient_steps steps every train_frequency samples once learning started.
        while samples >= next_train:
            next_train += cfg.train_frequency
            for _ in range(cfg.gradient_steps):
                b = rb.sample(cfg.batch_size)
                b_obs = torch.as_tensor(b.obs, device=device)
                b_next = torch.as_tensor(b.next_obs, device=device)
                b_actions = torch.as_tensor(b.actions, device=device)
                b_rewards = torch.as_tensor(b.rewards, device=device)
                b_term = torch.as_tensor(b.terminated, device=device)
                target = td_target(target_network, b_rewards, b_next, b_term, cfg.gamma)
                q_taken = q_network(b_obs).gather(1, b_actions[:, None]).squeeze(1)
                if cfg.loss == "huber":
                    loss = F.smooth_l1_loss(q_taken, target)
                else:
                    loss = F.mse_loss(q_taken, target)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm is not None:
                    nn.utils.clip_grad_norm_(q_network.parameters(), cfg.max_grad_norm)
                optimizer.step()
                loss_sum += loss.detach()
                q_sum += q_taken.detach().mean()
                n_updates += 1
                total_updates += 1

        # Hard target update: theta^- <- theta (eq. 3.4's previous weights).
        if samples >= next_target_update:
            target_network.load_state_dict(q_network.state_dict())
            next_target_update = (samples // cfg.target_update_interval + 1) * (
                cfg.target_update_interval
            )

        if samples >= next_save:
            save_point()
            next_save = (samples // cfg.save_every + 1) * cfg.save_every

    if not history or history[-1]["samples"] != samples:
        save_point()  # the returned network is always evaluated (and saved)
    bar.close()
    wall_s = time.perf_counter() - t0
    return TrainResult(
        q_network=q_network,
        history=history,
        episodes=episodes,
        wall_s=wall_s,
        samples_per_s=samples / max(wall_s - outside_s, 1e-9),
        samples=samples,
        config=cfg,
    )


def benchmark(
    obs: str = "features", num_envs: int = 1, samples: int = 5_000, **overrides: Any
) -> dict[str, Any]:
    """Throughput of :func:`train` (acting, env steps and learning; no evaluation).

    A run of ``samples`` samples on the ``target`` task with the default configuration
    (``overrides`` change it, e.g. ``vectorization="async"``, ``torch_threads=2``), learning
    from sample 500 on so that most of the run is in the steady state. Returns the
    configuration's main values with ``samples_per_s`` and ``wall_s``. Speed is measured
    here, never asserted in a test: the machines are shared.
    """
    kw = dict(
        env_kwargs={"obs": obs, "task": "target"},
        num_envs=num_envs,
        total_steps=samples,
        learning_starts=500,
        save_every=samples,
        eval_games=0,
    )
    cfg = DQNConfig(**{**kw, **overrides})
    r = train(cfg, progress=False)
    return {
        "obs": obs,
        "network": cfg.resolved_network(),
        "num_envs": cfg.num_envs,
        "vectorization": cfg.vectorization,
        "device": str(cfg.resolved_device()),
        "torch_threads": cfg.torch_threads,
        "train_frequency": cfg.train_frequency,
        "samples": r.samples,
        "samples_per_s": r.samples_per_s,
        "wall_s": r.wall_s,
    }


def load_q_network(bundle: dict[str, Any], device: str | torch.device = "cpu") -> nn.Module:
    """The online Q-network of a save point's ``bundle`` (see :mod:`pipeline.rl.checkpoint`),
    in eval mode on ``device``."""
    state = bundle["q_network"]
    if bundle["network"] == "cnn":
        net: nn.Module = ImageQNetwork(n_actions=state["layers.9.bias"].numel())
    else:
        net = FeatureQNetwork(
            state["low"],
            state["high"],
            n_actions=state["layers.4.bias"].numel(),
            hidden=bundle["config"]["hidden"],
        )
    net.load_state_dict(state)
    return net.to(device).eval()


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None
