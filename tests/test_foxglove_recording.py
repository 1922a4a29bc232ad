"""Recordings that open in Foxglove: every message of a recording validates against the
official Foxglove JSON schemas (tests/data/foxglove-schemas/, from the npm package
@foxglove/schemas) and the recorder registers exactly those schemas; the scene, the camera's
calibration and pose say what they should; log times are Unix time; and the collect stage's
per-shot recordings are byte-identical from run to run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline.camera.frame import Frame, FrameTruth
from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.model import CameraModel
from pipeline.playfield import load_playfield
from rig import schemas
from rig.recorder import (
    MCAP_NAME,
    REPRODUCIBLE_START_NS,
    FrameEntry,
    Recorder,
    RecorderParams,
    read_recording,
)

ROOT = Path(__file__).resolve().parent.parent
OFFICIAL = Path(__file__).resolve().parent / "data" / "foxglove-schemas"
PERIOD_NS = 20_000_000  # 50 fps
FOXGLOVE_TOPICS = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/playfield/table": "foxglove.SceneUpdate",
    "/playfield/scene": "foxglove.SceneUpdate",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransform",
    "/log": "foxglove.Log",
}


def _read(path: Path):
    """A recording read once through (which fills its ``info``, the metadata record)."""
    rec = read_recording(path)
    for _ in rec.messages({"/rig/stats"}):
        pass
    return rec


def _official(name: str) -> dict:
    return json.loads((OFFICIAL / f"{name}.json").read_text())


def _validator(schema: dict):
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return cls(schema)


def validate_recording(mcap: Path) -> Counter:
    """Validate every message of ``mcap`` against its channel's schema, and each Foxglove
    channel's schema against the official one; returns the messages per topic."""
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        validators = {}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            registered = json.loads(schema.data)
            expected = FOXGLOVE_TOPICS.get(channel.topic)
            if expected is not None:
                assert schema.name == expected
                assert registered == _official(expected), f"{channel.topic}: not the official"
            validators[channel.id] = (channel.topic, _validator(registered))
        counts: Counter = Counter()
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topic, validator = validators[channel.id]
            payload = json.loads(message.data)
            errors = sorted(validator.iter_errors(payload), key=lambda e: list(e.path))
            assert not errors, f"{topic} message {message.sequence}: {errors[0].message}"
            if expected_official := FOXGLOVE_TOPICS.get(topic):
                # And against the vendored file itself, not only the copy in the recording.
                _official_validator(expected_official).validate(payload)
            counts[topic] += 1
    assert counts, f"{mcap}: no message"
    return counts


_OFFICIAL_VALIDATORS: dict = {}


def _official_validator(name: str):
    if name not in _OFFICIAL_VALIDATORS:
        _OFFICIAL_VALIDATORS[name] = _validator(_official(name))
    return _OFFICIAL_VALIDATORS[name]


def test_the_vendored_schemas_are_the_ones_the_recorder_registers():
    vendored = sorted(p.name for p in OFFICIAL.glob("*.json"))
    assert vendored == sorted(f"{n}.json" for n in set(FOXGLOVE_TOPICS.values()))
    assert (OFFICIAL / "LICENSE").read_text().startswith("MIT License")
    for topic, name in FOXGLOVE_TOPICS.items():
        assert schemas.TOPICS[topic] == _official(name), topic
        _validator(_official(name))  # each a valid JSON Schema


def _camera() -> CameraModel:
    """A camera 0.9 m above the middle of the default table, looking straight down, its
    image's x along the playfield's x (a playfield up the image)."""
    k = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    rot = np.diag([1.0, -1.0, -1.0])  # camera x = x, y = -y (image down), z = -z (down)
    centre = np.array([0.1, 0.35, 0.9])
    rvec, _ = cv2.Rodrigues(rot)
    return CameraModel(640, 480, k, [-0.1, 0.02, 0.001, -0.001, 0.0], rvec=rvec, tvec=-rot @ centre)


def _entry(i: int, rng) -> FrameEntry:
    xy = (0.05 + 0.002 * i, 0.3 - 0.01 * i)
    truth = FrameTruth(
        ball_visible=True,
        ball_xy=(xy[0] + 1e-4, xy[1]),
        ball_uv=(100.0 + i, 200.0),
        ball_velocity=(0.1, -0.5),
        flippers_up={"left": i >= 5, "right": False},
        flipper_angles={"left": math.radians(-31 + 10 * i), "right": math.radians(211)},
    )
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    loop = {"dropped": int(i == 3), "capture_us": 5.0, "track_us": 100.0, "estimate_us": 3.0,
            "decide_us": 40.0, "send_us": 1.0, "total_us": 149.0, "stale": ""}  # fmt: skip
    return FrameEntry(
        Frame(image, 1_000 + i * PERIOD_NS, i, truth),
        uv=(100.0 + i, 200.0) if i != 2 else None,
        xy=xy if i != 2 else None,
        state=np.array([xy[0], 0.1, 0.0, xy[1], -0.5, -1.0]),
        flippers_up=dict(truth.flippers_up),
        flipper_angles=dict(truth.flipper_angles),
        shot=0,
        loop=loop,
    )


