"""The session-only evaluate (issue 27, deliverable 4): judging recorded ``rig control``
sessions needs no simulator trial, no background model and no controller bundle, and
``reports/metrics/evaluate.json`` carries the sessions' hit rates in its headline.

A real ``rig control --record`` session on the simulator (2 + 3 shots at targets A and B
with a real controller bundle) is judged by ``python -m stages.evaluate --params ... --root
...`` in a root that holds nothing but ``sessions/`` and the params file.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from shotdata import synthetic_states, write_params

ROOT = Path(__file__).resolve().parents[1]
ZERO = {"sac_vs_asac": 0, "models": 0, "oracle": 0, "train_size": 0}


def _run(cmd, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _evaluate(root: Path, params: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "stages.evaluate", "--params", str(params), "--root", str(root),
           "--no-progress"]  # fmt: skip
    return _run(cmd, ROOT)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A root with two recorded control sessions (targets A and B), nothing else but the
    params file; the stdout of each ``rig control``."""
    from pipeline.models import PREDICTORS
    from pipeline.models.bundle import ControllerBundle, playfield_digest
    from pipeline.playfield import load_playfield
    from pipeline.profile import load_profile

    root = tmp_path_factory.mktemp("eval-sessions")
    params = write_params(root / "params.yaml", {"evaluate": {"shots": ZERO}})
    model = PREDICTORS["polynomial"]().fit(*synthetic_states())
    bundle = tmp_path_factory.mktemp("bundle") / "poly.npz"
    pf = load_playfield("default")
    ControllerBundle("poly", model, load_profile(params), "default", playfield_digest(pf)).save(
        bundle
    )
    outs = {}
    for name, target, shots in (("control-A", "A", 2), ("control-B", "B", 3)):
        cmd = [sys.executable, "-m", "rig.cli", "control", "--params", str(params), "--target",
               target, "--shots", str(shots), "--starts", "ramp_middle", "--predictor",
               str(bundle), "--record", f"sessions/{name}"]  # fmt: skip
        proc = _run(cmd, root)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs[name] = proc.stdout
    return root, params, outs


def _hits(stdout: str) -> tuple[int, int]:
    m = re.search(r"(\d+) shots, \d+ fired, (\d+) hits", stdout)
    assert m, stdout
    return int(m.group(1)), int(m.group(2))


def test_sessions_alone_are_judged_without_simulator_background_or_bundle(recorded):
    root, params, outs = recorded
    p = yaml.safe_load(params.read_text())
    p["evaluate"]["sessions"] = ["sessions/control-A", "sessions/control-B"]
    params2 = root / "judge.yaml"
    params2.write_text(yaml.safe_dump(p))
    proc = _evaluate(root, params2)
    assert proc.returncode == 0, proc.stderr
    # Nothing of the simulator's side was there or was made.
    for absent in ("datasets/background", "datasets/models", "datasets/labels"):
        assert not (root / absent).exists(), absent
    shots = pd.read_parquet(root / "datasets/evaluation/shots.parquet")
    assert set(shots.trial) == {"session"}
    n_a, hits_a = _hits(outs["control-A"])
    n_b, hits_b = _hits(outs["control-B"])
    assert len(shots) == n_a + n_b == 5
    # The headline carries the sessions' score, equal to what the live runs printed.
    head = json.loads((root / "reports/metrics/evaluate.json").read_text())
    assert head["sessions"]["shots"] == 5
    assert head["sessions"]["hit_rate"] == pytest.approx((hits_a + hits_b) / 5)
    details = json.loads((root / "reports/details/evaluate.json").read_text())
    by = details["sessions"]["by_session"]
    assert by[str(root / "sessions/control-A")]["hits"] == hits_a
    assert by[str(root / "sessions/control-B")]["hits"] == hits_b
    cells = details["sessions"]["hit_rate_by_cell"]["poly"]["ramp_middle"]
    assert set(cells) == {"A", "B"}
    lowest = min(v for v in cells.values())
    assert head["sessions"]["lowest_hit_rate"] == pytest.approx(lowest)
    assert f"session: 5 shots, hit rate {100 * (hits_a + hits_b) / 5:.1f}%" in proc.stdout


def test_a_tracker_profile_needs_no_background_model_to_judge_sessions(recorded, tmp_path):
    """The review's step 8: with ``loop.perception.kind: tracker`` the stage refused without
    the simulator's background model although it only judged sessions."""
    import shutil

    root, params, _ = recorded
    ws = tmp_path / "ws"
    shutil.copytree(root / "sessions/control-A", ws / "sessions/control-A")
    info_path = ws / "sessions/control-A/session.json"
    info = json.loads(info_path.read_text())
    info["profile"]["perception"]["kind"] = "tracker"  # as a tracker session says
    info_path.write_text(json.dumps(info))
    p = yaml.safe_load(params.read_text())
    p["loop"]["perception"]["kind"] = "tracker"
    p["evaluate"]["sessions"] = ["sessions/control-A"]
    (ws / "params.yaml").write_text(yaml.safe_dump(p))
    proc = _evaluate(ws, ws / "params.yaml")
    assert proc.returncode == 0, proc.stderr
    head = json.loads((ws / "reports/metrics/evaluate.json").read_text())
    assert head["sessions"]["shots"] == 2


def test_nothing_to_do_and_a_refused_session_write_nothing(recorded, tmp_path):
    import shutil

    root, params, _ = recorded
    ws = tmp_path / "ws"
    shutil.copytree(root / "sessions/control-A", ws / "sessions/control-A")
    p = yaml.safe_load(params.read_text())
    (ws / "none.yaml").write_text(yaml.safe_dump(p))
    proc = _evaluate(ws, ws / "none.yaml")
    assert proc.returncode == 2 and "nothing to do" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # A session judged under another loop than params.yaml's is refused, naming both.
    p["evaluate"]["sessions"] = ["sessions/control-A"]
    p["loop"]["camera_hz"] = 100
    (ws / "other.yaml").write_text(yaml.safe_dump(p))
    proc = _evaluate(ws, ws / "other.yaml")
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "params.yaml's loop" in err[0] and "camera_hz" in err[0], err
    assert not (ws / "datasets").exists() and not (ws / "reports").exists()
