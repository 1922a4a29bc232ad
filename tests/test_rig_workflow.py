"""The rig runner's user paths, through its real entry point, against a controller the
stages trained: `rig control --camera sim` gives the evaluate stage's shots bit for bit and
the evaluate stage judges the recorded session alike; the CLI refuses a camera rate or
playfield that contradicts the bundle; every rig command in the README runs as written
(the simulator standing in for the hardware, small counts)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from shotdata import write_params

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
EVAL_SEED = 4242
SMALL = {
    "collect": {"train_shots": 12, "validation_shots": 4, "record": False, "processes": 2},
    "tune": {"seed": 5, "n_jobs": 1, "storage": "datasets/tune/journal.log",
             "trials": {"mlp": 2, "svr": 2, "polynomial": 1}, "mlp_epochs": 200},
    "train": {"seed": 3},
    "evaluate": {"seed": EVAL_SEED, "targets": ["A"], "starts": ["ramp_middle"],
                 "models": ["mlp"], "processes": 1,
                 "shots": {"sac_vs_asac": 0, "models": 3, "oracle": 0, "train_size": 0}},
}  # fmt: skip


def _env():
    venv = Path(sys.executable).parent
    return {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy",
            "PATH": f"{venv}{os.pathsep}{os.environ.get('PATH', '')}"}  # fmt: skip


def _run(cmd, cwd, ok=True, timeout=600):
    proc = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip
    if ok:
        assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-1500:]}\n{proc.stderr[-2000:]}"
    return proc


def _rig(*args, cwd, ok=True):
    return _run([sys.executable, "-m", "rig.cli", *args], cwd, ok)


def _stage(name, root, params, ok=True):
    return _run([sys.executable, "-m", f"stages.{name}", "--params", str(params),
                 "--root", str(root)], ROOT, ok)  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A workspace whose stages collected, labelled, tuned and trained a small controller
    (datasets/models/*.npz) and evaluated it (3 shots at A from ramp_middle)."""
    root = tmp_path_factory.mktemp("trained")
    (root / "sessions").mkdir()
    params = write_params(root / "params.yaml", SMALL)
    for name in ("collect", "label", "tune", "train", "evaluate"):
        _stage(name, root, params)
    return root, params


@pytest.mark.slow
def test_rig_control_gives_the_evaluate_stages_shots_bit_for_bit(trained):
    root, params = trained
    out = _rig("control", "--params", str(params), "--target", "A", "--starts", "ramp_middle",
               "--shots", "3", "--trial", "models", "--seed", str(EVAL_SEED),
               "--record", "sessions/pin", cwd=root)  # fmt: skip
    stage = pd.read_parquet(root / "datasets/evaluation/shots.parquet").sort_values("index")
    session = pd.read_parquet(root / "sessions/pin/shots.parquet")
    assert len(stage) == len(session) == 3
    for col in ("seed", "fired", "flip_time", "delay_s"):
        assert stage[col].tolist() == session[col].tolist(), col  # exact, not approximate
    hits = int(stage.hit.sum())
    assert f"{hits} hits" in out.stdout
    # The evaluate stage judges the recorded session exactly as its own shots.
    doc = yaml.safe_load(params.read_text())
    doc["evaluate"]["sessions"] = ["sessions/pin"]
    p2 = root / "with-session.yaml"
    p2.write_text(yaml.safe_dump(doc))
    _stage("evaluate", root, p2)
    rows = pd.read_parquet(root / "datasets/evaluation/shots.parquet")
    judged = rows[rows.trial == "session"].sort_values("index")
    own = rows[rows.trial == "models"].sort_values("index")
    assert judged.error_in.tolist() == own.error_in.tolist()
    assert judged.hit.tolist() == own.hit.tolist()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("flags", "fragment"),
    [
        (["--fps", "100"], "contradicts the loop's camera rate 50 Hz"),
        (["--playfield", "wide_body"], "trained on playfield 'default'"),
        (["--predictor", "nowhere.npz"], "no such controller bundle"),
        (["--target", "Z"], "--target Z"),
    ],
)
def test_control_refuses_what_contradicts_the_bundle_in_one_line(trained, flags, fragment):
    root, params = trained
    proc = _rig("control", "--params", str(params), "--shots", "1", *flags, cwd=root, ok=False)
    assert proc.returncode != 0
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and "Traceback" not in proc.stderr, proc.stderr


# --- the README's rig commands ---------------------------------------------------------------
# What stands in for the hardware, and smaller counts: every other word is the README's.
STAND_INS = [
    (r"--camera spinnaker", "--camera sim --render 512x285"),
    (r"serial:/dev/ttyUSB0", "simavr"),
    (r"--shots 20\b", "--shots 2"),
    # the README's folder of board photos: OpenCV's tutorial photos of such a board
    (r"--images DIR\b", f"--images {ROOT / 'tests/data/charuco-opencv-tutorial'}"),
]


