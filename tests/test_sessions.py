"""Recorded rig sessions into the stages: `rig collect --record` and `rig control --record`
write sessions the collect and evaluate stages read; the same seeds through the CLI and the
stage give the same shots, bit for bit; a session of another loop, playfield or camera, a
session that was not closed or holds no shots is refused with its folder named, and nothing
is half-written."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from shotdata import write_params

ROOT = Path(__file__).resolve().parents[1]
RIG = [sys.executable, "-m", "rig.cli"]
PLAN = {"train_shots": 2, "validation_shots": 1, "starts": ["ramp_middle", "cradled"]}


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}


def _run(cmd, cwd, ok=True):
    proc = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True)
    if ok:
        assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def _stage(name, params, root, ok=True):
    quiet = ["--no-progress"] if name in ("collect", "evaluate") else []
    cmd = [sys.executable, "-m", f"stages.{name}", "--params", str(params), "--root", str(root)]
    return _run([*cmd, *quiet], ROOT, ok)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A small collection plan made by the collect stage (source sim) in one root and by
    ``rig collect --record`` in another, with the stage's params."""
    base = tmp_path_factory.mktemp("sessions")
    params = write_params(
        base / "params.yaml", {"collect": {**PLAN, "record": False, "processes": 1}}
    )
    stage_root = base / "stage"
    stage_root.mkdir()
    _stage("collect", params, stage_root)
    cli_root = base / "cli"
    (cli_root / "sessions").mkdir(parents=True)
    out = _run([*RIG, "collect", "--params", str(params), "--record", "sessions/day1"], cli_root)
    return base, params, stage_root, cli_root, out.stdout


def test_rig_collect_makes_the_collect_stages_shots_bit_for_bit(recorded):
    base, params, stage_root, cli_root, stdout = recorded
    assert "rig collect: 6 shots, 6 flipped" in stdout
    stage = pd.read_parquet(stage_root / "datasets/shots/shots.parquet")
    session = pd.read_parquet(cli_root / "sessions/day1/shots.parquet")
    pd.testing.assert_frame_equal(stage.reset_index(drop=True), session.reset_index(drop=True))
    st = pd.read_parquet(stage_root / "datasets/shots/tracks.parquet")
    se = pd.read_parquet(cli_root / "sessions/day1/tracks.parquet")
    pd.testing.assert_frame_equal(st.reset_index(drop=True), se.reset_index(drop=True))
    info = json.loads((cli_root / "sessions/day1/session.json").read_text())
    assert info["complete"] and info["mode"] == "collect" and info["shots"] == 6


def test_the_collect_stage_reads_recorded_sessions_into_the_same_tables(recorded):
    base, params, stage_root, cli_root, _ = recorded
    doc = yaml.safe_load(params.read_text())
    doc["collect"].update(source="sessions", sessions=["sessions/day1"])
    p2 = cli_root / "params.yaml"
    p2.write_text(yaml.safe_dump(doc))
    _stage("collect", p2, cli_root)
    a = pd.read_parquet(stage_root / "datasets/shots/shots.parquet")
    b = pd.read_parquet(cli_root / "datasets/shots/shots.parquet")
    pd.testing.assert_frame_equal(a, b)
    m = json.loads((cli_root / "reports/details/collect.json").read_text())
    assert m["source"] == "sessions" and m["shots"] == 6
    # ... and the label stage labels them as it labels simulated shots.
    _stage("label", p2, cli_root)
    assert json.loads((cli_root / "reports/metrics/label.json").read_text())["labelled"] >= 5


def _refused(cli_root, params_doc, session, fragment):
    """The collect stage refuses ``session`` with one line naming it and ``fragment``; the
    stage's outputs are not (re)written."""
    doc = json.loads(json.dumps(params_doc))
    doc["collect"].update(source="sessions", sessions=[session])
    p = cli_root / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    out_dir = cli_root / "bad-root"
    (out_dir / "sessions").mkdir(parents=True, exist_ok=True)
    src = cli_root / session
    dst = out_dir / session
    if src.exists() and not dst.exists():
        subprocess.run(["cp", "-r", str(src), str(dst)], check=True)
    proc = _stage("collect", p, out_dir, ok=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) <= 2 and "Traceback" not in proc.stderr, proc.stderr
    assert session in proc.stderr and fragment in proc.stderr, proc.stderr
    assert not (out_dir / "datasets/shots/shots.parquet").exists()
    return dst


def _cut(path: Path) -> None:
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])


def _copy_session(cli_root, name, edit):
    src, dst = cli_root / "sessions/day1", cli_root / f"sessions/{name}"
    subprocess.run(["rm", "-rf", str(dst)], check=True)
    subprocess.run(["cp", "-r", str(src), str(dst)], check=True)
    info = json.loads((dst / "session.json").read_text())
    edit(info, dst)
    (dst / "session.json").write_text(json.dumps(info))
    return f"sessions/{name}"


@pytest.mark.parametrize(
    ("name", "edit", "fragment"),
    [
        ("rate", lambda i, d: i["profile"].update(camera_hz=100.0), "camera_hz"),
        ("open", lambda i, d: i.update(complete=False), "not closed"),
        ("table", lambda i, d: i.update(playfield="wide_body"), "playfield"),
        ("empty", lambda i, d: (d / "shots.parquet").unlink(), "shots.parquet"),
        ("cut", lambda i, d: _cut(d / "tracks.parquet"), "tracks.parquet"),
        ("version", lambda i, d: i.update(format="pinball-lab/session/0"), "session/1"),
        ("mode", lambda i, d: i.update(mode="control"), "control session"),
    ],
)
def test_a_session_that_cannot_be_used_is_refused_naming_it(recorded, name, edit, fragment):
    base, params, stage_root, cli_root, _ = recorded
    session = _copy_session(cli_root, name, edit)
    _refused(cli_root, yaml.safe_load(params.read_text()), session, fragment)


def test_sessions_of_two_cameras_are_never_mixed(recorded):
    base, params, stage_root, cli_root, _ = recorded
    other = _copy_session(cli_root, "cam", lambda i, d: i.update(camera={"kind": "opencv:1"}))
    doc = yaml.safe_load(params.read_text())
    doc["collect"].update(source="sessions", sessions=["sessions/day1", other])
    p = cli_root / "two.yaml"
    p.write_text(yaml.safe_dump(doc))
    proc = _stage("collect", p, cli_root, ok=False)
    assert proc.returncode == 2 and "never mixed" in proc.stderr and other in proc.stderr


def test_a_missing_session_folder_or_one_outside_sessions_is_named(recorded):
    base, params, stage_root, cli_root, _ = recorded
    doc = yaml.safe_load(params.read_text())
    for sessions, fragment in (
        (["sessions/nope"], "sessions/nope"),
        (["elsewhere"], "under sessions/"),
    ):
        doc["collect"].update(source="sessions", sessions=sessions)
        p = cli_root / "missing.yaml"
        p.write_text(yaml.safe_dump(doc))
        proc = _stage("collect", p, cli_root, ok=False)
        assert proc.returncode == 2 and fragment in proc.stderr, proc.stderr
