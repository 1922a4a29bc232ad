"""Configuration of a DQN run: one dataclass, one documented field per knob (as CleanRL).

The defaults are a small run on the feature env, 20k samples (~30 s on one CPU core); its
hyper-parameters follow CleanRL's ``dqn.py`` (Adam at 2.5e-4, hard target updates, epsilon
from 1 to 0.05) with the thesis' batch of 32 and gamma of 0.99. In that budget the agent
learns what a swing costs (Table 3.2) and stops wasting swings: its greedy return goes from
a random policy's ~-110 to ~0 in under 10k samples. Aiming at the target takes far more:
in one 150k-sample run (eps_decay 100) greedy hits became regular (0.2-0.3 a game)
only after ~1e5 samples.

:meth:`DQNConfig.thesis_image` and :meth:`DQNConfig.thesis_features` are the runs of
sections 3.4 and 3.5. All counts of "samples" are environment transitions summed over the
parallel envs, the unit of the thesis' x-axes (Figures 3.3, 3.4), so that a run's schedule
does not change with ``num_envs``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import torch

NETWORKS = ("auto", "cnn", "mlp")
VECTORIZATIONS = ("sync", "async")
LOSSES = ("huber", "mse")
OBS_KINDS = ("features", "pixels")


THESIS_LEARNING_RATE = 2.5e-4
"""Adam's step size in the thesis presets: CleanRL's, not the thesis' 1e-6 (whose optimiser,
Unity ML-Agents', is not ours). Measured on this project's CPU at the feature preset's 5e5
samples: with 1e-6 the greedy agents of the original and the horizontal-line incentives
never flip at any of the 20 save points and the field-incentive one hits 0.02-0.36 times a
game from 2e5 samples on; with 2.5e-4 the original-incentive agent hits 0.26-0.58 times a
game at 11 of the 20 save points, from the second on (and none at the other 9: unstable).
Pass ``learning_rate=1e-6`` for the thesis' literal value."""


def epsilon(games: int, start: float, final: float, decay: float) -> float:
    """Eq. 3.6: ``final + (start - final) * exp(-games / decay)``.

    ``games`` is the number of finished training games (episodes), the thesis' "game count";
    ``decay`` is in games.
    """
    return final + (start - final) * math.exp(-games / decay)


