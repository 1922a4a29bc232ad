"""Pixel <-> playfield mapping: exact from the pose, fitted from points, saved and loaded."""

import numpy as np
import pytest

from pipeline.camera.mapping import MappingError, PlayfieldMapping
from pipeline.camera.model import CameraModel
from pipeline.camera.overhead import (
    INCH,
    OverheadCameraParams,
    lower_playfield_box,
    overhead_camera,
)
from pipeline.playfield import load_playfield


@pytest.fixture(scope="module")
def pf():
    return load_playfield("default")


@pytest.fixture(scope="module")
def camera(pf):
    return overhead_camera(pf, params=OverheadCameraParams(tilt_deg=(1.5, -1.0), roll_deg=0.7))


def _grid(pf, n=15):
    x0, x1, y0, y1 = lower_playfield_box(pf)
    gx, gy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.column_stack([gx.ravel(), gy.ravel()])


def test_from_pose_matches_projection(pf, camera):
    mapping = PlayfieldMapping.from_pose(camera)
    xy = _grid(pf)
    uv = camera.project(xy)
    assert np.abs(mapping.to_pixels(xy) - uv).max() < 1e-6
    assert np.abs(mapping.to_playfield(uv) - xy).max() < 1e-9


def test_one_point_maps_as_the_array_does(pf, camera):
    """The tracker's one centroid a frame: point_to_playfield is to_playfield's answer."""
    mapping = PlayfieldMapping.from_pose(camera).at_height(0.0135)
    uv = camera.project(_grid(pf, 7))
    many = mapping.to_playfield(uv)
    one = np.array([mapping.point_to_playfield(u, v) for u, v in uv])
    assert np.abs(one - many).max() < 1e-12


def test_lower_playfield_in_frame_at_thesis_scale(pf):
    camera = overhead_camera(pf)
    mapping = PlayfieldMapping.from_pose(camera)
    uv = mapping.to_pixels(_grid(pf))
    assert (uv[:, 0] > 0).all() and (uv[:, 0] < camera.image_width).all()
    assert (uv[:, 1] > 0).all() and (uv[:, 1] < camera.image_height).all()
    x0, x1, y0, y1 = lower_playfield_box(pf)
    centre = ((x0 + x1) / 2, (y0 + y1) / 2)
    assert mapping.scale_m_per_px(centre) / INCH == pytest.approx(0.019, rel=0.02)
    # Barrel distortion: the edges see more playfield per pixel than the centre.
    assert mapping.scale_m_per_px((0.0, 0.0)) > mapping.scale_m_per_px(centre)
    # The flippers sit at the left of the image, the far end of the table to the right.
    left, top = mapping.to_pixels(np.array([[0.0, 0.0], [0.1, 0.8]]))
    assert left[0] < camera.image_width / 4 < top[0]


def test_fit_from_correspondences_recovers_pose_mapping(pf, camera):
    exact = PlayfieldMapping.from_pose(camera)
    rng = np.random.default_rng(3)
    xy = rng.uniform([-0.12, -0.05], [0.28, 0.8], (12, 2))
    fitted = PlayfieldMapping.from_correspondences(camera, camera.project(xy), xy)
    assert fitted.fit_rms_m < 1e-9
    grid = _grid(pf)
    assert np.abs(fitted.to_pixels(grid) - exact.to_pixels(grid)).max() < 1e-5


def test_fit_refuses_too_few_or_unpaired_points(camera):
    xy = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    with pytest.raises(MappingError, match=">= 4 point pairs, got 3"):
        PlayfieldMapping.from_correspondences(camera, camera.project(xy), xy)
    with pytest.raises(MappingError, match="3 pixels but 2"):
        PlayfieldMapping.from_correspondences(camera, camera.project(xy), xy[:2])


def test_pose_needed(camera):
    bare = CameraModel(
        camera.image_width,
        camera.image_height,
        camera.camera_matrix,
        camera.distortion_coefficients,
    )
    with pytest.raises(MappingError, match="no playfield pose"):
        PlayfieldMapping.from_pose(bare)


def test_save_load_round_trip(tmp_path, pf, camera):
    mapping = PlayfieldMapping.from_pose(camera)
    path = tmp_path / "mapping.yaml"
    mapping.save(path)
    again = PlayfieldMapping.load(path)
    np.testing.assert_allclose(again.homography, mapping.homography, rtol=1e-12)
    np.testing.assert_allclose(again.camera.camera_matrix, camera.camera_matrix)
    uv = camera.project(_grid(pf, 5))
    np.testing.assert_allclose(again.to_playfield(uv), mapping.to_playfield(uv), atol=1e-12)
    # A mapping file is also a camera model file.
    assert CameraModel.load(path).image_width == camera.image_width


def test_load_bad_files(tmp_path, camera):
    with pytest.raises(MappingError, match="no such camera model file"):
        PlayfieldMapping.load(tmp_path / "missing.yaml")
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("%YAML:1.0\n---\nimage_width: [unclosed\n")
    with pytest.raises(MappingError):
        PlayfieldMapping.load(garbage)
    plain = tmp_path / "camera.yaml"
    camera.save(plain)
    with pytest.raises(MappingError, match="missing key 'playfield_homography'"):
        PlayfieldMapping.load(plain)
    bad = tmp_path / "bad.yaml"
    bad.write_text(plain.read_text() + "playfield_homography: 3\n")
    with pytest.raises(MappingError, match="3x3"):
        PlayfieldMapping.load(bad)


def test_overrides_and_size_scaling(pf):
    full = overhead_camera(pf)
    small = overhead_camera(pf, 1024, 570, roll_deg=0.0)
    # Half the pixels, the same view: the same playfield point lands at half the pixel.
    xy = np.array([[0.0, 0.0], [0.2, 0.6]])
    np.testing.assert_allclose(small.project(xy), full.project(xy) / 2, atol=1e-9)
    with pytest.raises(ValueError, match="in_per_px"):
        overhead_camera(pf, in_per_px=-1.0)


def test_points_shape_checked(camera):
    mapping = PlayfieldMapping.from_pose(camera)
    assert mapping.to_playfield(np.array([100.0, 200.0])).shape == (1, 2)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        mapping.to_playfield(np.zeros((4, 3)))


def test_collinear_points_refused(camera):
    xy = np.column_stack([np.linspace(0, 0.2, 6), np.linspace(0, 0.4, 6)])
    with pytest.raises(MappingError, match="collinear"):
        PlayfieldMapping.from_correspondences(camera, camera.project(xy), xy)


def test_at_height_maps_ball_centres(pf, camera):
    r = 0.0135
    xy = _grid(pf, 7)
    centres = np.column_stack([xy, np.full(len(xy), r)])
    uv = camera.project(centres)
    mapping = PlayfieldMapping.from_pose(camera)
    np.testing.assert_allclose(mapping.at_height(r).to_playfield(uv), xy, atol=1e-9)
    np.testing.assert_allclose(mapping.at_height(0.0).homography, mapping.homography, atol=1e-9)
    # Without it, parallax moves the ball by millimetres away from the image centre.
    assert np.abs(mapping.to_playfield(uv) - xy).max() > 0.003
    # From a fitted mapping too (no pose given).
    fitted = PlayfieldMapping.from_correspondences(camera, camera.project(xy), xy)
    np.testing.assert_allclose(fitted.at_height(r).to_playfield(uv), xy, atol=1e-6)
