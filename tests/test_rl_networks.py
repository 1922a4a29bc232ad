"""The Q-networks of Tables 3.3 and 3.4, layer by layer."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import pipeline.sim  # noqa: F401  (registers the environment)
from pipeline.rl.networks import (
    FeatureQNetwork,
    ImageQNetwork,
    format_layer_table,
    layer_table,
    make_q_network,
)

# Table 3.3, as printed in the thesis: (layer, type, output shape, parameter count).
TABLE_3_3 = [
    (1, "Input", (4, 84, 84), 0),
    (2, "2D Convolution", (32, 20, 20), 8_224),
    (3, "ReLU activation", (32, 20, 20), 0),
    (4, "2D Convolution", (64, 9, 9), 32_832),
    (5, "ReLU activation", (64, 9, 9), 0),
    (6, "2D Convolution", (64, 7, 7), 36_928),
    (7, "ReLU activation", (64, 7, 7), 0),
    (8, "Linear", (512,), 1_606_144),
    (9, "ReLU activation", (512,), 0),
    (10, "Linear", (4,), 2_052),
]
# Table 3.4 gives layers and shapes; the parameter counts follow from them:
# 6*512 + 512, 512*512 + 512, 512*4 + 4.
TABLE_3_4 = [
    (1, "Input", (6,), 0),
    (2, "Linear", (512,), 3_584),
    (3, "ReLU activation", (512,), 0),
    (4, "Linear", (512,), 262_656),
    (5, "ReLU activation", (512,), 0),
    (6, "Linear", (4,), 2_052),
]
LOW = np.array([-0.16, -0.2, -15.0, -15.0, 0.0, 0.0], np.float32)
HIGH = np.array([0.354, 0.943, 15.0, 15.0, 1.0, 1.0], np.float32)


def test_image_network_is_table_3_3():
    net = ImageQNetwork()
    assert layer_table(net, (4, 84, 84)) == TABLE_3_3
    assert sum(p.numel() for p in net.parameters()) == sum(r[3] for r in TABLE_3_3)
    text = format_layer_table(layer_table(net, (4, 84, 84)))
    assert "1,606,144" in text and "[64, 7, 7]" in text


def test_feature_network_is_table_3_4():
    net = FeatureQNetwork(LOW, HIGH)
    assert layer_table(net, (6,)) == TABLE_3_4
    assert sum(p.numel() for p in net.parameters()) == 268_292


def test_networks_fit_the_env_spaces():
    pixels = gym.make("pinball/Pinball-v0", obs="pixels").observation_space
    features = gym.make("pinball/Pinball-v0", obs="features").observation_space
    cnn, mlp = make_q_network("cnn", pixels), make_q_network("mlp", features)
    frames = torch.as_tensor(np.stack([pixels.sample(), pixels.sample()]))
    assert frames.dtype == torch.uint8
    assert cnn(frames).shape == (2, 4)
    assert mlp(torch.as_tensor(np.stack([features.low, features.high]))).shape == (2, 4)
    with pytest.raises(ValueError, match="cnn"):
        make_q_network("cnn", features)


def test_inputs_are_scaled_inside_the_networks():
    # Pixels: 0..255 -> 0..1; features: each from its [low, high] to [-1, 1].
    cnn = ImageQNetwork()
    full = torch.full((1, 4, 84, 84), 255, dtype=torch.uint8)
    assert torch.allclose(cnn.preprocess(full), torch.ones(1, 4, 84, 84))
    mlp = FeatureQNetwork(LOW, HIGH)
    x = torch.as_tensor(np.stack([LOW, HIGH, (LOW + HIGH) / 2]))
    z = mlp.preprocess(x)
    assert torch.allclose(z[0], -torch.ones(6)) and torch.allclose(z[1], torch.ones(6))
    assert torch.allclose(z[2], torch.zeros(6), atol=1e-6)
    assert {"low", "high"} <= set(mlp.state_dict())  # the scaling travels with the weights
    with pytest.raises(ValueError, match="high > low"):
        FeatureQNetwork(HIGH, LOW)
