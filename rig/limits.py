"""The actuator's limits, defined once: ``firmware/src/config.h``.

The firmware is compiled from that header; the host reads the same ``#define`` lines here,
so the simulated actuator (rig/actuators/sim.py), the firmware in simavr and the firmware on
a board all enforce one longest press per output, one host-silence timeout, one minimum
delay after a sync edge, and so on. Change a number in config.h and every backend follows
(the firmware once rebuilt: ``make -C firmware``; ``rig status`` shows what each reports).

Only object-like ``#define NAME <integer expression>`` lines are read: integer literals
(decimal or hex, with ``u``/``l`` suffixes), names defined earlier, ``+ - * / % << >>`` and
parentheses. A ``#ifndef NAME`` / ``#define NAME ...`` default counts as the value of a
normal build. The ``OUT_*`` enum gives the order of the outputs.
"""

from __future__ import annotations

import ast
import functools
import operator
import re
from dataclasses import dataclass
from pathlib import Path

CONFIG_H = Path(__file__).resolve().parents[1] / "firmware" / "src" / "config.h"

_DEFINE = re.compile(r"^\s*#\s*define\s+([A-Za-z_]\w*)(?!\()[ \t]+(.+?)\s*$", re.M)
_LITERAL = re.compile(r"\b(0[xX][0-9a-fA-F]+|\d+)[uUlL]*\b")
_NAME = re.compile(r"\b[A-Za-z_]\w*\b")
_ENUM = re.compile(r"enum\s*\{([^}]*)\}", re.S)
_OPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.FloorDiv: operator.floordiv,
    ast.Mod: operator.mod,
    ast.LShift: operator.lshift,
    ast.RShift: operator.rshift,
}


class LimitsError(ValueError):
    """config.h is missing, or lacks or garbles a limit; the message names the file and key."""


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def _evaluate(expr: str, known: dict[str, int]) -> int | None:
    """The value of a C integer expression, or None where it is not one we read."""
    py = _LITERAL.sub(lambda m: str(int(m.group(1), 0)), expr)
    names = set(_NAME.findall(py))
    if names - set(known):
        return None
    py = _NAME.sub(lambda m: str(known[m.group(0)]), py).replace("/", "//")
    try:
        tree = ast.parse(py, mode="eval")
    except SyntaxError:
        return None

    def value(node) -> int:
        if isinstance(node, ast.Expression):
            return value(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = value(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](value(node.left), value(node.right))
        raise ValueError(node)

    try:
        return value(tree)
    except (ValueError, ZeroDivisionError):
        return None


def parse_defines(text: str) -> dict[str, int]:
    """Every object-like ``#define`` of ``text`` whose value is an integer expression."""
    known: dict[str, int] = {}
    for name, expr in _DEFINE.findall(_strip_comments(text)):
        v = _evaluate(expr, known)
        if v is not None:
            known[name] = v
    return known


def parse_outputs(text: str) -> tuple[str, ...]:
    """The outputs in firmware index order, from the ``enum { OUT_LEFT = 0, ... }``."""
    for body in _ENUM.findall(_strip_comments(text)):
        entries = {}
        for item in body.split(","):
            name, _, value = item.partition("=")
            name = name.strip()
            if name.startswith("OUT_") and name != "N_OUT" and value.strip():
                entries[name[4:].lower()] = int(value.strip(), 0)
        if entries:
            return tuple(sorted(entries, key=entries.__getitem__))
    return ()


@dataclass(frozen=True)
class FirmwareLimits:
    """The limits a backend enforces, in seconds (config.h holds Timer1 ticks and ms)."""

    ticks_per_s: int
    protocol_version: int
    firmware_version: str  # "major.minor"
    outputs: tuple[str, ...]
    min_delay_ticks: int
    min_delay_s: float  # a shorter delay after a sync edge fires at edge + this
    max_delay_s: float  # the longest delay a FIRE may name
    max_frames_ahead: int  # the farthest future frame a FIRE may name
    min_hold_s: float  # the shortest press
    max_hold_s: dict[str, float]  # each output's longest press (longer ones are cut)
    max_max_hold_s: float  # the longest press a command may ask for at all
    heartbeat_timeout_s: float  # host silence after which every output is released
    min_heartbeat_timeout_s: float
    max_heartbeat_timeout_s: float

    def reported(self) -> dict:
        """The limits as a STATUS reply reports them (rig.protocol.decode_status): the keys
        every backend's ``status()`` carries, with these values after a reset."""
        return {
            "heartbeat_timeout_s": self.heartbeat_timeout_s,
            "max_hold_s": dict(self.max_hold_s),
            "min_delay_s": self.min_delay_s,
        }


REPORTED = ("heartbeat_timeout_s", "max_hold_s", "min_delay_s")  # FirmwareLimits.reported


def limits_from_text(text: str, source: str = "config.h") -> FirmwareLimits:
    """The limits a config.h text defines; LimitsError naming the first missing key."""
    d = parse_defines(text)
    need = (
        "TICKS_PER_S",
        "PROTO_VERSION",
        "FW_VERSION",
        "MIN_DELAY_TICKS",
        "MAX_DELAY_TICKS",
        "MAX_FRAMES_AHEAD",
        "MIN_HOLD_TICKS",
        "DEFAULT_MAX_HOLD_FLIPPER",
        "DEFAULT_MAX_HOLD_START",
        "MAX_MAX_HOLD",
        "DEFAULT_HB_TIMEOUT_MS",
        "MIN_HB_TIMEOUT_MS",
        "MAX_HB_TIMEOUT_MS",
    )
    missing = [k for k in need if k not in d]
    if missing:
        raise LimitsError(f"{source}: no integer #define for {', '.join(missing)}")
    outputs = parse_outputs(text)
    if not outputs:
        raise LimitsError(f"{source}: no enum of OUT_* outputs")
    tps = d["TICKS_PER_S"]
    flipper, start = d["DEFAULT_MAX_HOLD_FLIPPER"] / tps, d["DEFAULT_MAX_HOLD_START"] / tps
    return FirmwareLimits(
        ticks_per_s=tps,
        protocol_version=d["PROTO_VERSION"],
        firmware_version=f"{d['FW_VERSION'] >> 8}.{d['FW_VERSION'] & 0xFF}",
        outputs=outputs,
        min_delay_ticks=d["MIN_DELAY_TICKS"],
        min_delay_s=d["MIN_DELAY_TICKS"] / tps,
        max_delay_s=d["MAX_DELAY_TICKS"] / tps,
        max_frames_ahead=d["MAX_FRAMES_AHEAD"],
        min_hold_s=d["MIN_HOLD_TICKS"] / tps,
        # The firmware's sched_init: flippers one value, the start button (plunger) another.
        max_hold_s={o: start if o == "start" else flipper for o in outputs},
        max_max_hold_s=d["MAX_MAX_HOLD"] / tps,
        heartbeat_timeout_s=d["DEFAULT_HB_TIMEOUT_MS"] / 1000,
        min_heartbeat_timeout_s=d["MIN_HB_TIMEOUT_MS"] / 1000,
        max_heartbeat_timeout_s=d["MAX_HB_TIMEOUT_MS"] / 1000,
    )


@functools.cache
def firmware_limits(path: str | Path = CONFIG_H) -> FirmwareLimits:
    """The limits ``path`` (by default the checkout's firmware/src/config.h) defines."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise LimitsError(
            f"{path}: cannot read the firmware's limits ({e.strerror}); the rig runs from a "
            "checkout that holds firmware/"
        ) from e
    return limits_from_text(text, str(path))


FIRMWARE = firmware_limits()
