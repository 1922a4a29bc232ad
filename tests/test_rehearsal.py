"""The dress rehearsal, reduced: the real-machine workflow through the rig CLI only (rendered
camera, tracker, firmware in simavr, `dvc repro` on the recorded sessions), failing when the
trained controller's hit rate collapses. `make rehearsal` runs it at full size."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

REDUCED = [
    "--size", "1024x570", "--train-shots", "30", "--validation-shots", "6",
    "--collect-starts", "ramp_middle", "--control-shots", "4", "--targets", "A,D",
    "--starts", "ramp_middle", "--views", "6", "--min-hit-rate", "0.75",
]  # fmt: skip


@pytest.mark.slow
def test_the_reduced_rehearsal_trains_on_recorded_sessions_and_hits(tmp_path, firmware):
    out = tmp_path / "rehearsal.json"
    proc = subprocess.run(
        [sys.executable, "-m", "rig.rehearsal", *REDUCED, "--workspace", str(tmp_path / "ws"),
         "--out", str(out)],
        capture_output=True, text=True, timeout=1500,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    f = json.loads(out.read_text())
    assert f["collected"] == 36 and f["labelled"] >= 30
    assert set(f["hit_rate"]) == {"A", "D"}
    assert f["lowest_hit_rate"] >= 0.75
    # The tracker saw the ball: every session's detection share is recorded, and high.
    assert all(v is not None and v >= 0.95 for v in f["detection"].values()), f["detection"]
    # The workspace ran the stages on the sessions, not the simulator's own collection.
    collect = json.loads((tmp_path / "ws/reports/details/collect.json").read_text())
    assert collect["source"] == "sessions" and collect["perception"] == "tracker"
    assert {"calibrate", "background", "map", "collect", "train", "control", "evaluate"} <= set(
        f["wall_s"]
    )
