"""Actuator backends of the rig: what presses the machine's flipper and start buttons."""

from rig.actuators.base import OUTPUTS, Actuator, ActuatorError

__all__ = ["OUTPUTS", "Actuator", "ActuatorError"]
