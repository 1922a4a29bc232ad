"""The chrome rim's centre offset: its model, its file, the nadir it is measured from, its
measurement on rendered balls and the tracker's correction by it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import OverheadCameraParams
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.vision import rim_bias
from pipeline.vision.background import GMMBackground
from pipeline.vision.evaluate import tracker_for
from pipeline.vision.illumination import GainCompensated, normalise_frames
from pipeline.vision.rim_bias import RimBias
from pipeline.vision.tracker import TrackerParams

BIAS = RimBias((1000.0, 500.0), 1200.0, (1.5, -1.0))


def test_offset_is_radial_from_the_nadir_and_grows_as_fitted():
    assert BIAS.offset((1000.0, 500.0)) == (0.0, 0.0)
    du, dv = BIAS.offset((1000.0 + 360.0, 500.0 - 480.0))  # 600 px out: t = 0.5
    b = 1.5 * 0.5 - 1.0 * 0.25
    assert math.hypot(du, dv) == pytest.approx(b)
    assert (du, dv) == pytest.approx((b * 0.6, -b * 0.8))  # along the line from the nadir


def test_correct_takes_the_offset_back_off():
    for truth in [(1500.0, 900.0), (300.0, 100.0), (1010.0, 505.0)]:
        du, dv = BIAS.offset(truth)
        seen = (truth[0] + du, truth[1] + dv)
        assert BIAS.correct(seen) == pytest.approx(truth, abs=2e-3)


def test_saved_bias_loads_and_a_bad_file_says_what_to_do(tmp_path):
    path = tmp_path / "rim_bias.json"
    BIAS.save(path)
    assert RimBias.load(path) == BIAS
    path.write_text('{"nadir_uv": [1, 2], "coef": [0.5]}')
    with pytest.raises(ValueError, match="rim_bias.json.*rerun the tracking stage"):
        RimBias.load(path)


def test_nadir_is_below_the_camera_also_from_a_fitted_mapping():
    params = OverheadCameraParams(tilt_deg=(6.0, -4.0), roll_deg=2.0)
    cam = SyntheticCamera("default", SyntheticCameraParams(width=640, height=360, overhead=params))
    r = cv2.Rodrigues(cam.model.rvec)[0]
    centre = -r.T @ cam.model.tvec.ravel()
    exact = PlayfieldMapping.from_pose(cam.model)
    assert exact.nadir() == pytest.approx(tuple(centre[:2]), abs=1e-9)
    # Tilted: the nadir's pixel is not the principal point.
    px = exact.to_pixels(np.array([exact.nadir()]))[0]
    assert math.dist(px, cam.model.camera_matrix[:2, 2]) > 20
    # A mapping fitted to points (as from fiducials) and one at the ball's height agree.
    xy = np.array([(x, y) for x in (0.0, 0.2, 0.4) for y in (0.1, 0.4, 0.7)])
    fitted = PlayfieldMapping.from_correspondences(cam.model, exact.to_pixels(xy), xy)
    assert fitted.nadir() == pytest.approx(exact.nadir(), abs=1e-6)
    assert exact.at_height(0.0135).nadir() == pytest.approx(exact.nadir(), abs=1e-9)


@pytest.fixture(scope="module")
def rig():
    """A 1024x570 synthetic camera (the ball ~14 px in radius) and its GMM background."""
    cam = SyntheticCamera("default", SyntheticCameraParams(width=1024, height=570), seed=5)
    frames = normalise_frames(np.stack([f.image for f in cam.empty_frames(20)]), seed=5)
    model = GainCompensated(GMMBackground.fit(frames))
    return cam, model, TrackerParams(kernel=3, acquire_stride=4, min_blob_area=4.0)


def test_measured_bias_is_outward_and_its_correction_removes_it(rig):
    cam, model, tp = rig
    bias, stats = rim_bias.measure(cam, model, tp, samples=400, seed=3)
    assert stats["samples"] == 400 and stats["used"] > 300
    # The rim facing the nadir reads as table: centres lie outward, on average.
    assert stats["radial_mean_px"]["before"] > 0.12
    assert abs(stats["radial_mean_px"]["after"]) < 0.03
    assert stats["rms_px"]["after"] < stats["rms_px"]["before"]
    assert bias.offset((bias.nadir_uv[0] + 400, bias.nadir_uv[1]))[0] > 0
    # Same seed, same bias.
    again, _ = rim_bias.measure(cam, model, tp, samples=400, seed=3)
    assert again == bias


def test_tracker_reports_its_centre_corrected(rig):
    cam, model, tp = rig
    frame = cam.ball_frame((0.3, 0.55, 0.0, 0.0), 3.0)
    plain = tracker_for(cam, model, tp).track(frame)
    corrected = tracker_for(cam, model, tp, rim_bias=BIAS).track(frame)
    assert plain.found and corrected.found
    assert corrected.uv == pytest.approx(BIAS.correct(plain.uv), abs=1e-9)
    assert corrected.xy != pytest.approx(plain.xy, abs=1e-6)  # the playfield point as well


def test_too_few_found_balls_is_an_error_that_says_so(rig):
    cam, model, _ = rig
    blind = TrackerParams(kernel=3, acquire_stride=4, threshold=254, vote=9, min_blob_area=4.0)
    with pytest.raises(ValueError, match="calibration balls were found"):
        rim_bias.measure(cam, model, blind, samples=30, seed=1)


def test_measuring_leaves_the_cameras_noise_stream_as_it_was():
    def small():
        return SyntheticCamera("default", SyntheticCameraParams(width=512, height=285), seed=9)

    used, fresh = small(), small()
    frames = normalise_frames(np.stack([f.image for f in used.empty_frames(10)]), seed=9)
    model = GainCompensated(GMMBackground.fit(frames))
    tp = TrackerParams(kernel=3, acquire_stride=2, min_blob_area=4.0)
    rim_bias.measure(used, model, tp, samples=80, seed=2)
    ball = (0.2, 0.4, 1.0, 0.0)
    assert np.array_equal(used.ball_frame(ball, 1.0).image, fresh.ball_frame(ball, 1.0).image)
