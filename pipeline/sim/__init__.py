"""Pinball simulator: pymunk physics, game rules, renderers and Gymnasium environments.

Importing this package registers the Gymnasium environment ``pinball/Pinball-v0``.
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
