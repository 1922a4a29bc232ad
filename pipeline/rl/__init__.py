"""Model-free reinforcement learning of thesis chapter 3: DQN on the simulator's envs.

- :mod:`pipeline.rl.config`: :class:`DQNConfig`, one documented field per knob, and presets;
- :mod:`pipeline.rl.networks`: the Q-networks of Tables 3.3 and 3.4;
- :mod:`pipeline.rl.buffer`: the uniform replay memory;
- :mod:`pipeline.rl.checkpoint`: save points that are verified before they count;
- :mod:`pipeline.rl.dqn`: :func:`train`, the DQN loop, readable top to bottom;
- :mod:`pipeline.rl.evaluate`: greedy evaluation games.
"""

from pipeline.rl.config import DQNConfig, epsilon
from pipeline.rl.dqn import TrainResult, train
from pipeline.rl.evaluate import evaluate, greedy_policy

__all__ = ["DQNConfig", "TrainResult", "epsilon", "evaluate", "greedy_policy", "train"]
