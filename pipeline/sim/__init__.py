"""Pinball simulator: pymunk physics, game rules, renderers and Gymnasium environments.

Importing this package registers the Gymnasium environment ``pinball/Pinball-v0``.
"""

from pipeline.sim.events import Event
from pipeline.sim.game import SIDES, PinballGame

__all__ = ["SIDES", "Event", "PinballGame"]
