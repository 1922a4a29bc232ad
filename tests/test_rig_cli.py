"""The ``rig`` command line: every command listed, status, collect/control/infer/replay on the
simulator through the real loop, the background and calibration captures."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from rig.actuators.base import Actuator
from rig.cli import main
from rig.recorder import read_recording

ROOT = Path(__file__).resolve().parent.parent
# OpenCV's tutorial photos, vendored (their README.md gives source and licence)
PHOTOS = ROOT / "tests" / "data" / "charuco-opencv-tutorial"
COMMANDS = ("play", "calibrate", "background", "collect", "control", "infer", "replay", "status")


def test_help_lists_every_command():
    out = subprocess.run(
        [sys.executable, "-m", "rig.cli", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    ).stdout
    listed = [line.split()[0] for line in out.splitlines() if line.startswith("    ")]
    assert set(COMMANDS) <= set(listed)
    for command in COMMANDS:
        sub = subprocess.run(
            [sys.executable, "-m", "rig.cli", command, "--help"], capture_output=True, cwd=ROOT
        )
        assert sub.returncode == 0, command


def test_status_of_the_sim_actuator(capsys):
    assert main(["status", "--actuator", "sim", "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["backend"] == "sim" and status["tick_s"] == 0.5e-6
    assert status["fired"] == 0 and set(status["max_hold_s"]) == {"left", "right", "start"}
    assert main(["status"]) == 0
    assert "backend" in capsys.readouterr().out


def test_unknown_actuator_is_a_clear_error(capsys):
    assert main(["status", "--actuator", "usb"]) == 1
    err = capsys.readouterr().err
    assert "unknown actuator 'usb'" in err and "serial:PORT" in err


@pytest.fixture(scope="module")
def bundle(tmp_path_factory, profile) -> Path:
    """A controller bundle under the project's loop profile whose predictor's launch line
    crosses target A when the ball is mid-bat (fitted here on synthetic data: no trained
    model is needed to test the wiring)."""
    from pipeline.models.bundle import ControllerBundle, playfield_digest
    from pipeline.models.polynomial import PolynomialPredictor, player_state
    from pipeline.playfield import load_playfield

    pf = load_playfield("default")
    xt, _ = pf.targets["A"].center
    rng = np.random.default_rng(0)
    Z = np.column_stack([rng.uniform(0, 0.08, 200), rng.uniform(-0.05, 0.02, 200)])
    Z = np.column_stack([Z, rng.uniform(-0.5, 0.5, (200, 2))])
    s = player_state(Z, -31.0)[:, 0]
    Y = np.column_stack([np.zeros(200), xt - 2.0 * (s - 0.035)])  # x = beta0: vertical lines
    model = PolynomialPredictor(degree=1).fit(Z, Y)
    path = tmp_path_factory.mktemp("bundle") / "tpe.npz"
    ControllerBundle("tpe", model, profile, "default", playfield_digest(pf)).save(path)
    return path


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """Two collected shots (one per split), recorded (truth-only simulated frames)."""
    folder = tmp_path_factory.mktemp("collect")
    rec = folder / "rec"
    argv = ["collect", "--camera", "sim", "--actuator", "sim", "--starts", "ramp_middle"]
    argv += ["--train-shots", "1", "--validation-shots", "1"]
    proc = subprocess.run(
        [sys.executable, "-m", "rig.cli", *argv, "--record", str(rec), "--seed", "3"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    return rec, proc.stdout


def test_collect_records_shots_commands_and_tracks(session, profile):
    from pipeline.shots.sessions import read_collect_sessions

    rec, out = session
    assert "rig collect: 2 shots, 2 flipped" in out
    # The session's own tables, in the form the collect stage reads.
    shots, session_tracks, _ = read_collect_sessions([rec], profile)
    rows = shots.to_pylist()
    assert [(r["shot_id"], r["split"], r["start"]) for r in rows] == [
        (0, "train", "ramp_middle"),
        (1, "validation", "ramp_middle"),
    ]
    assert all(np.isfinite(r["flip_time"]) for r in rows)
    assert set(session_tracks.column("shot_id").to_pylist()) == {0, 1}
    recording = read_recording(rec)
    topics = Counter(m.topic for m in recording.messages())
    frames = topics["/ball"]
    assert frames > 100 and topics["/sim/truth"] == frames and topics["/rig/loop"] == frames
    assert topics["/actuator/command"] == 2 and topics["/actuator/ack"] == 2
    acks = [m.data for m in recording.messages({"/actuator/ack"})]
    assert all(a["ok"] for a in acks)
    tracks = recording.tracks().to_pandas()
    assert len(tracks) == frames and set(tracks["shot"]) == {0, 1}
    assert recording.summary["dropped"] == {}
    # Each shot is a new game whose clock restarts; the log time still only runs forward.
    times = [m.t_ns for m in recording.messages({"/ball"})]
    assert times == sorted(times)
    latency = next(iter(recording.messages({"/rig/loop"}))).data
    assert {"capture_us", "track_us", "estimate_us", "decide_us", "send_us"} <= set(latency)


class RaisingActuator(Actuator):
    """Fails the test on any call: an inference run must never reach an actuator."""

    made = 0

    def __init__(self, *args, **kwargs):
        type(self).made += 1
        raise AssertionError("rig infer created an actuator")

    def fire(self, *a, **k):
        raise AssertionError("fire")

    def press(self, *a, **k):
        raise AssertionError("press")

    def release(self, *a, **k):
        raise AssertionError("release")

    def cancel(self, *a, **k):
        raise AssertionError("cancel")

    def close(self):
        raise AssertionError("close")


def test_infer_on_a_recording_never_actuates(session, bundle, tmp_path, monkeypatch, capsys):
    import rig.actuators.sim
    import rig.commands.common

    # Every way the command could get an actuator now fails the test.
    monkeypatch.setattr(rig.commands.common, "open_actuator", RaisingActuator)
    monkeypatch.setattr(rig.actuators.sim, "SimActuator", RaisingActuator)
    rec, _ = session
    dry = tmp_path / "dry"
    argv = ["infer", "--camera", f"file:{rec}", "--controller", "sweep", "--record", str(dry)]
    assert main([*argv, "--predictor", str(bundle)]) == 0
    out = capsys.readouterr().out
    assert "nothing actuated" in out
    assert RaisingActuator.made == 0
    decisions = [m.data for m in read_recording(dry).messages({"/control/decision"})]
    assert any(d["fire"] for d in decisions)  # it decided to fire ...
    commands = list(read_recording(dry).messages({"/actuator/command", "/actuator/ack"}))
    assert commands == []  # ... and sent nothing


def test_replay_writes_tracks(session, tmp_path, capsys):
    rec, _ = session
    out = tmp_path / "tracks.parquet"
    assert main(["replay", str(rec), "--out", str(out), "--perception", "truth_noise"]) == 0
    assert "-> " in capsys.readouterr().out
    tracks = pq.read_table(out).to_pandas()
    truth = [m.data for m in read_recording(rec).messages({"/sim/truth"})]
    assert len(tracks) == len(truth)
    assert set(tracks["shot"]) == {0, 1}  # the two shots' streams told apart
    seen = [t["ball_xy"] is not None and t["ball_visible"] for t in truth]
    assert tracks["detected"].tolist() == seen
    xy = np.array([t["ball_xy"] for t, s in zip(truth, seen, strict=True) if s])
    found = tracks[tracks["detected"]]
    err = np.hypot(found["x"] - xy[:, 0], found["y"] - xy[:, 1])
    assert err.max() < 0.01  # truth + 0.5 mm noise
    assert found["kx"].notna().all()  # and the Kalman state


def test_control_reports_aim_errors(bundle, capsys):
    argv = ["control", "--shots", "2", "--target", "A", "--seed", "5"]
    assert main([*argv, "--predictor", str(bundle)]) == 0
    out = capsys.readouterr().out
    assert "rig control: target A, 2 shots, 2 fired" in out
    assert out.count(", e_d ") == 2 and "over 2 scored" in out
    # Control aims with the MPC; the sweep controller is collection's.
    assert main([*argv, "--predictor", str(bundle), "--controller", "sweep"]) == 1
    assert "--controller mpc" in capsys.readouterr().err


def test_control_defaults_to_the_train_stages_bundle(bundle, tmp_path, monkeypatch, capsys):
    import shutil

    monkeypatch.chdir(tmp_path)  # no datasets/models/mlp.npz here
    assert main(["control", "--shots", "1", "--target", "A"]) == 1
    err = capsys.readouterr().err
    assert "--predictor datasets/models/mlp.npz: no such controller bundle" in err
    assert "dvc repro train" in err
    (tmp_path / "datasets" / "models").mkdir(parents=True)
    shutil.copy(bundle, tmp_path / "datasets" / "models" / "mlp.npz")
    assert main(["control", "--shots", "1", "--target", "A"]) == 0
    assert "rig control: target A, 1 shots, 1 fired" in capsys.readouterr().out
    assert main(["control", "--shots", "1", "--target", "Z"]) == 1
    assert "--target Z" in capsys.readouterr().err


def test_control_refuses_what_contradicts_the_bundle(bundle, tmp_path, capsys):
    from pipeline.models.polynomial import PolynomialPredictor

    argv = ["control", "--shots", "1", "--target", "A"]
    # A camera rate other than the one its shots were taken at.
    assert main([*argv, "--predictor", str(bundle), "--fps", "118"]) == 1
    err = capsys.readouterr().err
    assert "--fps 118 contradicts the loop's camera rate 50 Hz" in err
    # Another table than the one it was trained on.
    assert main([*argv, "--predictor", str(bundle), "--playfield", "wide_body"]) == 1
    assert "trained on playfield 'default'" in capsys.readouterr().err
    # A bare predictor carries no loop profile: it is no controller bundle.
    bare = tmp_path / "bare.npz"
    Z = np.random.default_rng(1).normal(size=(20, 4))
    PolynomialPredictor(degree=1).fit(Z, Z[:, :2]).save(bare)
    assert main([*argv, "--predictor", str(bare)]) == 1
    assert "not a controller bundle" in capsys.readouterr().err
    # An old pickle is refused without being unpickled.
    old = tmp_path / "old.pkl"
    old.write_bytes(b"\x80\x04K\x01.")
    assert main([*argv, "--predictor", str(old)]) == 1
    assert f"--predictor {old}" in capsys.readouterr().err


def test_background_from_a_file_camera(tmp_path, capsys):
    from pipeline.vision.background import GMMBackground, load_background

    rng = np.random.default_rng(0)
    frames = tmp_path / "empty"
    frames.mkdir()
    base = rng.integers(40, 200, (24, 32, 3))
    for k in range(12):
        img = np.clip(base + rng.normal(0, 2, base.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(frames / f"{k:02d}.png"), img)
    out = tmp_path / "bg.npz"
    argv = ["background", "--camera", f"file:{frames}", "--frames", "10", "--out", str(out)]
    assert main(argv) == 0
    # The loop profile compensates GI: the model is fitted on GI-normalised frames.
    assert "gmm model of 10 GI-normalised frames 32x24" in capsys.readouterr().out
    model = load_background(out)
    assert isinstance(model, GMMBackground) and model.gi_normalised
    assert np.abs(model.mean - base).max() < 6
    assert main([*argv[:-2], "--frames", "50", "--out", str(tmp_path / "x.npz")]) == 1
    assert "ended after 12 of 50 frames" in capsys.readouterr().err
    assert main(["background", "--camera", "sim", "--frames", "2", "--out", str(out)]) == 1
    assert "no pixels" in capsys.readouterr().err


def test_calibrate_capture_from_a_camera(tmp_path, capsys):
    stream = tmp_path / "stream"
    stream.mkdir()
    blank = np.full((480, 640, 3), 255, np.uint8)
    names = ["img_00", None, "img_01", "img_02", None, "img_03"]
    for k, name in enumerate(names):
        img = blank if name is None else cv2.imread(str(PHOTOS / f"{name}.jpg"))
        cv2.imwrite(str(stream / f"{k}.png"), img)
    views = tmp_path / "views"
    argv = ["calibrate", "--capture", "--camera", f"file:{stream}", "--images", str(views)]
    argv += ["--views", "4", "--every", "1", "--out", str(tmp_path / "camera.yaml")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "captured 4 views" in out
    assert len(list(views.glob("*.png"))) == 4
    rms = float(out.split("RMS ")[-1].split()[0])
    assert rms < 0.3  # OpenCV's own result on these photos is 0.18 px
    assert main(argv) == 1  # the folder now holds views: never mixed with a new capture
    assert "already holds images" in capsys.readouterr().err


def _default_sigint():
    # A shell that starts pytest in the background ignores SIGINT, and children inherit
    # that; Python then installs no KeyboardInterrupt handler. Ctrl-C at a terminal is the
    # default disposition: give the child that.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_during_collect_flushes_the_recording(tmp_path):
    rec = tmp_path / "rec"
    argv = ["collect", "--train-shots", "500", "--record", str(rec)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", *argv],
        preexec_fn=_default_sigint,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    first = proc.stdout.readline()
    assert first.startswith("  shot   0"), proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # One line, no traceback (the signal cases of tests/test_bad_inputs.py say more).
    assert proc.returncode == 130 and "Traceback" not in err
    assert err.strip().startswith("rig collect: stopped by SIGINT (Ctrl-C); recorded ")
    recording = read_recording(rec)
    summary = recording.summary
    assert summary is not None and summary["frames"] > 0  # closed: flushed, not cut off
    assert len(list(recording.messages({"/ball"}))) == summary["frames"]
    assert not recording.truncated
    # The session's own tables keep every finished shot; it says it was not closed.
    from pipeline.shots.sessions import read_session_info

    assert pq.read_table(rec / "shots.parquet").num_rows >= 1
    assert read_session_info(rec)["complete"] is False


def test_infer_live_on_the_simulator_decides_but_never_flips(bundle, capsys):
    argv = ["infer", "--camera", "sim", "--controller", "sweep", "--shots", "1", "--seed", "2"]
    assert main([*argv, "--predictor", str(bundle)]) == 0
    out = capsys.readouterr().out
    assert "1 fire decisions, 0 flips, nothing actuated" in out


def test_replay_through_the_tracker(tmp_path, capsys):
    """A recording of drawn frames (a textured table, a white ball rolling down towards the
    left flipper) replayed through the real tracker with a background model and mapping."""
    from pipeline.camera.frame import Frame
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.overhead import overhead_camera
    from pipeline.playfield import load_playfield
    from pipeline.vision.background import BackgroundParams, fit_backgrounds
    from pipeline.vision.tracker import geometry_from_playfield
    from rig.recorder import Recorder, RecorderParams

    pf = load_playfield("default")
    h, w = 356, 640
    mapping = PlayfieldMapping.from_pose(overhead_camera(pf, w, h))
    radius = geometry_from_playfield(pf, mapping, (h, w)).ball_radius_px
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:h, 0:w]
    art = np.stack([60 + (x // 20 % 2) * 30, 70 + (y // 25 % 2) * 20, np.full_like(x, 80)], -1)

    def image(ball=None):
        img = art + rng.normal(0, 2, art.shape)
        if ball is not None:
            u, v = mapping.to_pixels(np.array([ball]))[0]
            centre = (int(round(u)), int(round(v)))
            cv2.circle(img, centre, int(round(radius)), (235, 235, 235), -1, cv2.LINE_AA)
        return np.clip(img, 0, 255).astype(np.uint8)

    # Fitted as `rig background` fits it under the loop profile (GI-normalised frames).
    gmm, _ = fit_backgrounds(np.stack([image() for _ in range(10)]), BackgroundParams(), True)
    gmm.save(tmp_path / "bg.npz")
    mapping.save(tmp_path / "mapping.yaml")
    px, py = pf.flippers["left"].pivot
    truth = [(px + 0.05 + 0.004 * k, py + 0.25 - 0.006 * k) for k in range(15)]
    with Recorder(tmp_path / "rec", RecorderParams(image_format="png")) as rec:
        for k, xy in enumerate(truth):
            rec.record_frame(Frame(image(xy), k * 8_474_576, k))
    out = tmp_path / "tracks.parquet"
    argv = ["replay", str(tmp_path / "rec"), "--out", str(out), "--perception", "tracker"]
    argv += ["--background", str(tmp_path / "bg.npz"), "--mapping", str(tmp_path / "mapping.yaml")]
    assert main(argv) == 0
    assert "ball found in 15" in capsys.readouterr().out
    tracks = pq.read_table(out).to_pandas()
    err = np.hypot(tracks["x"] - [t[0] for t in truth], tracks["y"] - [t[1] for t in truth])
    assert err.max() < 0.005
    assert tracks["u"].notna().all() and tracks["kydot"].iloc[-1] < 0  # rolling down
    assert main(argv[:6]) == 1  # the tracker without its model and mapping
    assert "--background and --mapping" in capsys.readouterr().err


def test_calibrate_capture_from_the_simulated_camera(tmp_path, capsys):
    from pipeline.camera import CameraModel
    from pipeline.camera.overhead import overhead_camera
    from pipeline.playfield import load_playfield

    argv = ["calibrate", "--capture", "--camera", "sim", "--render", "640x356", "--views", "6"]
    argv += ["--every", "1", "--images", str(tmp_path / "views"), "--out", str(tmp_path / "c.yaml")]
    assert main(argv) == 0
    assert "captured 6 views" in capsys.readouterr().out
    fitted = CameraModel.load(tmp_path / "c.yaml")
    true = overhead_camera(load_playfield("default"), 640, 356)
    assert fitted.camera_matrix[0, 0] == pytest.approx(true.camera_matrix[0, 0], rel=0.02)
    assert fitted.rms < 0.5


def _firmware_built():
    """Builds the firmware and harness; a missing tool fails with how to install it (make debs),
    never skips: CI installs the toolchain itself."""
    from rig.actuators.simavr import build_firmware

    build_firmware()


def test_status_of_the_emulated_firmware(capsys):
    _firmware_built()
    assert main(["status", "--actuator", "simavr", "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["backend"] in ("simavr", "emulated")  # the firmware in simavr
    assert status["firmware"] and status["protocol"] >= 1
    assert set(status["max_hold_s"]) == {"left", "right", "start"}
    assert "malformed" in status["counters"] and status["pressed"] == []


def test_status_over_a_serial_port(capsys):
    """The serial backend on the pty of the firmware running free in simavr."""
    _firmware_built()
    from rig.actuators.simavr import Harness

    harness = Harness(realtime=True)
    try:
        assert main(["status", "--actuator", f"serial:{harness.pty}", "--json"]) == 0
    finally:
        harness.close()
    status = json.loads(capsys.readouterr().out)
    assert status["firmware"] and status["heartbeat_timeout_s"] > 0


def test_control_with_the_mpc_controller(bundle, capsys):
    """MPC through `rig control`, with a bundle whose launch line crosses target A when the
    ball is mid-bat (fitted here: no trained model is needed to test the wiring)."""
    argv = ["control", "--shots", "2", "--target", "A", "--predictor", str(bundle)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "rig control: target A, 2 shots, 2 fired" in out


@pytest.mark.slow
def test_control_on_hardware_path_through_the_serial_firmware(session, bundle, tmp_path):
    """The threaded real-time runner: a recording replayed at its 50 fps as a live camera, the
    serial backend talking to the firmware running free in simavr. Without a shared sync
    line the firmware cannot know the camera's frames and refuses the fire ("frame gone"):
    the refusal comes back as an acknowledgement with its sequence number and MCU time, and
    the run ends with every output released."""
    _firmware_built()
    from rig.actuators.serial import SerialActuator
    from rig.actuators.simavr import Harness

    rec, _ = session
    out = tmp_path / "hw"
    harness = Harness(realtime=True, sync_hz=118)
    try:
        argv = ["control", "--camera", f"file:{rec}", "--predictor", str(bundle)]
        argv += ["--actuator", f"serial:{harness.pty}", "--shots", "1"]
        argv += ["--seconds", "3.5", "--perception", "truth_noise", "--record", str(out)]
        proc = subprocess.run(
            [sys.executable, "-m", "rig.cli", *argv], capture_output=True, text=True, cwd=ROOT
        )
        assert proc.returncode == 0, proc.stderr
        with SerialActuator(harness.pty, heartbeat_s=None) as act:
            assert act.status()["pressed"] == []
    finally:
        harness.close()
    recording = read_recording(out)
    assert recording.summary["frames"] > 100
    commands = [m.data for m in recording.messages({"/actuator/command"})]
    acks = [m.data for m in recording.messages({"/actuator/ack"})]
    assert any(m.data["fire"] for m in recording.messages({"/control/decision"}))
    if not commands:
        # A decision that finished after its frame's deadline is never sent (a busy
        # machine): the loop's record says so.
        stale = [m.data["stale"] for m in recording.messages({"/rig/loop"}) if m.data["stale"]]
        assert stale and stale[0].startswith("late")
        return
    assert len(commands) == len(acks)
    first = acks[0]
    assert not first["ok"] and first["error"]  # refused: no shared sync line
    if first["seq"] is not None:  # the firmware's answer (not a link lost under load)
        assert first["seq"] == commands[0]["seq"]
        assert first["mcu_time"] > 0 and first["frame"] is not None
        assert "frame gone" in first["error"]


@pytest.mark.slow
def test_control_closed_loop_through_the_emulated_firmware(bundle, capsys):
    """`--actuator simavr`: the real firmware in simavr presses the simulated flipper; its
    flip lands where the simulated synchroniser's does (within the printed 0.1 ms)."""
    _firmware_built()
    argv = ["control", "--target", "A", "--shots", "1", "--seed", "5", "--predictor", str(bundle)]
    assert main([*argv, "--actuator", "simavr"]) == 0
    emulated = capsys.readouterr().out
    assert main([*argv, "--actuator", "sim"]) == 0
    simulated = capsys.readouterr().out
    assert "1 shots, 1 fired" in emulated

    def flip(out):
        return out.split("flip at ")[1].split(",")[0]

    assert flip(emulated) == flip(simulated)
