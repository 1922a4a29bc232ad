"""ChArUco calibration: OpenCV's real tutorial photos and synthetic views of known truth."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.camera import CameraModel
from pipeline.camera.calibrate import CalibrationError, calibrate, load_images
from pipeline.camera.charuco import BoardSpec, board_image, detect
from pipeline.camera.views import board_views

REPO = Path(__file__).parents[1]
# OpenCV's tutorial photos, vendored (their README.md gives source and licence)
PHOTOS = Path(__file__).parent / "data" / "charuco-opencv-tutorial"
# The board in the photos, from their README: 5 x 7, 0.04 m squares, 0.02 m markers.
TUTORIAL_BOARD = BoardSpec(5, 7, 0.04, 0.02, "DICT_6X6_250", legacy=False)
OPENCV_RMS = 0.182  # OpenCV's own result on these four photos (reference_calibration.yml)


@pytest.fixture(scope="module")
def photos():
    return load_images(PHOTOS)


def test_every_photo_gives_all_24_corners(photos):
    board = TUTORIAL_BOARD.build()
    for name, gray in photos:
        corners, ids = detect(gray, board)
        assert corners.shape == (24, 2), name
        assert ids.shape == (24,), name
        assert sorted(ids) == list(range(24)), name


@pytest.mark.parametrize("second_pass", [False, True])
def test_real_photos_rms_matches_opencv(photos, second_pass):
    model, errors, report = calibrate(photos, TUTORIAL_BOARD, second_pass=second_pass)
    assert report.corners == [24, 24, 24, 24]
    assert model.image_size == (640, 480)
    assert abs(model.rms - OPENCV_RMS) < 0.05
    assert set(errors) == {f"img_0{i}.jpg" for i in range(4)}
    assert all(0 < e < 0.5 for e in errors.values())


def test_too_few_views_lists_each_view_and_its_corners():
    spec = BoardSpec()
    full, _ = board_image(spec, 60)
    blank = np.full_like(full, 255)
    views = [("board.png", full), ("blank_1.png", blank), ("blank_2.png", blank)]
    with pytest.raises(CalibrationError) as info:
        calibrate(views, spec)
    text = str(info.value)
    assert "too few usable views: 1 of 3" in text
    assert "board.png: 24 corners" in text
    assert "blank_1.png: 0 corners" in text
    assert "blank_2.png: 0 corners" in text


def test_wrong_legacy_flag_finds_no_corners():
    # An even row count: the pre-4.6 layout differs, and reading it wrongly finds 0 corners.
    legacy = BoardSpec(5, 6, legacy=True)
    image, _ = board_image(legacy, 60)
    assert len(detect(image, legacy.build())[1]) == legacy.corner_count
    assert len(detect(image, BoardSpec(5, 6).build())[1]) == 0


def test_board_spec_rejects_bad_values():
    with pytest.raises(ValueError, match="dictionary"):
        BoardSpec(dictionary="DICT_NOPE")
    with pytest.raises(ValueError, match="marker length"):
        BoardSpec(square_length=0.02, marker_length=0.03)


def test_synthetic_views_recover_known_intrinsics():
    spec = BoardSpec()
    truth = CameraModel(
        800,
        600,
        [[620.0, 0.0, 405.0], [0.0, 615.0, 295.0], [0.0, 0.0, 1.0]],
        [-0.28, 0.09, 0.0005, -0.0003, -0.01],
    )
    views = board_views(spec, truth, count=8, seed=3)
    model, errors, report = calibrate(views, spec)
    assert all(n >= 20 for n in report.corners), report.corners
    k, k_true = model.camera_matrix, truth.camera_matrix
    for (i, j), name in zip(
        [(0, 0), (1, 1), (0, 2), (1, 2)], ["fx", "fy", "cx", "cy"], strict=True
    ):
        assert abs(k[i, j] / k_true[i, j] - 1) < 0.01, (name, k[i, j], k_true[i, j])
    assert model.rms < 0.3
    assert len(errors) == 8


def test_rig_calibrate_command_writes_a_loadable_model(tmp_path):
    out = tmp_path / "camera.yaml"
    cmd = [sys.executable, "-m", "rig.cli", "calibrate", "--images", str(PHOTOS)]
    cmd += ["--squares", "5x7", "--square", "0.04", "--marker", "0.02"]
    cmd += ["--dictionary", "DICT_6X6_250", "--out", str(out)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "img_03.jpg: 24 -> 24 corners" in done.stdout
    assert "RMS 0.1" in done.stdout
    model = CameraModel.load(out)
    assert model.image_size == (640, 480)
    assert abs(model.rms - OPENCV_RMS) < 0.05


def test_rig_calibrate_reports_a_bad_folder(tmp_path):
    cmd = [sys.executable, "-m", "rig.cli", "calibrate", "--images", str(tmp_path)]
    cmd += ["--out", str(tmp_path / "c.yaml")]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "no images" in done.stderr
    assert not (tmp_path / "c.yaml").exists()
