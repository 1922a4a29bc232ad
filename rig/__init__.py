"""Rig runner: drives a pinball machine (simulated, emulated or real) via camera and actuators."""
