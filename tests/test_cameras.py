"""Camera backends: files (image folder, video, recording), the factory, Spinnaker's help."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from pipeline.camera.frame import Frame
from rig.cameras import CameraError, open_camera
from rig.cameras.file import DEFAULT_RATE_HZ, FileCamera
from rig.cameras.spinnaker import INSTALL_HELP, to_bgr
from rig.recorder import Recorder, RecorderParams


def _pictures(n, h=48, w=64):
    y, x = np.mgrid[0:h, 0:w]
    return [
        np.stack([(x * 3 + 20 * k) % 256, (y * 4) % 256, np.full_like(x, 40 * k)], -1).astype(
            np.uint8
        )
        for k in range(n)
    ]


def test_image_folder(tmp_path):
    pictures = _pictures(5)
    for k, img in enumerate(pictures):
        cv2.imwrite(str(tmp_path / f"f{k:03d}.png"), img)
    cv2.imwrite(str(tmp_path / "f005.png"), pictures[0][:, :, 1])  # a grey one
    (tmp_path / "notes.txt").write_text("not an image")
    with open_camera(f"file:{tmp_path}") as cam:
        frames = list(cam.frames())
        assert cam.grab() is None
    assert [f.counter for f in frames] == list(range(6))
    period = 1e9 / DEFAULT_RATE_HZ
    assert [f.t_ns for f in frames] == [round(k * period) for k in range(6)]
    for f, img in zip(frames, pictures, strict=False):
        np.testing.assert_array_equal(f.image, img)
        assert f.truth is None
    assert frames[5].image.shape == (48, 64, 3)
    np.testing.assert_array_equal(frames[5].image[:, :, 0], pictures[0][:, :, 1])
    fast = FileCamera(tmp_path, rate_hz=50.0)
    assert [f.t_ns for f in fast.frames()][:3] == [0, 20_000_000, 40_000_000]


def test_video_file(tmp_path):
    path = tmp_path / "clip.avi"
    pictures = _pictures(10)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    assert writer.isOpened()
    for img in pictures:
        writer.write(img)
    writer.release()
    cam = open_camera(f"file:{path}")
    assert cam.rate_hz == pytest.approx(30.0)
    frames = list(cam.frames())
    cam.close()
    assert len(frames) == 10
    assert [f.counter for f in frames] == list(range(10))
    assert frames[3].t_ns == 100_000_000  # 3 / 30 s
    for f, img in zip(frames, pictures, strict=True):
        assert f.image.shape == img.shape and f.image.dtype == np.uint8
        assert np.abs(f.image.astype(int) - img).mean() < 8  # MJPEG is lossy
    assert [f.t_ns for f in open_camera(f"file:{path}", rate_hz=10.0).frames()][1] == 100_000_000


def test_recording(tmp_path):
    pictures = _pictures(4)
    with Recorder(tmp_path / "rec", RecorderParams(image_format="png"), {"rate_hz": 60}) as rec:
        for k, img in enumerate(pictures):
            rec.record_frame(Frame(img, 1_000 + k * 16_666_667, 100 + k))
    for spec in (tmp_path / "rec", tmp_path / "rec" / "recording.mcap"):
        cam = open_camera(f"file:{spec}")
        frames = list(cam.frames())
        assert cam.rate_hz == 60.0
        assert [f.counter for f in frames] == [100, 101, 102, 103]  # the recording's own
        assert frames[2].t_ns == 1_000 + 2 * 16_666_667
        np.testing.assert_array_equal(frames[3].image, pictures[3])


def test_paced_file_camera_keeps_time(tmp_path):
    for k, img in enumerate(_pictures(3)):
        cv2.imwrite(str(tmp_path / f"{k}.png"), img)
    cam = open_camera(f"file:{tmp_path}", rate_hz=40.0, pace=True)
    import time

    t0 = time.monotonic()
    assert len(list(cam.frames())) == 3
    assert time.monotonic() - t0 >= 0.049  # frames 1 and 2 wait 25 ms each: a lower bound only


def test_spinnaker_without_pyspin_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "PySpin", None)  # import PySpin -> ImportError
    with pytest.raises(CameraError) as err:
        open_camera("spinnaker")
    message = str(err.value)
    assert message == INSTALL_HELP
    assert "Spinnaker SDK" in message and "pip install spinnaker_python" in message


def test_bayer_conversion_matches_the_sensor_layout():
    bgr = np.zeros((8, 8, 3), np.uint8)
    bgr[..., 2] = 200  # pure red
    mosaic = np.zeros((8, 8), np.uint8)
    mosaic[0::2, 0::2] = 200  # RGGB: red on even rows and columns
    out = to_bgr(mosaic, "BayerRG8")
    assert out.shape == (8, 8, 3)
    assert out[2:6, 2:6, 2].min() > 150 and out[2:6, 2:6, :2].max() < 50
    np.testing.assert_array_equal(to_bgr(bgr[..., ::-1], "RGB8"), bgr)
    with pytest.raises(CameraError, match="pixel format 'YUV422'"):
        to_bgr(mosaic, "YUV422")


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("webcam", "unknown camera 'webcam'; use one of: sim, file:PATH"),
        ("opencv:front", "INDEX must be an integer"),
        ("file:/nonexistent/clip.avi", "does not exist"),
        ("sim", "needs game and actuator"),
    ],
)
def test_bad_specs(spec, match):
    with pytest.raises(CameraError, match=match):
        open_camera(spec)


def test_file_camera_rejects_unknown_files(tmp_path):
    (tmp_path / "clip.xyz").write_text("x")
    with pytest.raises(CameraError, match="neither an image folder"):
        open_camera(f"file:{tmp_path / 'clip.xyz'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError, match="holds no images"):
        open_camera(f"file:{tmp_path / 'empty'}")


def test_opencv_camera_missing_device():
    with pytest.raises(CameraError, match="no camera at index 97"):
        open_camera("opencv:97")


def test_sim_camera_delegates():
    from pipeline.sim import PinballGame
    from rig.actuators.sim import SimActuator

    game = PinballGame("default", seed=0)
    cam = open_camera("sim", game=game, actuator=SimActuator(game), rate_hz=100.0)
    frames = [cam.grab() for _ in range(3)]
    assert [f.counter for f in frames] == [0, 1, 2]
    assert frames[1].t_ns - frames[0].t_ns == 10_000_000
    assert all(f.truth is not None for f in frames)
    assert cam.period_s == pytest.approx(0.01)  # the simulated camera's own attributes
