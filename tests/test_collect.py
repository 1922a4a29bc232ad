"""The collect stage with tiny params: schema, phases, counts, determinism, bad params."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.shots.schema import SHOTS, TRACKS
from stages import collect

TINY = {
    "seed": 3,
    "train_shots": 2,
    "validation_shots": 1,
    "starts": ["ramp_middle", "cradled"],
    "processes": 1,
}


def _params(tmp_path, **over):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"collect": {**TINY, **over}, "other": {"x": 1}}))
    return path


def _run(tmp_path, name, processes=None, **over):
    root = tmp_path / name
    m = collect.run(_params(tmp_path, **over), root, processes=processes, progress=False)
    shots = pq.read_table(root / collect.SHOTS_PATH)
    tracks = pq.read_table(root / collect.TRACKS_PATH)
    return m, shots, tracks, root


def test_collect_writes_the_declared_tables(tmp_path):
    m, shots, tracks, root = _run(tmp_path, "a")
    assert shots.schema.equals(SHOTS) and tracks.schema.equals(TRACKS)
    s = shots.to_pandas()
    assert len(s) == 6 and list(s.shot_id) == list(range(6))
    assert sorted(s.groupby(["start", "split"]).size().items()) == [
        (("cradled", "train"), 2),
        (("cradled", "validation"), 1),
        (("ramp_middle", "train"), 2),
        (("ramp_middle", "validation"), 1),
    ]
    assert (s["flags"] == collect.UNLABELLED).all() and (s.launch_points == 0).all()
    assert s[["x_F", "y_F", "xdot_F", "ydot_F", "beta1", "beta0"]].isna().all().all()
    period = 1 / collect.CollectParams().camera_hz  # a delay lies inside one frame period
    assert ((s.flip_delay >= 0) & (s.flip_delay < period)).all()
    t = tracks.to_pandas()
    assert set(t.shot_id) == set(s.shot_id) and (t.source == "truth_noise").all()
    for sid, g in t.groupby("shot_id"):
        flip = float(s.loc[s.shot_id == sid, "flip_time"].iloc[0])
        assert (g.phase == np.where(g.t >= flip, "after", "approach")).all()
        assert (g.phase == "after").sum() >= 10  # the launch is tracked after the flip
        assert np.all(np.diff(g.t) > 0)
    metrics = json.loads((root / collect.METRICS_PATH).read_text())
    assert metrics["counts"] == {
        "ramp_middle": {"train": 2, "validation": 1},
        "cradled": {"train": 2, "validation": 1},
    }
    assert metrics["dropped_frames"] == 0 and metrics["frames"] > 6 * 50
    assert metrics["latency_us"]["total_us"]["p99"] > 0


@pytest.mark.slow
def test_collect_is_deterministic_whatever_the_worker_count(tmp_path):
    *_, one = _run(tmp_path, "one", processes=1)
    *_, two = _run(tmp_path, "two", processes=2)
    for path in (collect.SHOTS_PATH, collect.TRACKS_PATH):
        assert (one / path).read_bytes() == (two / path).read_bytes()


def test_collect_twice_gives_the_same_tables(tmp_path):
    _, s1, t1, _ = _run(tmp_path, "a", starts=["ramp_lower"])
    _, s2, t2, _ = _run(tmp_path, "b", starts=["ramp_lower"])
    # pandas' equals counts NaN == NaN (the unlabelled columns); pyarrow's does not
    assert s1.to_pandas().equals(s2.to_pandas()) and t1.to_pandas().equals(t2.to_pandas())
    _, s3, _, _ = _run(tmp_path, "c", starts=["ramp_lower"], seed=4)
    assert not s3.to_pandas().equals(s1.to_pandas())


def test_sweep_spreads_the_shots_along_the_flipper():
    p = collect.CollectParams(train_shots=20, validation_shots=10, starts=["ramp_upper"])
    tasks = collect.make_tasks(p)
    train = sorted(t.target_m for t in tasks if t.split == "train")
    assert len(train) == 20 and train[0] < 0.0035 and train[-1] > 0.0665
    assert max(np.diff(train)) < 2 * 0.07 / 20


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"starts": ["ramp_top"]}, "collect.starts"),
        ({"sweep_m": [0.05, 0.01]}, "high > low"),
        ({"perception": "oracle"}, "collect.perception"),
        ({"unknown_key": 1}, "collect.unknown_key"),
    ],
)
def test_bad_params_are_refused_with_the_key(tmp_path, capsys, bad, match):
    rc = collect.main(["--params", str(_params(tmp_path, **bad)), "--root", str(tmp_path)])
    assert rc == 2 and match in capsys.readouterr().err
