"""Pinball simulator: pymunk physics, game rules, renderers and Gymnasium environments.

Importing this package registers the Gymnasium environment ``pinball/Pinball-v0``.

In a process that has not imported :mod:`pipeline.sim` (a fresh interpreter, or the
``spawn``/``forkserver`` workers of a vector env), name the env by Gymnasium's
``"module:id"`` form, ``"pipeline.sim:pinball/Pinball-v0"``: ``gymnasium.make`` imports
``pipeline.sim`` first (which registers the id), then makes the env as usual::

    gymnasium.make("pipeline.sim:pinball/Pinball-v0", obs="pixels")
    # Stable-Baselines3: its SubprocVecEnv workers call gymnasium.make with that string
    make_vec_env("pipeline.sim:pinball/Pinball-v0", n_envs=2, vec_env_cls=SubprocVecEnv)

The bare ``"pinball/Pinball-v0"`` there fails with "Namespace pinball not found".
Gymnasium 1.x has no plugin loading (its 0.x ``load_plugin_envs`` read the
``gymnasium.envs`` entry-point group; 1.0 removed it), so no packaging entry point can
register the id in a fresh process: the ``module:`` prefix is the way. Gymnasium's own
vector envs (``gymnasium.make_vec``, as :mod:`pipeline.rl.dqn` uses) need neither: they
send their workers the env's spec, whose entry point names the class.
"""

import gymnasium

from pipeline.sim.events import Event
from pipeline.sim.game import SIDES, PinballGame

ENV_ID = "pinball/Pinball-v0"
# By entry point: gymnasium imports the env module only when an env is made. The guard
# keeps a re-import (importlib.reload) from warning about a second registration.
if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="pipeline.sim.env:PinballEnv")

__all__ = ["ENV_ID", "SIDES", "Event", "PinballGame"]
