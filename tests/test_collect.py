"""The collect stage with tiny params: schema, phases, counts, determinism, bad params."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from shotdata import merged, write_params

from pipeline.shots.schema import SHOTS, TRACKS, UNLABELLED
from rig.recorder import MCAP_NAME, SUMMARY_NAME, read_recording
from rig.session import MAPPING_NAME, collect_tasks
from stages import collect

# Six shots that all run their launch out (end reason launch_over). Under the loop profile
# (its stiff Kalman filter times the sweep's flips), seed 3's six shots lose one ball down the
# drain and one out of view within 9 frames of the flip; over the stage's 800 shots such ends
# are as rare as with the generic filter before (49 of 800 against 54).
TINY = {
    "seed": 7,
    "train_shots": 2,
    "validation_shots": 1,
    "starts": ["ramp_middle", "cradled"],
    "processes": 1,
}


def _params(tmp_path, loop=None, **over):
    """The project's loop profile (with ``loop`` merged in) and TINY (with ``over``)."""
    # Another stage's section beside it: read by that stage only, ignored here.
    sections = {"collect": {**TINY, **over}, "pca": {"components": 3}}
    return write_params(tmp_path / "params.yaml", sections, loop)


def _run(tmp_path, name, processes=None, loop=None, **over):
    root = tmp_path / name
    m = collect.run(_params(tmp_path, loop, **over), root, processes=processes, progress=False)
    shots = pq.read_table(root / collect.SHOTS_PATH)
    tracks = pq.read_table(root / collect.TRACKS_PATH)
    return m, shots, tracks, root


def test_collect_writes_the_declared_tables(tmp_path, profile):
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
    assert (s["flags"] == UNLABELLED).all() and (s.launch_points == 0).all()
    assert s[["x_F", "y_F", "xdot_F", "ydot_F", "beta1", "beta0"]].isna().all().all()
    period = profile.period_s  # a delay lies inside one frame period
    assert ((s.flip_delay >= 0) & (s.flip_delay < period)).all()
    t = tracks.to_pandas()
    assert set(t.shot_id) == set(s.shot_id) and (t.source == "truth_noise").all()
    metrics = json.loads((root / collect.DETAILS_PATH).read_text())
    assert metrics["end_reasons"] == {"launch_over": 6}
    for sid, g in t.groupby("shot_id"):
        flip = float(s.loc[s.shot_id == sid, "flip_time"].iloc[0])
        assert (g.phase == np.where(g.t >= flip, "after", "approach")).all()
        assert (g.phase == "after").sum() >= 10  # the launch is tracked after the flip
        assert np.all(np.diff(g.t) > 0)
    assert metrics["counts"] == {
        "ramp_middle": {"train": 2, "validation": 1},
        "cradled": {"train": 2, "validation": 1},
    }
    assert metrics["dropped_frames"] == 0 and metrics["frames"] > 6 * 50
    assert metrics["camera_hz"] == profile.camera_hz and metrics["perception"] == "truth_noise"
    assert metrics["profile_digest"] == profile.digest() and metrics["source"] == "sim"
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
    metrics = json.loads((root / collect.DETAILS_PATH).read_text())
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


def test_only_the_kept_attempt_is_recorded(tmp_path, monkeypatch):
    # Aimed beyond the bat: the flip never fires, every attempt runs, the last one is kept.
    # The stage refuses such a plan up front (test_bad_inputs); let it through here.
    monkeypatch.setattr(collect, "check_sim_plan", lambda p, profile: None)
    over = {"starts": ["cradled"], "max_attempts": 2, "sweep_m": [0.5, 0.6]}
    loop = {"timeout_s": 1.0}
    m, shots, _, root = _run(tmp_path, "a", train_shots=1, validation_shots=1, loop=loop, **over)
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
    tasks = collect_tasks(p.plan())
    train = sorted(t.target_m for t in tasks if t.split == "train")
    assert len(train) == 20 and train[0] < 0.0035 and train[-1] > 0.0665
    assert max(np.diff(train)) < 2 * 0.07 / 20


