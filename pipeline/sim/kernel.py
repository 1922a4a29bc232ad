"""The physics step loop: Chipmunk steps, substeps and the flipper solenoid model.

The loop runs in C (``kernel.c``, compiled at install time into ``pipeline.sim._kernel``):
Python's overhead per physics step would otherwise cost more than the step itself. Where the
extension is not built, :func:`run_python` runs the same algorithm operation for operation,
only slower; ``PINBALL_KERNEL=python`` forces it (the tests compare the two).

Per whole step of ``dt``: the substep count is chosen from the speeds of the ball and of any
swinging bat tip so that nothing travels more than ``max_travel`` per substep (pymunk has no
swept collisions); every substep applies the coil torques, steps Chipmunk and applies the
bats' stops. The loop returns early after a step that raised a bat flag or in which a
collision callback asked to stop, so that Python handles those at once.
"""

from __future__ import annotations

import math
import os
import warnings

from pymunk._chipmunk import ffi as _pffi
from pymunk._chipmunk import lib as _cp

# Flags, as in kernel.h.
EOS, UP, SETTLE_UP, SETTLE_REST = 1, 2, 4, 8
SETTLE_ANGLE = math.radians(0.3)
SETTLE_SPEED = 2.0  # rad/s
SETTLE_IMPACT = 8.0  # rad/s

try:
    if os.environ.get("PINBALL_KERNEL") == "python":
        raise ImportError("PINBALL_KERNEL=python")
    from pipeline.sim._kernel import ffi as _kffi  # type: ignore[import-not-found]
    from pipeline.sim._kernel import lib as _klib  # type: ignore[import-not-found]
except ImportError as _err:  # pragma: no cover - depends on the install
    _kffi = _klib = None
    if os.environ.get("PINBALL_KERNEL") != "python":
        warnings.warn(
            f"C physics kernel not built ({_err}); the simulator runs ~3.5x slower. "
            "Reinstall with `pip install -e .` on a machine with a C compiler.",
            stacklevel=2,
        )

COMPILED = _klib is not None


# The coil's parameters, copied from the playfield into each bat's state.
COIL_FIELDS = (
    "torque",
    "ramp_s",
    "ramp_start_fraction",
    "hold_torque",
    "return_torque",
    "eos_torque_fraction",
    "stop_restitution",
    "rest_restitution",
)


class PyBatState:
    """A bat's state for the Python loop: the fields of ``pl_bat`` in kernel.h."""

    __slots__ = (("body", "moving", "pressed", "dir", "eos_latched", "hit_stop", "flags",
                  "rest", "up", "eos", "tip_arm") + COIL_FIELDS
                 + ("strength", "press_time", "stroke_time"))  # fmt: skip

    def __init__(self):
        for name in self.__slots__:
            setattr(self, name, 0)


def new_bats(n: int):
    """Storage for ``n`` bat states: a C array when the kernel is compiled."""
    if COMPILED:
        arr = _kffi.new(f"pl_bat[{n}]")
        return arr, [arr + i for i in range(n)]
    states = [PyBatState() for _ in range(n)]
    return states, states


def body_handle(body):
    """The handle of a pymunk body that the loop works on."""
    if COMPILED:
        return _kffi.cast("void *", int(_pffi.cast("uintptr_t", body._body)))
    return body._body


def _api():
    api = _kffi.new("pl_api *")
    for field, name in (
        ("space_step", "cpSpaceStep"),
        ("space_set_iterations", "cpSpaceSetIterations"),
        ("body_get_angle", "cpBodyGetAngle"),
        ("body_set_angle", "cpBodySetAngle"),
        ("body_get_angular_velocity", "cpBodyGetAngularVelocity"),
        ("body_set_angular_velocity", "cpBodySetAngularVelocity"),
        ("body_set_torque", "cpBodySetTorque"),
        ("body_get_velocity", "cpBodyGetVelocity"),
    ):
        ptr = int(_pffi.cast("uintptr_t", _pffi.addressof(_cp, name)))
        setattr(api, field, _kffi.cast(_kffi.typeof(getattr(api, field)), ptr))
    return api


_API = _api() if COMPILED else None