def readme_rig_commands() -> list[str]:
    """Every ``rig ...`` command in the README's shell blocks and numbered steps, joined
    across line breaks."""
    text = README.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    cmds = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#")[0].strip()
            if line.startswith(".venv/bin/rig ") or line.startswith("rig "):
                cmds.append(re.sub(r"^\.venv/bin/", "", line))
    for step in re.findall(r"`(rig [^`]+)`", text.replace("\n   ", " ")):
        if "--" in step and step not in cmds:
            cmds.append(step)
    return cmds


def test_the_readme_shows_the_real_machine_steps():
    cmds = " ".join(readme_rig_commands())
    for step in ("rig calibrate --capture", "rig background", "rig map", "rig collect",
                 "rig control", "rig infer"):  # fmt: skip
        assert step in cmds, step


def _as_rehearsed(cmd: str) -> list[str]:
    for pattern, repl in STAND_INS:
        cmd = re.sub(pattern, repl, cmd)
    words = shlex.split(cmd)[1:]
    if words[0] == "collect":
        words += ["--train-shots", "1", "--validation-shots", "1"]
    if words[0] == "calibrate" and "--capture" in words:
        words += ["--views", "6"]
    if words[0] == "play":
        words += ["--headless", "--seconds", "2"]
    if words[0] == "control" and "--background" in words:
        # A real camera is always tracked; the bundle's own profile (trained on truth +
        # noise here) would measure the simulator's truth and refuse the pixels' flags.
        words += ["--perception", "tracker"]
    return words


@pytest.mark.slow
def test_every_readme_rig_command_runs_as_written(trained):
    root, params = trained
    cmds = readme_rig_commands()
    assert len(cmds) >= 10
    # The steps run in order, each on what the earlier ones wrote (views, bg.npz, mapping,
    # sessions); the loop profile measures the ball with the tracker, as on a real machine.
    doc = yaml.safe_load(params.read_text())
    doc["loop"]["perception"]["kind"] = "tracker"
    (root / "params.yaml").write_text(yaml.safe_dump(doc))
    failures = []
    for cmd in cmds:
        words = _as_rehearsed(cmd)
        proc = _rig(*words, cwd=root, ok=False)
        if proc.returncode != 0:
            failures.append(f"{cmd}\n  -> {' '.join(words)}\n  {proc.stderr.strip()[-600:]}")
    assert not failures, "\n".join(failures)


def test_hardware_collect_flips_each_shot_at_its_own_sweep_position(monkeypatch, tmp_path):
    """On a live camera, shot i is flipped by a sweep controller at the plan's i-th
    position (the stage's sweep), and its session row carries its start and split."""
    import rig.commands.collect as collect
    from rig.cli import build_parser

    seen = {}

    def live(args, mode, profile, pf, shots, controller_for, row_for):
        seen["targets"] = [controller_for(i).target_m for i in range(len(shots))]
        seen["plan"] = [(s.start, s.split, s.target_m) for s in shots]
        seen["row"], _ = row_for(0, shots[0], [], 1.25, 0.004)

    monkeypatch.setattr(collect, "run_live_session", live)
    params = write_params(tmp_path / "params.yaml", {})
    args = build_parser().parse_args(
        ["collect", "--params", str(params), "--camera", "opencv:0", "--actuator",
         "serial:/dev/null", "--train-shots", "4", "--validation-shots", "2",
         "--starts", "ramp_middle,cradled"]
    )  # fmt: skip
    assert collect.run(args) == 0
    assert seen["targets"] == [t for _, _, t in seen["plan"]]
    assert len(set(seen["targets"])) == 12  # every shot its own position
    assert {(s, sp) for s, sp, _ in seen["plan"]} == {
        (s, sp) for s in ("ramp_middle", "cradled") for sp in ("train", "validation")
    }
    assert seen["row"]["start"] == "ramp_middle" and seen["row"]["split"] == "train"
    assert seen["row"]["flip_time"] == 1.25 and seen["row"]["flags"] == "unlabelled"


def test_replay_of_a_cut_recording_says_what_was_lost_and_writes_nothing(tmp_path):
    params = write_params(tmp_path / "params.yaml", {})
    _rig("collect", "--params", str(params), "--train-shots", "3", "--validation-shots", "0",
         "--starts", "ramp_middle,cradled", "--record", "rec", cwd=tmp_path)  # fmt: skip
    mcap = tmp_path / "rec/recording.mcap"
    blob = mcap.read_bytes()
    mcap.write_bytes(blob[: len(blob) // 2])
    args = ["replay", "rec", "--params", str(params), "--perception", "truth_noise",
            "--out", "t.parquet"]  # fmt: skip
    proc = _rig(*args, cwd=tmp_path, ok=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "frames read" in proc.stderr and "nothing written" in proc.stderr, proc.stderr
    assert not (tmp_path / "t.parquet").exists()
    ok = _rig(*args, "--accept-partial", cwd=tmp_path)
    assert "partial recording accepted" in ok.stderr and (tmp_path / "t.parquet").exists()