@pytest.fixture(scope="module")
def playfield():
    return load_playfield("default")


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory, playfield):
    """Every topic written through the recorder's API: frames with images, the scene, the
    camera (its mapping), decisions, commands, acks and log lines."""
    path = tmp_path_factory.mktemp("fox") / "rec"
    rng = np.random.default_rng(0)
    mapping = PlayfieldMapping.from_pose(_camera())
    before = time.time_ns()
    with Recorder(path, RecorderParams(image_every=2), {"camera": "test"}, playfield, mapping) as r:
        r.log(None, "session starts", "INFO", "test")
        for i in range(8):
            r.record_frame(_entry(i, rng))
            if i == 4:
                t = 1_000 + i * PERIOD_NS

                class Dec:
                    fire, output, delay_s, hold_s, latency_us, reason = (
                        True, "left", 0.004, 0.3, 55.0, "on_target",
                    )  # fmt: skip

                r.record_decision(t, i, Dec)
                r.record_command(t, "fire", "left", i + 1, 0.004, 0.3, seq=7)
                r.record_ack(t, True, seq=7, mcu_time=1.5, frame=i + 1)
                r.log(t, "fired", "WARNING", "test")
    return path, mapping, before


def test_every_message_of_a_recording_validates(synthetic):
    path, _, _ = synthetic
    counts = validate_recording(path / MCAP_NAME)
    assert counts["/ball"] == counts["/playfield/scene"] == 8
    assert counts["/camera/image"] == 4 and counts["/camera/annotations"] == 3  # frame 2: no ball
    assert counts["/playfield/table"] == counts["/camera/calibration"] == counts["/tf"] == 1
    assert counts["/log"] == 2 and counts["/actuator/ack"] == 1 and counts["/rig/stats"] == 1


def test_log_times_are_unix_time_and_the_camera_time_stays_in_the_payloads(synthetic):
    path, _, before = synthetic
    rec = _read(path)
    start = int(rec.info["start_time_ns"])
    assert before <= start <= time.time_ns() and rec.info["clock"] == "wall"
    assert "created_unix_ns" not in rec.info
    balls = list(rec.messages({"/ball"}))
    # Frame 0 at the recorder's start, the camera clock running on from there.
    assert [m.t_ns - start for m in balls] == [i * PERIOD_NS for i in range(8)]
    assert [m.data["t_ns"] for m in balls] == [1_000 + i * PERIOD_NS for i in range(8)]
    assert rec.summary["log_offset_ns"] == start - 1_000
    assert [f.t_ns for f in rec.frames()] == [1_000 + i * PERIOD_NS for i in range(8)]
    # Foxglove's own stamps are the log times.
    for m in rec.messages({"/camera/image", "/log", "/playfield/scene"}):
        stamp = m.data["timestamp"] if "timestamp" in m.data else m.data["entities"][0]["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nsec"] == m.t_ns
    first_log = next(iter(rec.messages({"/log"})))
    assert first_log.t_ns == start and first_log.data["message"] == "session starts"
    # The latencies a live session measures are kept.
    assert next(iter(rec.messages({"/rig/loop"}))).data["track_us"] == 100.0


def _rotate(q: dict, v) -> np.ndarray:
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return rot @ np.asarray(v, dtype=float)


def project(calibration: dict, transform: dict, xy) -> np.ndarray:
    """Playfield points to distorted pixels from the two messages alone, as Foxglove does."""
    assert (transform["parent_frame_id"], transform["child_frame_id"]) == ("playfield", "camera")
    q, c = transform["rotation"], transform["translation"]
    cam_to_pf = np.column_stack([_rotate(q, e) for e in np.eye(3)])
    pts = np.column_stack([np.asarray(xy, float), np.zeros(len(xy))])
    in_cam = (pts - [c["x"], c["y"], c["z"]]) @ cam_to_pf  # R^T (p - c), row-wise
    k = np.array(calibration["K"]).reshape(3, 3)
    d = np.array(calibration["D"])
    px, _ = cv2.projectPoints(in_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, d)
    return px.reshape(-1, 2)


