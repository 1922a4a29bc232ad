"""Uniform experience replay (section 3.2, after Mnih et al.) in preallocated numpy rings.

A transition is ``(obs, action, reward, next_obs, terminated)``. Only *termination* (the
ball drained, the cradle reached, the target hit where that ends the game) stops the TD
target from bootstrapping. A *truncated* game (the 300 frames of section 3.3 ran out) still
bootstraps from ``next_obs``: the time limit is not part of the observation, so for the
agent the state after it is no terminal state (Pardo et al., 2018, "Time limits in RL").
Truncation is therefore not stored at all.

Memory. Feature observations are float32: 50k transitions of the features preset take
50k x 2 x 6 x 4 B = 2.4 MB. Pixel observations are uint8 stacks of four 84 x 84 frames;
storing ``obs`` and ``next_obs`` whole would take 100k x 2 x 4 x 84 x 84 B = 5.6 GB for the
image preset. Consecutive stacks share three frames (``next_obs[:-1] == obs[1:]``), so with
``frame_stack=True`` only ``obs`` and the newest frame of ``next_obs`` are kept:
100k x 5 x 84 x 84 B = 3.5 GB. :class:`ReplayBuffer` warns when its arrays would not fit in
the memory available now (numpy's zeros are committed only as the ring fills, so the
shortage would otherwise show up hours into a run).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    """A sampled minibatch: arrays with the batch on axis 0."""

    obs: np.ndarray
    actions: np.ndarray  # int64
    rewards: np.ndarray  # float32
    next_obs: np.ndarray
    terminated: np.ndarray  # float32, 1.0 where the game ended in a terminal state


class ReplayBuffer:
    """A ring of the last ``capacity`` transitions, sampled uniformly with replacement.

    ``obs_shape`` and ``obs_dtype`` describe one observation (uint8 pixels are kept as
    uint8, features as float32). ``frame_stack=True`` stores each ``next_obs`` as its newest
    frame only (see the module docstring); :meth:`add` checks that the stacks overlap.
    ``seed`` seeds the sampling generator, so the same additions give the same batches.
    """

    def __init__(
        self,
        obs_shape: tuple[int, ...],
        obs_dtype,
        capacity: int,
        seed: int | None = None,
        frame_stack: bool = False,
    ):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        obs_shape = tuple(obs_shape)
        if frame_stack and len(obs_shape) < 2:
            raise ValueError(f"frame_stack needs observations [frames, ...], got {obs_shape}")
        self.capacity, self.obs_shape, self.frame_stack = int(capacity), obs_shape, frame_stack
        self.obs_dtype = np.dtype(obs_dtype)
        need = self.required_bytes(obs_shape, self.obs_dtype, capacity, frame_stack)
        avail = available_memory()
        if avail is not None and need > avail:
            warnings.warn(
                f"replay buffer of {capacity} transitions needs {need / 1e9:.2f} GB, "
                f"only {avail / 1e9:.2f} GB of memory is available",
                RuntimeWarning,
                stacklevel=2,
            )
        self.obs = np.zeros((capacity, *obs_shape), self.obs_dtype)
        next_shape = obs_shape[1:] if frame_stack else obs_shape
        self.next_obs = np.zeros((capacity, *next_shape), self.obs_dtype)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.pos = 0  # where the next transition goes
        self.size = 0
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def required_bytes(obs_shape, obs_dtype, capacity: int, frame_stack: bool = False) -> int:
        """Bytes of the arrays of a full buffer."""
        per_obs = int(np.prod(obs_shape)) * np.dtype(obs_dtype).itemsize
        per_next = per_obs // obs_shape[0] if frame_stack else per_obs
        return int(capacity) * (per_obs + per_next + 8 + 4 + 4)

    @property
    def nbytes(self) -> int:
        """Bytes of this buffer's arrays (allocated; committed as they fill)."""
        arrays = (self.obs, self.next_obs, self.actions, self.rewards, self.terminated)
        return sum(a.nbytes for a in arrays)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, actions, rewards, next_obs, terminated) -> None:
        """Append a batch of transitions (axis 0), e.g. one vector-env step's kept envs."""
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        actions, rewards, terminated = map(np.asarray, (actions, rewards, terminated))
        n = len(obs)
        if obs.shape[1:] != self.obs_shape or next_obs.shape != obs.shape:
            raise ValueError(
                f"obs {obs.shape} / next_obs {next_obs.shape}: need (n, {self.obs_shape})"
            )
        if self.frame_stack:
            if not np.array_equal(next_obs[:, :-1], obs[:, 1:]):
                raise ValueError("frame_stack: next_obs[:-1] must equal obs[1:] (shifted stack)")
            next_obs = next_obs[:, -1]
        if n > self.capacity:  # only the newest capacity transitions would survive
            obs, next_obs = obs[-self.capacity :], next_obs[-self.capacity :]
            actions, rewards = actions[-self.capacity :], rewards[-self.capacity :]
            terminated, n = terminated[-self.capacity :], self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.next_obs[idx] = next_obs
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.terminated[idx] = terminated
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """``batch_size`` transitions drawn uniformly (with replacement) from the buffer."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, batch_size)
        obs = self.obs[idx]
        if self.frame_stack:
            next_obs = np.concatenate([obs[:, 1:], self.next_obs[idx][:, None]], axis=1)
        else:
            next_obs = self.next_obs[idx]
        return Batch(obs, self.actions[idx], self.rewards[idx], next_obs, self.terminated[idx])


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now (Linux ``MemAvailable``), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None
