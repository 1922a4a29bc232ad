"""One entry point that opens an actuator from its spec, for the CLI and the pipeline stages.

``sim``: the simulated synchroniser (:class:`~rig.actuators.sim.SimActuator`) on the
simulated ``world``. ``simavr``: the real firmware in simavr pressing that world
(:class:`~rig.actuators.emulated.EmulatedActuator`). ``serial:PORT``: the firmware on a real
board (:class:`~rig.actuators.serial.SerialActuator`), which presses a real machine and so
takes no world. Backends are imported only when named.
"""

from __future__ import annotations

import functools

from rig.actuators.base import Actuator, ActuatorError

SPECS = ("sim", "simavr", "serial:PORT")


@functools.cache
def _firmware_built() -> None:
    # Once per process: `make` is quick when nothing changed, but parallel collection
    # workers must not race on the build directory for every shot.
    from rig.actuators.simavr import build_firmware

    build_firmware()


def make_actuator(
    spec: str, world=None, *, seed: int | None = None, jitter_s: float = 0.0
) -> Actuator:
    """The actuator ``spec`` names (one of :data:`SPECS`); ``world`` is the simulated
    :class:`~pipeline.sim.game.PinballGame` it presses (``sim`` and ``simavr``), None for a
    real machine. ``seed`` and ``jitter_s`` are the simulated actuator's timing jitter; the
    emulated one has the firmware's own timing and takes neither.

    ValueError for a spec that is none of :data:`SPECS`; ActuatorError when the backend
    cannot open (a missing firmware build, a port that does not open)."""
    kind, colon, arg = str(spec).partition(":")
    if kind in ("sim", "simavr") and not colon:
        if world is None:
            raise ActuatorError(
                f"actuator {spec!r} presses the simulated table: it needs the simulator's game "
                "(--camera sim); a real machine takes serial:PORT"
            )
        if kind == "sim":
            from rig.actuators.sim import SimActuator

            return SimActuator(world, jitter_s=jitter_s, seed=seed)
        from rig.actuators.emulated import EmulatedActuator

        _firmware_built()
        return EmulatedActuator(world, build=False)
    if kind == "serial" and arg:
        if world is not None:
            raise ActuatorError(
                f"actuator {spec!r} presses a real machine and cannot drive the simulated "
                "table: use sim, or simavr for the firmware in the loop"
            )
        from rig.actuators.serial import SerialActuator

        return SerialActuator(arg)
    raise ValueError(f"unknown actuator {spec!r}: use one of {', '.join(SPECS)}")
