"""The collect stage with tiny params: schema, phases, counts, determinism, bad params."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.shots.schema import SHOTS, TRACKS
from rig.recorder import MCAP_NAME, SUMMARY_NAME, read_recording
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
    # The recordings' track rows too (their MCAP files carry wall-clock latencies).
    for sid in range(6):
        a = read_recording(one / collect.RECORDINGS_PATH / str(sid)).tracks()
        b = read_recording(two / collect.RECORDINGS_PATH / str(sid)).tracks()
        assert a.equals(b)


def test_collect_records_each_shot_with_the_rig_recorder(tmp_path):
    m, shots, tracks, root = _run(tmp_path, "a")
    rec_dir = root / collect.RECORDINGS_PATH
    assert sorted(int(d.name) for d in rec_dir.iterdir()) == list(range(6))
    assert not rec_dir.with_name(rec_dir.name + ".partial").exists()
    metrics = json.loads((root / collect.METRICS_PATH).read_text())
    assert metrics["recordings"] == m["recordings"] == 6
    assert 0 < metrics["recordings_mb"] < 6 * 0.2  # truth-only frames: no images, small
    s, t = shots.to_pandas(), tracks.to_pandas()
    frames = 0
    for sid in range(6):
        folder = rec_dir / str(sid)
        assert (folder / MCAP_NAME).exists() and (folder / SUMMARY_NAME).exists()
        rec = read_recording(folder)
        summary = rec.summary
        assert summary["error"] is None and summary["dropped"] == {}
        assert summary["images_skipped"] == 0 and "/camera/image" not in summary["written"]
        got = list(rec.frames())
        assert not rec.truncated and all(f.image.size == 0 for f in got)
        assert summary["frames"] == len(got)
        frames += len(got)
        assert rec.info["shot_id"] == str(sid)
        assert rec.info["seed"] == str(int(s.loc[s.shot_id == sid, "seed"].iloc[0]))
        rows = rec.tracks().to_pandas()
        assert len(rows) == len(got) and (rows.shot == sid).all()
        assert list(rows.counter) == [f.counter for f in got]
        found = rows[rows.detected]
        mine = t[t.shot_id == sid]
        assert len(found) == len(mine) > 10
        np.testing.assert_array_equal(found.x.to_numpy(), mine.x.to_numpy())
        np.testing.assert_array_equal(found.y.to_numpy(), mine.y.to_numpy())
        np.testing.assert_allclose(found.t_ns.to_numpy() / 1e9, mine.t.to_numpy(), atol=1e-9)
        fires = [m for m in rec.messages({"/actuator/command"}) if m.data["kind"] == "fire"]
        assert len(fires) == 1
    assert frames == metrics["frames"]


def test_record_false_writes_no_recordings_and_a_stale_folder_goes(tmp_path):
    root = tmp_path / "a"
    stale = root / collect.RECORDINGS_PATH / "99"
    stale.mkdir(parents=True)
    (stale / MCAP_NAME).write_bytes(b"old")
    m, s1, t1, _ = _run(tmp_path, "a", record=False, starts=["cradled"])
    rec_dir = root / collect.RECORDINGS_PATH
    assert rec_dir.is_dir() and list(rec_dir.iterdir()) == []  # the dvc out exists, empty
    assert m["recordings"] == 0 and m["recordings_mb"] == 0
    _, s2, t2, _ = _run(tmp_path, "b", record=True, starts=["cradled"])
    assert s1.to_pandas().equals(s2.to_pandas()) and t1.to_pandas().equals(t2.to_pandas())


def test_only_the_kept_attempt_is_recorded(tmp_path):
    # Aimed beyond the bat: the flip never fires, every attempt runs, the last one is kept.
    over = {"starts": ["cradled"], "max_attempts": 2, "sweep_m": [0.5, 0.6], "timeout_s": 1.0}
    m, shots, _, root = _run(tmp_path, "a", train_shots=1, validation_shots=1, **over)
    assert m["retried_shots"] == 2 and m["recordings"] == 2
    s = shots.to_pandas()
    for sid in (0, 1):
        rec = read_recording(root / collect.RECORDINGS_PATH / str(sid))
        assert rec.summary["frames"] == len(list(rec.frames())) > 0
        assert rec.info["attempt"] == "1"
        assert rec.info["seed"] == str(int(s.loc[s.shot_id == sid, "seed"].iloc[0]))
        assert not list(rec.messages({"/actuator/command"}))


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


# Half the stage's camera in each direction (the full one takes tens of seconds to build); a
# quarter would leave the ball under 2 px in radius, too small for the tracker's steps.
SMALL_CAMERA = {"width": 1024, "height": 570, "overhead": {"in_per_px": 0.038, "distance_m": 0.9}}


def test_the_tracker_path_flips_and_is_recorded(tmp_path):
    """perception: tracker end to end on a small camera: the background stage's model, the
    rendered frames through the tracker, every shot flipped, every 2nd image recorded."""
    from rig.commands.shots import MAPPING_NAME
    from stages import background

    root = tmp_path / "a"
    path = tmp_path / "params.yaml"
    col = {
        **TINY,
        "perception": "tracker",
        "starts": ["ramp_middle"],
        "train_shots": 1,
        "validation_shots": 1,
        "record_image_every": 2,
    }
    path.write_text(
        yaml.safe_dump(
            {"collect": col, "camera": SMALL_CAMERA, "background": {"seed": 4, "frames": 8}}
        )
    )
    with pytest.raises(ValueError, match="background stage"):
        collect.run(path, root, progress=False)  # no background model yet
    assert background.main(["--params", str(path), "--root", str(root)]) == 0
    m = collect.run(path, root, progress=False)
    assert m["recordings"] == 2 and m["dropped_frames"] == 0 and sum(m["no_flip"].values()) == 0
    s = pq.read_table(root / collect.SHOTS_PATH).to_pandas()
    t = pq.read_table(root / collect.TRACKS_PATH).to_pandas()
    assert (t.source == "tracker").all()
    for sid in (0, 1):
        folder = root / collect.RECORDINGS_PATH / str(sid)
        rec = read_recording(folder)
        got = list(rec.frames())
        assert rec.summary["frames"] == len(got)
        assert rec.summary["written"]["/camera/image"] == (len(got) + 1) // 2
        shapes = [f.image.shape[:2] for f in got]
        assert shapes[::2] == [(570, 1024)] * len(shapes[::2])
        assert (folder / MAPPING_NAME).exists()
        found = rec.tracks().to_pandas().query("detected")
        np.testing.assert_array_equal(found.x.to_numpy(), t[t.shot_id == sid].x.to_numpy())
        # the tracked launch: frames after the flip, measured by the tracker
        flip = float(s.loc[s.shot_id == sid, "flip_time"].iloc[0])
        assert (t[(t.shot_id == sid)].t > flip).sum() >= 5


def test_the_tracker_path_is_corrected_for_the_rim_bias_as_the_tracking_stage(tmp_path):
    """perception: tracker is our tracker as the tracking stage measures it: with the chrome
    rim's offset measured on its own camera and taken off (tracking.rim_bias)."""
    import json

    from rig.perception import build_tracker_path
    from stages._machine import tracker_machine
    from stages.background import MODEL_PATH

    (tmp_path / MODEL_PATH).parent.mkdir(parents=True)
    (tmp_path / MODEL_PATH).write_bytes(b"")  # only its presence is checked here
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"tracking": {"rim_bias": {"samples": 200, "seed": 5}}}))
    machine = json.loads(tracker_machine(path, tmp_path))
    assert machine["rim_bias"] == {"samples": 200, "seed": 5, "max_speed_mps": 4.0}
    path.write_text(yaml.safe_dump({"tracking": {"rim_bias": {"correct": False}}}))
    assert "rim_bias" not in json.loads(tracker_machine(path, tmp_path))
    _, perception = build_tracker_path(
        "default",
        50.0,
        camera=SMALL_CAMERA,
        empty_frames=8,
        gi_compensation=True,
        rim_bias={"samples": 100, "seed": 5},
    )
    assert perception.tracker.rim_bias is not None and perception.tracker.rim_bias.coef != (0, 0)