@dataclass
class DQNConfig:
    """Every knob of :func:`pipeline.rl.dqn.train`; validated on construction."""

    env_kwargs: dict[str, Any] = field(
        default_factory=lambda: {"obs": "features", "task": "target"}
    )
    """Keyword arguments of ``pinball/Pinball-v0`` (:class:`pipeline.sim.env.PinballEnv`):
    ``obs``, ``task``, ``incentive``, ``incentive_c``, ``target``, ``decision_hz``, ..."""
    network: str = "auto"
    """Q-network: ``cnn`` (Table 3.3), ``mlp`` (Table 3.4) or ``auto`` (cnn for pixels)."""
    hidden: int = 512
    """Width of the MLP's two hidden layers. Table 3.4 has 512; smaller is for quick tests."""
    total_steps: int = 20_000
    """Environment samples to train on, summed over the envs (the thesis' "game samples")."""
    num_envs: int = 1
    """Environments stepped side by side by one ``gymnasium.make_vec`` vector env."""
    vectorization: str = "sync"
    """``sync`` (all envs in this process) or ``async`` (one worker process per env)."""
    learning_rate: float = 2.5e-4
    """Adam's step size (CleanRL: 2.5e-4; thesis: 1e-6)."""
    buffer_size: int = 10_000
    """Replay memory capacity in transitions (thesis: 100k image, 50k features)."""
    batch_size: int = 32
    """Transitions per gradient step (thesis: 32)."""
    gamma: float = 0.99
    """Discount factor of the TD target (thesis: 0.99)."""
    learning_starts: int = 1_000
    """Samples collected before the first gradient step (then every ``train_frequency``)."""
    train_frequency: int = 4
    """Samples between gradient-step rounds; with ``gradient_steps`` it sets the replay ratio."""
    gradient_steps: int = 1
    """Gradient steps per round."""
    target_update_interval: int = 500
    """Samples between hard copies of the online network into the target network."""
    eps_start: float = 1.0
    """Eq. 3.6's epsilon_start: exploration rate before the first finished game."""
    eps_final: float = 0.05
    """Eq. 3.6's epsilon_final: the floor epsilon decays to."""
    eps_decay: float = 10.0
    """Eq. 3.6's epsilon_decay, in finished games (the thesis tuned it; it gives no value)."""
    save_every: int = 2_000
    """Samples between save points (model saved if ``checkpoint_dir``, greedy evaluation)."""
    eval_games: int = 10
    """Greedy evaluation games at each save point (thesis: 50). 0 skips evaluation."""
    eval_epsilon: float = 0.0
    """When > 0, each save point plays its evaluation games again with this epsilon (the
    Nature DQN's 0.05), recorded as ``eval_eps_*`` beside the greedy ``eval_*``."""
    seed: int = 0
    """Seeds torch, the exploration and replay generators and the envs."""
    device: str = "auto"
    """Torch device for the networks; ``auto`` is cuda when available, else cpu."""
    torch_threads: int = 1
    """Intra-op threads of torch on the CPU; the envs and the learner share the cores."""
    loss: str = "huber"
    """TD loss: ``huber`` (smooth L1, the Nature DQN's clipped error) or ``mse``."""
    max_grad_norm: float | None = 10.0
    """Clip the gradient's global L2 norm to this; ``None`` does not clip."""
    checkpoint_dir: str | None = None
    """Directory for the save points' checkpoints (:mod:`pipeline.rl.checkpoint`); None: none."""

    def __post_init__(self) -> None:
        self.env_kwargs = dict(self.env_kwargs)
        _choose("network", self.network, NETWORKS)
        _choose("vectorization", self.vectorization, VECTORIZATIONS)
        _choose("loss", self.loss, LOSSES)
        _choose("env_kwargs['obs']", self.obs, OBS_KINDS)
        for name in ("hidden", "total_steps", "num_envs", "buffer_size", "batch_size"):
            _positive_int(name, getattr(self, name))
        for name in ("train_frequency", "gradient_steps", "target_update_interval"):
            _positive_int(name, getattr(self, name))
        _positive_int("save_every", self.save_every)
        for name in ("learning_starts", "eval_games", "seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be an int >= 0, got {v!r}")
        _positive_int("torch_threads", self.torch_threads)
        if self.batch_size > self.buffer_size:
            raise ValueError(
                f"batch_size={self.batch_size} must be <= buffer_size={self.buffer_size}"
            )
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        for name in ("eps_start", "eps_final", "eval_epsilon"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.eps_final > self.eps_start:
            raise ValueError(f"eps_final={self.eps_final} must be <= eps_start={self.eps_start}")
        if not self.eps_decay > 0:
            raise ValueError(f"eps_decay must be > 0 games, got {self.eps_decay!r}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {self.max_grad_norm!r}")
        if self.device != "auto":
            try:
                torch.device(self.device)
            except (RuntimeError, TypeError) as e:
                raise ValueError(
                    f"device={self.device!r} is not 'auto' or a torch device ('cpu', 'cuda:0')"
                ) from e
        if self.network == "mlp" and self.obs == "pixels":
            raise ValueError("network='mlp' takes features; env_kwargs['obs'] is 'pixels'")
        if self.network == "cnn" and self.obs == "features":
            raise ValueError("network='cnn' takes pixels; env_kwargs['obs'] is 'features'")

    # --- derived values --------------------------------------------------------------------
    @property
    def obs(self) -> str:
        """The env's observation kind (its default, ``features``, when not given)."""
        return self.env_kwargs.get("obs", "features")

    def resolved_network(self) -> str:
        """``cnn`` or ``mlp``: what ``network`` means for this observation kind."""
        if self.network != "auto":
            return self.network
        return "cnn" if self.obs == "pixels" else "mlp"

    def resolved_device(self) -> torch.device:
        """The torch device ``device`` names (``auto``: cuda if available, else cpu)."""
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)

    def epsilon(self, games: int) -> float:
        """Eq. 3.6 with this run's ``eps_start``, ``eps_final`` and ``eps_decay``."""
        return epsilon(games, self.eps_start, self.eps_final, self.eps_decay)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (JSON- and checkpoint-safe); ``DQNConfig(**d)`` rebuilds it."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> DQNConfig:
        """A copy with ``changes``, validated again."""
        return dataclasses.replace(self, **changes)

    # --- presets -------------------------------------------------------------------------
    @classmethod
    def thesis_image(cls, **overrides: Any) -> DQNConfig:
        """Section 3.4, image-based DQN: 2e6 samples, replay 100k, batch 32, gamma 0.99, the
        CNN of Table 3.3 on stacks of four 84 x 84 frames, evaluated on 50 games.

        The learning rate is :data:`THESIS_LEARNING_RATE` (2.5e-4, not the thesis' 1e-6),
        the feature run's, so that the two compare state spaces only (untried here at this
        budget: it needs a GPU).
        Not given by the thesis, so chosen here: Nature DQN's 4 samples per gradient step
        and 10k-sample target updates; 50k-sample save points (40 points as in Figure 3.3);
        eps_decay 700 games, which brings epsilon within 0.05 of its floor after ~2000
        games, about a quarter of the run at ~250 samples a game. The replay memory holds
        ~3.5 GB of frames (see :mod:`pipeline.rl.buffer`).
        """
        base = dict(
            env_kwargs={"obs": "pixels", "task": "target"},
            network="cnn",
            total_steps=2_000_000,
            learning_rate=THESIS_LEARNING_RATE,
            buffer_size=100_000,
            batch_size=32,
            gamma=0.99,
            learning_starts=10_000,
            train_frequency=4,
            target_update_interval=10_000,
            eps_decay=700.0,
            save_every=50_000,
            eval_games=50,
            torch_threads=2,
        )
        return cls(**{**base, **overrides})

    @classmethod
    def thesis_features(cls, **overrides: Any) -> DQNConfig:
        """Section 3.5, motion-feature DQN: 5e5 samples, replay 50k, batch 32, gamma 0.99,
        the MLP of Table 3.4, evaluated on 50 games; the learning rate as
        :data:`THESIS_LEARNING_RATE` says.

        Chosen here (the thesis gives none): 4 samples per gradient step, 2k-sample target
        updates, 25k-sample save points (20 points), eps_decay 175 games (epsilon near its
        floor after ~500 games, a quarter of the run).
        """
        base = dict(
            env_kwargs={"obs": "features", "task": "target"},
            network="mlp",
            total_steps=500_000,
            learning_rate=THESIS_LEARNING_RATE,
            buffer_size=50_000,
            batch_size=32,
            gamma=0.99,
            learning_starts=5_000,
            train_frequency=4,
            target_update_interval=2_000,
            eps_decay=175.0,
            save_every=25_000,
            eval_games=50,
        )
        return cls(**{**base, **overrides})


def _choose(name: str, value: Any, allowed: tuple) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {list(allowed)}")


def _positive_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")