class Loop:
    """The step loop over one space, its ball body and its bats."""

    def __init__(self, space, bats_storage, nbats: int, ball_body):
        self.space = space
        self.bats = bats_storage
        self.nbats = nbats
        self.stop = _kffi.new("int[1]") if COMPILED else [0]
        self._space_c = (
            _kffi.cast("void *", int(_pffi.cast("uintptr_t", space._space)))
            if COMPILED
            else space._space
        )
        self._ball_handle = body_handle(ball_body)
        self._ball_c = None

    def set_ball(self, in_play: bool) -> None:
        """Whether the ball, whose speed sizes the substeps, is on the table."""
        self._ball_c = self._ball_handle if in_play else None

    def run(
        self,
        k0: int,
        n: int,
        dt: float,
        max_travel: float,
        iterations_idle: int,
        iterations_moving: int,
    ) -> int:
        """Run up to ``n`` steps from step index ``k0``; returns how many it ran."""
        self.space._locked = True  # pymunk's guard against adds/removes inside callbacks
        try:
            schedule = (k0, n, dt, max_travel, iterations_idle, iterations_moving, self.stop)
            if COMPILED:
                ball = self._ball_c if self._ball_c is not None else _kffi.NULL
                return _klib.pl_run(_API, self._space_c, ball, self.bats, self.nbats, *schedule)
            return run_python(self._space_c, self._ball_c, self.bats, *schedule)
        finally:
            self.space._locked = False


# --- the Python twin of kernel.c ------------------------------------------------------
def bat_torque(b, t: float) -> float:
    tau = -b.return_torque
    if b.pressed:
        if b.hit_stop:
            drive = b.hold_torque
        elif b.eos_latched:
            drive = b.eos_torque_fraction * b.torque
        else:
            ramp = (t - b.press_time) / b.ramp_s
            if ramp > 1.0:
                ramp = 1.0
            drive = b.torque * (b.ramp_start_fraction + (1.0 - b.ramp_start_fraction) * ramp)
        tau += b.strength * drive
    return b.dir * tau


def _after_substep(b, t: float) -> int:
    fl = 0
    a = _cp.cpBodyGetAngle(b.body)
    w = _cp.cpBodyGetAngularVelocity(b.body)
    d = b.dir
    if b.pressed and not b.eos_latched and d * (a - b.eos) >= 0:
        b.eos_latched = 1
        fl |= EOS
    if d * (a - b.up) >= 0:
        a = b.up
        _cp.cpBodySetAngle(b.body, a)
        if d * w > 0:
            w = 0.0 if d * w < SETTLE_IMPACT else -b.stop_restitution * w
            _cp.cpBodySetAngularVelocity(b.body, w)
        if b.pressed and not b.hit_stop:
            b.hit_stop = 1
            b.stroke_time = t - b.press_time
            fl |= UP
    elif d * (a - b.rest) <= 0:
        a = b.rest
        _cp.cpBodySetAngle(b.body, a)
        if d * w < 0:
            w = 0.0 if -d * w < SETTLE_IMPACT else -b.rest_restitution * w
            _cp.cpBodySetAngularVelocity(b.body, w)
    if abs(w) < SETTLE_SPEED:
        if b.pressed and b.hit_stop and abs(a - b.up) < SETTLE_ANGLE:
            fl |= SETTLE_UP
        elif not b.pressed and abs(a - b.rest) < SETTLE_ANGLE:
            fl |= SETTLE_REST
    b.flags |= fl
    return fl


def run_python(
    space, ball, bats, k0, n, dt, max_travel, iterations_idle, iterations_moving, stop
) -> int:
    """kernel.c's ``pl_run`` in Python."""
    step = _cp.cpSpaceStep
    for i in range(n):
        moving = [b for b in bats if b.moving]
        extra = 0.0
        for b in moving:
            tip = abs(_cp.cpBodyGetAngularVelocity(b.body)) * b.tip_arm
            if tip > extra:
                extra = tip
        speed = extra
        if ball is not None:
            v = _cp.cpBodyGetVelocity(ball)
            speed = math.sqrt(v.x * v.x + v.y * v.y) + extra
        sub = max(1, math.ceil(speed * dt / max_travel))
        _cp.cpSpaceSetIterations(space, iterations_moving if moving else iterations_idle)
        t = float(k0 + i + 1) * dt
        h = dt / sub
        flags = 0
        for _ in range(sub):
            for b in moving:
                _cp.cpBodySetTorque(b.body, bat_torque(b, t))
            step(space, h)
            for b in moving:
                flags |= _after_substep(b, t)
        if flags or stop[0]:
            return i + 1
    return n
