"""The C step loop and its Python twin play the very same game."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pipeline.sim import kernel

SCRIPT = r"""
import json
import numpy as np
from pipeline.sim import kernel
from pipeline.sim.game import PinballGame
from pipeline.sim.scripted import ScriptedPlayer, apply_buttons, Buttons
g = PinballGame("default", seed=5)
player = ScriptedPlayer(np.random.default_rng(5))
rng = np.random.default_rng(6)
pulling = False
g.start()
trace = []
events = []
for i in range(4000):
    b = player.decide(g)
    # Random extra flips, as an exploring agent makes: the bats swing most of the time.
    b = Buttons(b.left or rng.random() < 0.3, b.right or rng.random() < 0.3, b.plunger)
    apply_buttons(g, b, pulling)
    pulling = b.plunger
    g.advance(0.01)
    if g.game_over:  # play on: a new game
        events += g.events
        g.start()
    x, y, vx, vy = g.ball_state()
    trace.append([x, y, vx, vy, g.flipper_angle("left"), g.flipper_angle("right"), g.score])
print(json.dumps({"compiled": kernel.COMPILED, "trace": trace,
                  "events": [e.as_dict() for e in events + g.events]}))
"""


def _play(env_kernel: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PINBALL_KERNEL"}
    if env_kernel:
        env["PINBALL_KERNEL"] = env_kernel
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return json.loads(out.stdout.replace("NaN", "null"))


@pytest.mark.skipif(not kernel.COMPILED, reason="the C kernel is not built in this install")
def test_c_kernel_and_python_twin_agree_bit_for_bit():
    c = _play(None)
    py = _play("python")
    assert c["compiled"] and not py["compiled"]
    flips = sum(1 for e in c["events"] if e["kind"] == "flipper" and e["detail"] == "pressed")
    assert flips > 10 and len(c["trace"]) > 500  # a real game, with flipper action
    assert c["trace"] == py["trace"]
    assert c["events"] == py["events"]


def test_install_builds_the_c_kernel():
    # CI installs with a compiler present; a silent fallback would make the simulator ~5x
    # slower without anyone noticing.
    if os.environ.get("PINBALL_KERNEL") == "python":
        pytest.skip("Python loop forced")
    assert kernel.COMPILED