def test_the_calibration_and_the_transform_place_the_camera(synthetic, playfield):
    path, mapping, _ = synthetic
    rec = read_recording(path)
    (cal,) = [m.data for m in rec.messages({"/camera/calibration"})]
    (tf,) = [m.data for m in rec.messages({"/tf"})]
    model = mapping.camera
    assert (cal["width"], cal["height"], cal["frame_id"]) == (640, 480, "camera")
    assert cal["distortion_model"] == "plumb_bob" and cal["D"] == [-0.1, 0.02, 0.001, -0.001, 0]
    assert cal["K"] == model.camera_matrix.ravel().tolist() and cal["P"][3] == 0
    c = tf["translation"]
    np.testing.assert_allclose([c["x"], c["y"], c["z"]], [0.1, 0.35, 0.9], atol=1e-9)
    xy = np.array([t.center for t in playfield.targets.values()] + [(0.0, 0.0), (0.15, 0.0)])
    np.testing.assert_allclose(project(cal, tf, xy), mapping.to_pixels(xy), atol=1e-6)
    # The image frame is the calibration's.
    assert {m.data["frame_id"] for m in rec.messages({"/camera/image"})} == {"camera"}


def test_the_scene_draws_the_table_the_ball_and_the_bats(synthetic, playfield):
    path, _, _ = synthetic
    rec = read_recording(path)
    (table,) = [m.data for m in rec.messages({"/playfield/table"})]
    ids = [e["id"] for e in table["entities"]]
    assert ids == ["playfield", *(f"target/{n}" for n in playfield.targets)]
    assert all(e["frame_id"] == "playfield" for e in table["entities"])
    board = table["entities"][0]
    walls = board["lines"][0]
    assert walls["type"] == 2  # a line list: every wall segment
    n_segments = sum(len(w.points) - 1 + (w.closed and len(w.points) > 2) for w in playfield.walls)
    assert len(walls["points"]) == 2 * n_segments
    assert len(board["cylinders"]) == len(playfield.bumpers)
    target = table["entities"][1]
    assert target["texts"][0]["text"] == "A"
    # The block's face looks where the target faces: its local y is the outward normal.
    normal = _rotate(target["cubes"][0]["pose"]["orientation"], [0, 1, 0])
    facing = math.radians(playfield.targets["A"].facing_deg)
    np.testing.assert_allclose(normal, [math.cos(facing), math.sin(facing), 0], atol=1e-5)

    scenes = [m.data for m in rec.messages({"/playfield/scene"})]
    balls = list(rec.messages({"/ball"}))
    radius = playfield.ball.radius
    for scene, ball in zip(scenes, balls, strict=True):
        entities = {e["id"]: e for e in scene["entities"]}
        assert set(entities) == {"ball", "ball/truth", "flippers"}
        spheres = entities["ball"]["spheres"]
        if ball.data["x"] is None:
            assert spheres == []  # not measured: nothing drawn
        else:
            p = spheres[0]["pose"]["position"]
            assert (p["x"], p["y"], p["z"]) == pytest.approx((ball.data["x"], ball.data["y"],
                                                              radius), abs=1e-6)  # fmt: skip
        # The left bat's axis runs along its angle, its wide end at the pivot.
        left, right = entities["flippers"]["cylinders"]
        angle = math.radians(-31 + 10 * ball.sequence)
        axis = _rotate(left["pose"]["orientation"], [0, 0, 1])
        np.testing.assert_allclose(axis, [math.cos(angle), math.sin(angle), 0], atol=1e-5)
        f = playfield.flippers["left"]
        pos = left["pose"]["position"]
        bottom = np.array([pos["x"], pos["y"]]) - axis[:2] * left["size"]["z"] / 2
        np.testing.assert_allclose(bottom, np.array(f.pivot) - axis[:2] * f.base_radius,
                                   atol=1e-5)  # fmt: skip
        assert left["top_scale"] == pytest.approx(f.tip_radius / f.base_radius, abs=1e-6)


def _collect_task(profile, start="ramp_middle"):
    from rig.session import CollectPlan, collect_tasks

    plan = CollectPlan(seed=7, starts=(start,), train_shots=1, validation_shots=0,
                       sweep_m=(0.0, 0.07))  # fmt: skip
    return collect_tasks(plan)[0]


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


def _record_twice(tmp_path, setup, task, image_every=0):
    """The shot recorded by two collect workers, each on a rig of its own (as two runs of
    the stage, each in its own processes)."""
    from rig.session import _rig, collect_worker

    outs = []
    for run in ("a", "b"):
        _rig.cache_clear()
        try:
            out = collect_worker(task, setup, tmp_path / run, image_every)
        finally:
            _rig.cache_clear()
        outs.append((tmp_path / run / str(task.shot_id), out))
    return outs


