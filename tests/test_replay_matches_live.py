"""A recorded session replays as the loop saw it: `rig replay` of a live tracker session gives
the live detections, and `rig infer` on it the live fire decisions, frame for frame (issue 27:
frames stored as JPEG replayed at 59% detection where the loop had 99.7%). Images are stored
losslessly (PNG) by default; what a replay cannot reproduce it says in one line: JPEG frames,
images of only some frames. `rig infer` refuses a cut recording unless --accept-partial.

The sessions run the real commands on the simulator: a camera rendered at 512x285, the tracker
on a background model fitted with `rig background`. The profile leaves the rim-bias
correction off: on the simulator the live tracker takes a correction measured on the renderer
itself, which a replay (like any real camera) does not have.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from shotdata import write_params

from pipeline.shots.sessions import TRACKS_NAME
from rig.recorder import read_recording

ROOT = Path(__file__).resolve().parents[1]
RENDER = "512x285"
LO = 0.03
SWEEP = ("--sweep", repr(LO), repr(LO + 1e-12))  # every shot flips at LO along the bat
SHOTS = ("--train-shots", "1", "--validation-shots", "0",
         "--starts", "ramp_middle,ramp_upper,ramp_lower")  # fmt: skip
pytestmark = pytest.mark.slow


def _rig(*args, cwd, ok=True):
    venv = Path(sys.executable).parent
    path = f"{venv}{os.pathsep}{os.environ['PATH']}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy",
           "SDL_AUDIODRIVER": "dummy", "PATH": path}  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    if ok:
        assert proc.returncode == 0, f"{args}\n{proc.stdout[-1500:]}\n{proc.stderr[-2000:]}"
    return proc


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A live collect session of 3 shots through the tracker, every frame's image recorded."""
    root = tmp_path_factory.mktemp("live")
    loop = {"perception": {"kind": "tracker", "rim_bias": {"correct": False}}}
    params = write_params(root / "params.yaml", {}, loop)
    common = ("--params", str(params))
    _rig("background", "--camera", "sim", "--render", RENDER, *common, "--out", "bg.npz",
         cwd=root)  # fmt: skip
    proc = _rig("collect", "--render", RENDER, "--background", "bg.npz", *common, *SHOTS,
                *SWEEP, "--record", "rec", "--image-every", "1", cwd=root)  # fmt: skip
    return root, common, proc.stdout


def _live_balls(folder: Path) -> list[tuple]:
    """(shot, counter, detected, u, v, x, y) of every frame the live loop recorded."""
    return [
        (
            m.data["shot"],
            m.sequence,
            m.data["detected"],
            m.data["u"],
            m.data["v"],
            m.data["x"],
            m.data["y"],
        )  # fmt: skip
        for m in read_recording(folder).messages({"/ball"})
    ]


def _decisions(folder: Path) -> list[tuple]:
    return [
        (m.data["counter"], m.data["fire"], m.data["output"], m.data["reason"], m.data["delay_s"])
        for m in read_recording(folder).messages({"/control/decision"})
    ]


def test_replay_gives_the_live_detections(live):
    root, common, stdout = live
    assert "recorded 3 shots into rec (" in stdout and "MB a shot)" in stdout, stdout
    proc = _rig("replay", "rec", *common, "--background", "bg.npz", "--out", "replay.parquet",
                cwd=root)  # fmt: skip
    assert "JPEG" not in proc.stderr and "have an image" not in proc.stderr, proc.stderr
    replay = pq.read_table(root / "replay.parquet").to_pylist()
    live_balls = _live_balls(root / "rec")
    assert len(replay) == len(live_balls) > 150
    found = sum(b[2] for b in live_balls)
    assert found > 0.9 * len(live_balls)  # the tracker works at this size: a real comparison
    got = [(r["shot"], r["counter"], r["detected"], r["u"], r["v"], r["x"], r["y"])
           for r in replay]  # fmt: skip
    assert got == live_balls

    # The session's own table: the found frames of each shot, where the loop had them.
    tracks = pq.read_table(root / "rec" / TRACKS_NAME).to_pylist()
    table = [(t["shot_id"], t["u"], t["v"], t["x"], t["y"]) for t in tracks]
    assert table == [(r["shot"], r["u"], r["v"], r["x"], r["y"]) for r in replay if r["detected"]]


def test_infer_on_the_recording_makes_the_live_fire_decisions(live):
    root, common, _ = live
    proc = _rig("infer", "--camera", "file:rec", *common, "--background", "bg.npz",
                "--controller", "sweep", "--position", repr(LO), "--record", "dry",
                "--image-every", "0", cwd=root)  # fmt: skip
    assert "3 fire decisions" in proc.stdout, proc.stdout
    ours, theirs = _decisions(root / "dry"), _decisions(root / "rec")
    assert sum(d[1] for d in theirs) == 3 and len(ours) == len(theirs)
    for a, b in zip(ours, theirs, strict=True):
        assert a[:4] == b[:4]
        assert a[4] == pytest.approx(b[4], abs=1e-9)  # the flip points differ by 1e-12 m


def test_jpeg_and_sparse_images_are_said_and_skipped(live):
    root, common, _ = live
    one = ("--train-shots", "1", "--validation-shots", "0", "--starts", "ramp_middle")
    for name, extra in (("jpeg", ("--image-format", "jpeg")), ("every5", ("--image-every", "5"))):
        _rig("collect", "--render", RENDER, "--background", "bg.npz", *common, *one, *SWEEP,
             "--record", name, *extra, cwd=root)  # fmt: skip
    proc = _rig("replay", "jpeg", *common, "--background", "bg.npz", "--out", "j.parquet",
                cwd=root)  # fmt: skip
    assert "stored as JPEG (lossy)" in proc.stderr and "detections may differ" in proc.stderr
    assert read_recording(root / "jpeg").image_format() == "jpeg"

    proc = _rig("replay", "every5", *common, "--background", "bg.npz", "--out", "s.parquet",
                cwd=root)  # fmt: skip
    frames = len(_live_balls(root / "every5"))
    images = (frames + 4) // 5
    line = f"{images} of {frames} frames have an image (recorded with --image-every 5)"
    assert line in proc.stderr, proc.stderr
    # The tracker ran on the frames with an image only: the others are counter gaps.
    replay = pq.read_table(root / "s.parquet").to_pylist()
    assert [r["counter"] for r in replay] == list(range(0, frames, 5))
    assert f"{images} frames" in proc.stdout

    proc = _rig("infer", "--camera", "file:every5", *common, "--background", "bg.npz",
                "--controller", "sweep", cwd=root)  # fmt: skip
    assert "rig infer: " + line in proc.stderr, proc.stderr


def test_infer_refuses_a_cut_recording_unless_accept_partial(live):
    root, common, _ = live
    params = write_params(root / "truth.yaml", {})  # truth + noise: no pixels needed
    _rig("collect", "--params", str(params), *SHOTS, "--record", "truth", cwd=root)
    mcap = root / "truth" / "recording.mcap"
    blob = mcap.read_bytes()
    mcap.write_bytes(blob[: len(blob) // 2])
    args = ("infer", "--camera", "file:truth", "--params", str(params), "--controller", "sweep")
    proc = _rig(*args, "--record", "dry-cut", cwd=root, ok=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "frames read" in proc.stderr, proc.stderr
    assert "nothing written (--accept-partial runs on what is there)" in proc.stderr
    assert not (root / "dry-cut").exists()
    ok = _rig(*args, "--accept-partial", cwd=root)
    assert "rig infer: partial recording accepted: " in ok.stderr
    assert "fire decisions" in ok.stdout
