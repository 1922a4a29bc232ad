"""Step 9b's second look (pipeline/vision/disc.py): balls that step 10's blob tests miss on
frames that look like a camera's (a chrome ball whose mirrored rim matches the table, a
streak at a phone's exposure, JPEG speckle glued to the outline) are found by their disc's
support, each from a reset tracker, as `rig track-eval` tracks independent frames; what is
not a ball at the ball's scale is not."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from pipeline.camera.frame import Frame
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.profile import load_profile
from pipeline.sim.game import PinballGame
from pipeline.vision import disc
from pipeline.vision.background import BackgroundParams, fit_backgrounds
from pipeline.vision.build import compensated
from pipeline.vision.evaluate import tracker_for

W, H, FPS = 640, 356, 30.0
Q = 75  # JPEG quality of every frame, empty or not (a phone stores all alike)
# Ball positions and velocities (m, m/s) on the lower playfield, clear of bats and bumpers.
PLACES = [
    ((0.05, 0.35), (0.4, 1.2)),
    ((0.20, 0.40), (-1.1, 0.6)),
    ((0.12, 0.55), (0.9, -1.4)),
    ((0.25, 0.28), (-0.5, -2.0)),
    ((0.00, 0.48), (1.6, 0.4)),
    ((0.15, 0.30), (0.2, 2.5)),
]


def _camera(exposure_s: float) -> SyntheticCamera:
    # No GI drift: the mirrored rim below is the background's own mean (GI is not tested here).
    p = SyntheticCameraParams(width=W, height=H, fps=FPS, exposure_s=exposure_s, gi_amplitude=0)
    return SyntheticCamera("default", p, seed=4)


@pytest.fixture(scope="module")
def background():
    """The GMM of 25 empty frames, as a person with a real machine has (not the thesis' 100),
    JPEG-compressed as a phone stores them."""
    cam = _camera(0.001)
    frames = np.stack([_jpeg(f.image, Q) for f in cam.empty_frames(25, period_s=0.37)])
    gmm, _ = fit_backgrounds(frames, BackgroundParams(frames=25), True)
    return compensated(gmm, SimpleNamespace(gi_compensation=True))


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def _mirrored(table: np.ndarray, frame: Frame, radius: float) -> np.ndarray:
    """``frame`` with the ball's rim showing the ``table`` (the background's mean), as a
    chrome ball's does: only the inner ~45% of its disc still differs from the background."""
    clean = np.clip(np.rint(table), 0, 255).astype(np.uint8)
    u, v = frame.truth.ball_uv
    yy, xx = np.mgrid[0:H, 0:W]
    rim = (np.hypot(xx - u, yy - v) > 0.67 * radius) & (np.hypot(xx - u, yy - v) < 1.3 * radius)
    out = frame.image.copy()
    out[rim] = clean[rim]
    return out


def _frames(cam: SyntheticCamera):
    game = PinballGame("default", seed=2)
    for pos, vel in PLACES:
        game.place_ball(pos, vel)
        frame = cam.capture(game)
        assert frame.truth.ball_visible
        yield frame


def _scores(background, cam, make_image, disc_search: bool) -> tuple[int, list[float]]:
    """Frames found (within 2 radii of the truth) and their errors, each from a reset tracker."""
    tp = load_profile("params.yaml").perception.tracker.model_copy(
        update={"disc_search": disc_search}
    )
    tracker = tracker_for(cam, background, tp)
    errors = []
    for frame in _frames(cam):
        tracker.reset()
        det = tracker.track(make_image(frame, tracker.radius))
        if det.found and math.dist(det.uv, frame.truth.ball_uv) <= 2 * tracker.radius:
            errors.append(math.dist(det.uv, frame.truth.ball_uv))
    return len(errors), errors


CASES = {  # every frame JPEG-compressed, as the empty frames of the background are
    # A chrome ball whose rim mirrors the table: a partial blob, under step 10's 0.55 pi r^2.
    "mirrored": (0.001, lambda bg, f, r: _jpeg(_mirrored(bg.mean, f, r), Q)),
    # JPEG alone: speckle glued to the outline makes the blob ragged (roundness fails).
    "jpeg": (0.001, lambda bg, f, r: _jpeg(f.image, Q)),
    # 1/60 s exposure: a moving ball is a streak longer than step 10's box allows.
    "streak": (1 / 60, lambda bg, f, r: _jpeg(f.image, Q)),
}


@pytest.mark.parametrize("case", CASES)
def test_the_disc_search_finds_balls_the_blob_tests_missed(background, case):
    exposure, degrade = CASES[case]
    cam = _camera(exposure)
    make = lambda f, r: degrade(background, f, r)  # noqa: E731
    before, _ = _scores(background, cam, make, disc_search=False)
    after, errors = _scores(background, cam, make, disc_search=True)
    assert before <= len(PLACES) - 2, f"{case}: the blob tests alone found {before}"
    assert after >= len(PLACES) - 1, f"{case}: the disc search found {after} of {len(PLACES)}"
    assert np.median(errors) <= 2.0  # px; a streak's centre is the ball at mid-exposure


def test_the_disc_search_finds_nothing_on_an_empty_table(background):
    cam = _camera(1 / 60)
    tp = load_profile("params.yaml").perception.tracker.model_copy(update={"disc_search": True})
    tracker = tracker_for(cam, background, tp)
    found = 0
    for f in cam.empty_frames(12, period_s=0.29):
        tracker.reset()
        found += tracker.track(_jpeg(f.image, Q)).found
    assert found <= 1


def _binary(shape=(60, 80)) -> np.ndarray:
    return np.zeros(shape, np.uint8)


TEST = disc.DiscTest(fill=0.35, ring=0.3, streak_diameters=6.0)


def test_disc_candidates_on_a_crescent_not_on_a_flood_or_speckle():
    r = 8.0
    crescent = _binary()
    cv2.circle(crescent, (40, 30), 8, 255, -1)
    cv2.circle(crescent, (44, 30), 7, 0, -1)  # only a crescent of the disc is foreground
    assert (crescent > 0).mean() * crescent.size < 0.5 * math.pi * r * r
    cands = disc.disc_candidates(crescent, 1, r, TEST, 3)
    assert cands and math.dist(cands[0].point, (40, 30)) <= r
    flood = np.full((60, 80), 255, np.uint8)  # a flasher lighting everything around
    assert disc.disc_candidates(flood, 1, r, TEST, 3) == []
    speckle = np.where(np.random.default_rng(0).random((60, 80)) < 0.05, 255, 0).astype(np.uint8)
    assert disc.disc_candidates(speckle, 1, r, TEST, 3) == []


def test_measure_disc_centres_a_streak_at_mid_exposure_and_refuses_a_bar():
    r = 6.0
    streak = _binary((80, 120))
    cv2.line(streak, (30, 40), (70, 40), 255, int(2 * r))  # a ball blurred from x 30 to 70
    region = (0, 0, 120, 80)
    ball = disc.measure_disc(streak, region, (50, 40), r, TEST, 1.5, streak.shape)
    assert ball is not None and abs(ball.centroid[0] - 50) <= 1 and abs(ball.centroid[1] - 40) <= 1
    bar = _binary((80, 200))
    cv2.line(bar, (10, 40), (190, 40), 255, int(2 * r))  # far longer than any streak
    assert disc.measure_disc(bar, (0, 0, 200, 80), (100, 40), r, TEST, 1.5, bar.shape) is None