def test_the_stages_recordings_are_byte_identical_from_run_to_run(tmp_path, profile):
    """The collect stage's per-shot recording (truth-only frames, the default): recorded
    twice, the same bytes in every file, no wall-clock fact in it, and Foxglove's table."""
    from rig.session import SimSetup

    task = _collect_task(profile)
    (a, out), (b, _) = _record_twice(tmp_path, SimSetup.of(profile), task)
    assert math.isfinite(out["row"]["flip_time"])  # it fired
    files_a, files_b = _files(a), _files(b)
    assert set(files_a) == set(files_b) >= {MCAP_NAME, "summary.json"}
    assert [n for n in files_a if files_a[n] != files_b[n]] == []
    counts = validate_recording(a / MCAP_NAME)
    assert counts["/playfield/table"] == 1 and counts["/playfield/scene"] == counts["/ball"]
    assert counts["/camera/image"] == 0  # truth-only frames: nothing rendered
    rec = _read(a)
    assert rec.info["clock"] == "fixed" and rec.info["start_time_ns"] == str(REPRODUCIBLE_START_NS)
    assert "created_unix_ns" not in rec.info
    assert next(iter(rec.messages({"/ball"}))).t_ns == REPRODUCIBLE_START_NS
    loop = next(iter(rec.messages({"/rig/loop"}))).data
    assert not any(k.endswith("_us") for k in loop)  # measured latencies: wall clock, left out
    assert all("latency_us" not in m.data for m in rec.messages({"/control/decision"}))
    logs = [m.data["message"] for m in rec.messages({"/log"})]
    assert logs[0] == f"shot {task.shot_id}: frame 0"
    assert any(" fire left " in line for line in logs)
    assert logs[-1].startswith(f"shot {task.shot_id} (train, ramp_middle, attempt 0): flip at")
    summary = json.loads(files_a["summary.json"])
    assert summary["clock"] == "fixed" and summary["start_time_ns"] == REPRODUCIBLE_START_NS


def test_the_rendered_stage_recording_is_byte_identical_and_carries_its_camera(tmp_path, profile):
    """perception: tracker on a small synthetic camera (background fitted in the worker):
    the recording holds every 3rd image, the camera's calibration and pose, and its bytes
    are again the same from run to run."""
    from rig.perception import sim_camera_spec
    from rig.session import MAPPING_NAME, SimSetup

    tracked = profile.model_copy(
        update={"perception": profile.perception.model_copy(update={"kind": "tracker"})}
    )
    spec = sim_camera_spec(ROOT / "params.yaml", "", tracked, (512, 285))
    setup = SimSetup.of(tracked, camera=spec)
    task = _collect_task(profile, "cradled")
    (a, _), (b, _) = _record_twice(tmp_path, setup, task, image_every=3)
    files_a, files_b = _files(a), _files(b)
    assert set(files_a) == set(files_b) >= {MCAP_NAME, MAPPING_NAME}
    assert [n for n in files_a if files_a[n] != files_b[n]] == []
    counts = validate_recording(a / MCAP_NAME)
    assert counts["/camera/image"] == -(-counts["/ball"] // 3)
    assert counts["/camera/calibration"] == counts["/tf"] == 1
    rec = read_recording(a)
    (cal,) = [m.data for m in rec.messages({"/camera/calibration"})]
    (tf,) = [m.data for m in rec.messages({"/tf"})]
    assert (cal["width"], cal["height"]) == (512, 285)
    mapping = PlayfieldMapping.load(a / MAPPING_NAME)
    xy = np.array([[0.0, 0.0], [0.15, 0.0], [0.1, 0.5], [0.25, 0.42]])
    np.testing.assert_allclose(project(cal, tf, xy), mapping.to_pixels(xy), atol=1e-3)


def test_a_cli_session_recording_validates(tmp_path):
    """`rig collect --camera sim --record`: a wall-clock session of two shots, the
    session's own lines in its log."""
    rec = tmp_path / "rec"
    argv = [
        "collect",
        "--camera",
        "sim",
        "--actuator",
        "sim",
        "--starts",
        "ramp_middle",
        "--train-shots",
        "1",
        "--validation-shots",
        "1",
        "--record",
        str(rec),
        "--seed",
        "3",
    ]
    proc = subprocess.run([sys.executable, "-m", "rig.cli", *argv], capture_output=True,
                          text=True, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    counts = validate_recording(rec / MCAP_NAME)
    assert counts["/playfield/table"] == 1 and counts["/playfield/scene"] == counts["/ball"]
    recording = _read(rec)
    assert recording.info["clock"] == "wall"
    logs = [(m.data["name"], m.data["message"]) for m in recording.messages({"/log"})]
    printed = [line.strip() for line in proc.stdout.splitlines() if line.startswith("  shot")]
    assert len(printed) == 2 and [m for n, m in logs if n == "rig collect"] == printed
    times = [m.t_ns for m in recording.messages()]
    assert min(times) == int(recording.info["start_time_ns"])
