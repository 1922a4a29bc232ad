"""A stop signal that lands inside a physics callback (C calling back into Python) is not lost
and prints no traceback: cffi would swallow an exception raised there and print
"Exception ignored from cffi callback" (seen once in CI, in a mid-collect Ctrl-C)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A ball falls onto a static segment; its collision handler raises SIGINT at itself, so the
# signal handler runs inside pymunk's cffi callback, every time.
_SCENE = """
import signal, sys, time
import pymunk

space = pymunk.Space()
space.gravity = (0, -9.8)
ground = pymunk.Segment(space.static_body, (-1, 0), (1, 0), 0.01)
ground.collision_type = 1
body = pymunk.Body(1, 1)
body.position = (0, 0.05)
ball = pymunk.Circle(body, 0.02)
ball.collision_type = 2
space.add(ground, body, ball)
hits = []

def begin(arbiter, space, data):
    hits.append(1)
    if len(hits) == 1:
        signal.raise_signal(signal.SIGINT)

space.on_collision(2, 1, begin=begin)

def fall():
    for _ in range(200):
        space.step(1 / 500)
    assert hits, "the ball never touched the ground"
"""

_GUARDED = """
from rig.recorder import shutdown_guard
try:
    with shutdown_guard() as interrupt:
        fall()
        print("after the step", flush=True)
        interrupt.check()
    print("not stopped", flush=True)
except KeyboardInterrupt as stop:
    print("stopped", stop.signum, flush=True)
"""

_CLI_HANDLER = """
from rig.stop import stop_signal
signal.signal(signal.SIGINT, stop_signal)
try:
    fall()
    print("after the step", flush=True)
    time.sleep(5)
    print("not stopped", flush=True)
except KeyboardInterrupt as stop:
    print("stopped", stop.signum, flush=True)
"""


@pytest.mark.parametrize(
    "body", [pytest.param(_GUARDED, id="shutdown_guard"), pytest.param(_CLI_HANDLER, id="cli")]
)
def test_a_stop_inside_a_physics_callback_is_kept_and_quiet(body):
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_SCENE) + textwrap.dedent(body)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr  # no "Exception ignored from cffi callback"
    assert proc.stdout.splitlines() == ["after the step", "stopped 2"], proc.stdout
