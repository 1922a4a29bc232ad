"""ArUco fiducials: a layout clear of the table's parts, found in a synthetic frame, giving a
mapping that agrees with the exact one from the camera's pose."""

import numpy as np
import pytest

from pipeline.camera.fiducials import (
    FiducialError,
    _clearance,
    default_layout,
    detect_markers,
    find_mapping,
    marker_corners,
    quiet_half_width,
)
from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import lower_playfield_box
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.playfield import Fiducial, load_playfield

SMALL = dict(width=1024, height=570)


@pytest.fixture(scope="module")
def pf():
    return load_playfield("default")


@pytest.fixture(scope="module")
def camera(pf):
    # Tilted and rolled a little, as a real mount is: the fit must not rely on symmetry.
    params = SyntheticCameraParams(**SMALL, overhead={"tilt_deg": (1.0, -1.5), "roll_deg": 0.8})
    return SyntheticCamera(pf, params, seed=4)


def _grid(pf, n=25):
    x0, x1, y0, y1 = lower_playfield_box(pf)
    gx, gy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.column_stack([gx.ravel(), gy.ravel()])


@pytest.mark.parametrize("name", ["default", "wide_body"])
def test_default_layout_is_clear_and_spread(name):
    pf = load_playfield(name)
    layout = default_layout(pf)
    assert [f.id for f in layout] == list(range(6))
    centres = np.array([f.center for f in layout])
    # Clear of every wall and post, and of each other.
    reach = np.array([quiet_half_width(f) * np.sqrt(2) for f in layout])
    assert (_clearance(pf, centres) > reach).all()
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1) + np.eye(len(layout))
    assert gaps.min() > 2 * reach.max()
    x0, x1, y0, y1 = lower_playfield_box(pf)
    assert np.ptp(centres[:, 0]) > 0.5 * (x1 - x0) and np.ptp(centres[:, 1]) > 0.5 * (y1 - y0)
    assert default_layout(pf) == layout  # deterministic


def test_marker_corners_order():
    f = Fiducial(id=0, center=(0.1, 0.2), size=0.02, angle_deg=90.0)
    c = marker_corners(f)
    # Turned a quarter turn counter-clockwise: the top edge runs along +y.
    np.testing.assert_allclose(c.mean(axis=0), [0.1, 0.2])
    np.testing.assert_allclose(np.linalg.norm(c[1] - c[0]), 0.02)
    np.testing.assert_allclose(c[1] - c[0], [0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(c[3] - c[0], [0.02, 0.0], atol=1e-12)  # "down" the print is +x


def test_mapping_from_frame_matches_pose(pf, camera):
    frame = camera.empty_frames(1, seed=2)[0]
    assert sorted(detect_markers(frame.image)) == [f.id for f in camera.fiducials]
    found = find_mapping(frame.image, camera.model, pf)
    exact = PlayfieldMapping.from_pose(camera.model)
    xy = _grid(pf)
    err = np.linalg.norm(found.to_playfield(exact.to_pixels(xy)) - xy, axis=1)
    assert err.max() < 0.001, f"max {err.max() * 1e3:.3f} mm"
    assert found.fit_rms_m < 0.0005


def test_frame_with_a_ball_and_flippers_up_still_maps(pf, camera):
    from pipeline.sim.game import PinballGame

    game = PinballGame(pf, seed=1)
    game.place_ball((0.1, 0.3), (0.3, 0.2))
    game.press("left")
    game.advance(0.05)
    found = find_mapping(camera.capture(game).image, camera.model, pf)
    exact = PlayfieldMapping.from_pose(camera.model)
    xy = _grid(pf, 10)
    assert np.abs(found.to_playfield(exact.to_pixels(xy)) - xy).max() < 0.001


def test_missing_markers_named(pf, camera):
    blank = np.full((camera.model.image_height, camera.model.image_width, 3), 90, np.uint8)
    with pytest.raises(FiducialError, match=r"found 0 of 6 .*missing ids \[0, 1, 2, 3, 4, 5\]"):
        find_mapping(blank, camera.model, pf)
    # Cover three markers: the message names exactly those.
    frame = camera.empty_frames(1, seed=2)[0].image.copy()
    exact = PlayfieldMapping.from_pose(camera.model)
    for f in camera.fiducials[:3]:
        uv = exact.to_pixels(marker_corners(f))
        u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 4
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 4
        frame[v0:v1, u0:u1] = 90
    with pytest.raises(
        FiducialError, match=r"found 3 of 6 .*ids \[3, 4, 5\].*missing ids \[0, 1, 2\]"
    ):
        find_mapping(frame, camera.model, pf)
    # Three are enough when the caller says so (12 corners still fit a homography).
    assert find_mapping(frame, camera.model, pf, min_markers=3).fit_rms_m < 0.001


def test_wrong_size_and_empty_frames_refused(pf, camera):
    with pytest.raises(FiducialError, match="image is 100x50 but the camera model is 1024x570"):
        find_mapping(np.zeros((50, 100, 3), np.uint8), camera.model, pf)
    with pytest.raises(FiducialError, match="empty image"):
        find_mapping(np.zeros((0, 0, 3), np.uint8), camera.model, pf)


def test_declared_fiducials_are_drawn_and_used():
    pf = load_playfield("default")
    # The default spots, but other ids, a bigger print and turned every which way.
    angles = [0.0, 30.0, -45.0, 90.0, 10.0, 180.0]
    declared = [
        Fiducial(id=10 + k, center=f.center, size=0.032, angle_deg=a)
        for k, (f, a) in enumerate(zip(default_layout(pf), angles, strict=True))
    ]
    pf = pf.model_copy(update={"fiducials": declared})
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL), seed=0)
    assert [f.id for f in cam.fiducials] == [10, 11, 12, 13, 14, 15]
    frame = cam.empty_frames(1)[0]
    found = find_mapping(frame.image, cam.model, pf)
    exact = PlayfieldMapping.from_pose(cam.model)
    xy = _grid(pf, 10)
    assert np.abs(found.to_playfield(exact.to_pixels(xy)) - xy).max() < 0.001


def test_wide_body_maps_too():
    pf = load_playfield("wide_body")
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL), seed=0)
    found = find_mapping(cam.empty_frames(1)[0].image, cam.model, pf)
    exact = PlayfieldMapping.from_pose(cam.model)
    xy = _grid(pf, 15)
    assert np.abs(found.to_playfield(exact.to_pixels(xy)) - xy).max() < 0.001
