"""Q-networks of thesis chapter 3: the CNN of Table 3.3 and the MLP of Table 3.4.

Each network maps a batch of raw observations, as the env returns them, to one Q-value per
action of Table 3.1. The scaling of the inputs is part of the network (and of its
``state_dict``), so a saved model needs nothing else to act:

- :class:`ImageQNetwork` takes uint8 frame stacks ``[B, 4, 84, 84]`` and divides by 255;
- :class:`FeatureQNetwork` maps each of the six features linearly from its
  observation-space bounds ``[low, high]`` to ``[-1, 1]``. The raw features differ in scale
  by ~100x (positions within ~1 m, speeds up to 15 m/s, flippers 0/1); without the scaling
  Adam's first steps would be dominated by the speeds.

:func:`layer_table` lists a network's layers as the thesis' tables do.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

N_ACTIONS = 4  # Table 3.1
FRAMES, SIZE = 4, 84  # section 3.4: four stacked 84 x 84 grayscale frames
N_FEATURES = 6  # section 3.5: x, y, xdot, ydot, left up, right up


class ImageQNetwork(nn.Module):
    """Table 3.3 (the Nature DQN): three convolutions and two linear layers, ReLU between."""

    def __init__(self, n_actions: int = N_ACTIONS, frames: int = FRAMES):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Conv2d(frames, 32, kernel_size=8, stride=4),  # -> [32, 20, 20]
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2),  # -> [64, 9, 9]
            nn.ReLU(),
            nn.Conv2d(64, 64, kernel_size=3, stride=1),  # -> [64, 7, 7]
            nn.ReLU(),
            nn.Flatten(),  # 64 * 7 * 7 = 3136
            nn.Linear(64 * 7 * 7, 512),
            nn.ReLU(),
            nn.Linear(512, n_actions),
        )

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        """uint8 pixels (0..255) to float in [0, 1]."""
        return obs.float() / 255.0

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.layers(self.preprocess(obs))


class FeatureQNetwork(nn.Module):
    """Table 3.4: 6 -> 512 -> ReLU -> 512 -> ReLU -> 4, inputs scaled to [-1, 1].

    ``low`` and ``high`` are the observation space's bounds (``env.observation_space.low``
    and ``.high``); they are buffers, saved with the weights.
    """

    def __init__(self, low, high, n_actions: int = N_ACTIONS, hidden: int = 512):
        super().__init__()
        low = torch.as_tensor(np.asarray(low, np.float32))
        high = torch.as_tensor(np.asarray(high, np.float32))
        if low.shape != high.shape or low.ndim != 1:
            raise ValueError(f"low {tuple(low.shape)} and high {tuple(high.shape)}: need 1-D, same")
        if not bool(torch.all(torch.isfinite(low) & torch.isfinite(high) & (high > low))):
            raise ValueError("observation bounds must be finite with high > low")
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.layers = nn.Sequential(
            nn.Linear(low.numel(), hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, n_actions),
        )

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        """Features from ``[low, high]`` to ``[-1, 1]``."""
        return 2.0 * (obs.float() - self.low) / (self.high - self.low) - 1.0

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.layers(self.preprocess(obs))


def make_q_network(kind: str, observation_space, n_actions: int = N_ACTIONS, hidden: int = 512):
    """The Q-network ``kind`` (``cnn`` or ``mlp``) for a single env's observation space."""
    if kind == "cnn":
        if tuple(observation_space.shape) != (FRAMES, SIZE, SIZE):
            raise ValueError(f"cnn takes [4, 84, 84] frames, not {observation_space.shape}")
        return ImageQNetwork(n_actions)
    if kind == "mlp":
        return FeatureQNetwork(observation_space.low, observation_space.high, n_actions, hidden)
    raise ValueError(f"network kind={kind!r} is not one of ['cnn', 'mlp']")


_LAYER_NAMES = {
    nn.Conv2d: "2D Convolution",
    nn.ReLU: "ReLU activation",
    nn.Linear: "Linear",
}


def layer_table(net: nn.Module, input_shape: tuple[int, ...]) -> list[tuple]:
    """The rows ``(layer, type, output shape, params)`` of Tables 3.3 / 3.4 for ``net``.

    ``input_shape`` is one observation's shape (no batch axis). Row 1 is the input; the
    flattening before the first linear layer and the input scaling have no parameters and no
    row in the thesis, so none here. Output shapes have no batch axis.
    """
    rows = [(1, "Input", tuple(input_shape), 0)]
    dtype = torch.uint8 if isinstance(net, ImageQNetwork) else torch.float32
    with torch.no_grad():
        x = net.preprocess(torch.zeros((1, *input_shape), dtype=dtype))
        for layer in net.layers:
            x = layer(x)
            if isinstance(layer, nn.Flatten):
                continue
            name = _LAYER_NAMES.get(type(layer), type(layer).__name__)
            params = sum(p.numel() for p in layer.parameters())
            rows.append((len(rows) + 1, name, tuple(x.shape[1:]), params))
    return rows


def format_layer_table(rows: list[tuple]) -> str:
    """``rows`` of :func:`layer_table` as aligned text, parameter counts with commas."""
    lines = [f"{'Layer':<6} {'Layer type':<16} {'Output shape':<14} {'Parameter count':>15}"]
    for i, kind, shape, params in rows:
        lines.append(f"{i:<6} {kind:<16} {str(list(shape)):<14} {params:>15,}")
    return "\n".join(lines)
