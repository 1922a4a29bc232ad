"""Camera model: projection, point undistortion and OpenCV-compatible YAML."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.camera import CameraModel, CameraModelError

# OpenCV's own calibration of its tutorial photos, vendored (README.md there: source, licence)
REFERENCE = Path(__file__).parent / "data" / "charuco-opencv-tutorial" / "reference_calibration.yml"


def wide_angle() -> CameraModel:
    """The thesis' frame size with ~35% barrel distortion in the corners."""
    return CameraModel(
        2048,
        1140,
        [[1100.0, 0.0, 1030.0], [0.0, 1100.0, 565.0], [0.0, 0.0, 1.0]],
        [-0.25, 0.06, 0.001, -0.0008, 0.0],
        rms=0.2,
        rvec=[0.05, -0.02, 0.01],
        tvec=[-0.3, -0.2, 1.1],
    )


def whole_image_grid(model: CameraModel) -> np.ndarray:
    u, v = np.meshgrid(
        np.linspace(0, model.image_width - 1, 97), np.linspace(0, model.image_height - 1, 61)
    )
    return np.column_stack([u.ravel(), v.ravel()])


def test_undistort_then_project_round_trip_over_whole_image():
    model = wide_angle()
    pixels = whole_image_grid(model)
    rays = model.undistort_points(pixels, normalised=True)
    back = model.project(np.column_stack([rays, np.ones(len(rays))]), np.zeros(3), np.zeros(3))
    assert np.abs(back - pixels).max() < 1e-6


def test_undistorted_pixels_use_the_same_camera_matrix():
    model = wide_angle()
    pixels = whole_image_grid(model)
    ideal = model.undistort_points(pixels)
    rays = model.undistort_points(pixels, normalised=True)
    k = model.camera_matrix
    np.testing.assert_allclose(ideal, rays * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]], atol=1e-9)


def test_default_opencv_criteria_would_not_be_good_enough():
    # Guards the reason UNDISTORT_CRITERIA exists: OpenCV's default leaves visible errors.
    model = wide_angle()
    pixels = whole_image_grid(model)
    rays = cv2.undistortPoints(
        pixels.reshape(-1, 1, 2), model.camera_matrix, model.distortion_coefficients
    ).reshape(-1, 2)
    back = model.project(np.column_stack([rays, np.ones(len(rays))]), np.zeros(3), np.zeros(3))
    assert np.abs(back - pixels).max() > 0.1


def test_project_playfield_xy_uses_the_plane_pose():
    model = wide_angle()
    xy = np.array([[0.0, 0.0], [0.5, 0.3], [0.2, 0.9]])
    np.testing.assert_allclose(model.project(xy), model.project(np.column_stack([xy, [0, 0, 0]])))
    # Back through the pose: the undistorted ray must hit the plane at the same point.
    r, _ = cv2.Rodrigues(model.rvec)
    cam = xy @ r[:, :2].T + model.tvec
    rays = model.undistort_points(model.project(xy), normalised=True)
    np.testing.assert_allclose(rays, cam[:, :2] / cam[:, 2:], atol=1e-10)


def test_save_load_round_trip(tmp_path):
    model = wide_angle()
    path = tmp_path / "sub" / "camera.yaml"
    model.save(path)
    loaded = CameraModel.load(path)
    assert (loaded.image_width, loaded.image_height) == (2048, 1140)
    np.testing.assert_array_equal(loaded.camera_matrix, model.camera_matrix)
    np.testing.assert_array_equal(loaded.distortion_coefficients, model.distortion_coefficients)
    np.testing.assert_array_equal(loaded.rvec, model.rvec)
    np.testing.assert_array_equal(loaded.tvec, model.tvec)
    assert loaded.rms == model.rms
    assert not list(tmp_path.glob("sub/.*.tmp")), "atomic write left its temporary file"


def test_saved_file_reads_with_opencv_itself(tmp_path):
    path = tmp_path / "camera.yaml"
    wide_angle().save(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.getNode("image_width").real() == 2048
    assert fs.getNode("camera_matrix").mat().shape == (3, 3)
    assert fs.getNode("distortion_coefficients").mat().shape == (1, 5)
    assert fs.getNode("rms").real() == 0.2


def test_model_without_pose_round_trips(tmp_path):
    model = CameraModel(640, 480, np.eye(3), np.zeros(5))
    model.save(tmp_path / "c.yml")
    loaded = CameraModel.load(tmp_path / "c.yml")
    assert loaded.rvec is None and loaded.tvec is None and np.isnan(loaded.rms)


def test_load_reads_opencvs_own_calibration_file():
    model = CameraModel.load(REFERENCE)
    assert model.image_size == (640, 480)
    assert model.camera_matrix[0, 0] == pytest.approx(452.51072219637672)
    assert model.distortion_coefficients[4] == pytest.approx(2.9542589406810080)
    # OpenCV's sample names the RMS avg_reprojection_error.
    assert model.rms == pytest.approx(0.18234905535936044)


def test_load_errors_name_file_and_key(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(CameraModelError, match="nope.yaml"):
        CameraModel.load(missing)

    path = tmp_path / "partial.yaml"
    text = wide_angle().to_yaml().replace("camera_matrix", "kamera_matrix")
    path.write_text(text)
    with pytest.raises(CameraModelError, match=r"partial\.yaml.*'camera_matrix'"):
        CameraModel.load(path)

    path.write_text(wide_angle().to_yaml().replace("image_width: 2048", "image_width: -3"))
    with pytest.raises(CameraModelError, match=r"partial\.yaml.*'image_width'"):
        CameraModel.load(path)

    path.write_text("just: [some, yaml\n")
    with pytest.raises(CameraModelError, match="partial.yaml"):
        CameraModel.load(path)


def test_bad_distortion_length_is_rejected():
    with pytest.raises(CameraModelError, match="distortion_coefficients"):
        CameraModel(640, 480, np.eye(3), [0.1, 0.2, 0.3])