@pytest.mark.parametrize(
    "bad, loop, match",
    [
        ({"starts": ["ramp_top"]}, None, "collect.starts"),
        ({"sweep_m": [0.05, 0.01]}, None, "LO < HI"),
        ({}, {"perception": {"kind": "oracle"}}, "loop.perception.kind"),
        ({}, {"camera_hz": 0}, "loop.camera_hz"),
        ({}, {"unknown_key": 1}, "loop.unknown_key"),
        ({"unknown_key": 1}, None, "collect.unknown_key"),
        ({"source": "sessions"}, None, "collect.sessions"),
    ],
)
def test_bad_params_are_refused_with_the_key(tmp_path, capsys, bad, loop, match):
    rc = collect.main(["--params", str(_params(tmp_path, loop, **bad)), "--root", str(tmp_path)])
    assert rc == 2 and match in capsys.readouterr().err


def test_the_loop_profile_is_required(tmp_path, capsys):
    (tmp_path / "params.yaml").write_text("collect: {train_shots: 1}\n")
    rc = collect.main(["--params", str(tmp_path / "params.yaml"), "--root", str(tmp_path)])
    assert rc == 2 and "section 'loop' is missing" in capsys.readouterr().err


# Half the stage's camera in each direction (the full one takes tens of seconds to build); a
# quarter would leave the ball under 2 px in radius, too small for the tracker's steps.
SMALL_CAMERA = {"width": 1024, "height": 570, "overhead": {"in_per_px": 0.038, "distance_m": 0.9}}


def _tracker_params(tmp_path, loop=None, **col) -> Path:
    """A params file of perception ``tracker`` on SMALL_CAMERA (8 empty background frames)."""
    sections = {
        "collect": {**TINY, **col},
        "camera": SMALL_CAMERA,
        "background": {"seed": 4, "frames": 8},
    }
    return write_params(
        tmp_path / "params.yaml", sections, merged({"perception": {"kind": "tracker"}}, loop or {})
    )


def test_the_tracker_path_flips_and_is_recorded(tmp_path, profile):
    """perception: tracker end to end on a small camera: the background stage's model, the
    rendered frames through the tracker, every shot flipped, every 2nd image recorded."""
    from pipeline.profile import load_profile
    from stages import background

    root = tmp_path / "a"
    col = {"starts": ["ramp_middle"], "train_shots": 1, "validation_shots": 1}
    path = _tracker_params(tmp_path, record_image_every=2, **col)
    with pytest.raises(ValueError, match="background stage"):
        collect.run(path, root, progress=False)  # no background model yet
    assert background.main(["--params", str(path), "--root", str(root)]) == 0
    m = collect.run(path, root, progress=False)
    assert m["recordings"] == 2 and m["dropped_frames"] == 0 and sum(m["no_flip"].values()) == 0
    assert m["perception"] == "tracker" and m["profile_digest"] == load_profile(path).digest()
    # The tracker found the ball in (nearly) every frame it was in view.
    assert m["detection"] >= profile.perception.min_detection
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
    rim's offset measured on its own camera and taken off (loop.perception.rim_bias), behind
    the GI compensation the background model was fitted with."""
    from pipeline.profile import load_profile
    from pipeline.vision.illumination import GainCompensated
    from rig.perception import sim_tracker_path
    from stages import background

    rim = {"samples": 100, "seed": 5}
    path = _tracker_params(tmp_path, {"perception": {"rim_bias": rim}})
    prof = load_profile(path)
    assert background.main(["--params", str(path), "--root", str(tmp_path)]) == 0
    setup = collect.sim_setup(path, tmp_path, prof)
    # What every worker builds its path from: the profile of params.yaml, the small camera
    # and the background stage's model.
    assert setup.profile == prof
    assert setup.profile.perception.rim_bias.measure_kwargs() == {
        "samples": 100, "seed": 5, "max_speed_mps": 4.0,
    }  # fmt: skip
    assert setup.camera.background == str(tmp_path / background.MODEL_PATH)
    assert setup.camera.seed == 4 and json.loads(setup.camera.camera)["width"] == 1024
    renderer, perception = sim_tracker_path(setup.camera, prof)
    assert (renderer.model.image_width, renderer.model.image_height) == (1024, 570)
    tracker = perception.tracker
    assert tracker.rim_bias is not None and tracker.rim_bias.coef != (0, 0)
    assert isinstance(tracker.model, GainCompensated)
    # correct: false measures nothing and leaves the centres as the tracker finds them.
    off = prof.model_copy(
        update={"perception": prof.perception.model_copy(
            update={"rim_bias": prof.perception.rim_bias.model_copy(update={"correct": False})}
        )}
    )  # fmt: skip
    _, plain = sim_tracker_path(setup.camera, off)
    assert plain.tracker.rim_bias is None
