"""Fixtures shared by test modules."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def firmware():
    """The firmware built once (make -C firmware); a missing AVR toolchain fails the test
    with how to install it, never skips it."""
    from rig.actuators.base import ActuatorError
    from rig.actuators.simavr import build_firmware

    try:
        return build_firmware()
    except ActuatorError as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="session")
def profile():
    """The project's loop profile (params.yaml ``loop:``): what every consumer takes."""
    from pathlib import Path

    from pipeline.profile import load_profile

    return load_profile(Path(__file__).resolve().parents[1] / "params.yaml")
