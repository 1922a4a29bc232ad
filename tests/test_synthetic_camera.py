"""The synthetic overhead camera: frames, timestamps, truth, lamps, shake, determinism."""

import math

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.camera.frame import Frame
from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import overhead_camera
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams, bench, board_print
from pipeline.playfield import load_playfield
from pipeline.sim import events as ev
from pipeline.sim.game import PinballGame

SMALL = dict(width=640, height=356)
# Nothing but geometry: no noise, shadow, glare, GI drift or blur, for exact pixel checks.
CLEAN = dict(
    SMALL,
    noise_sigma=0.0,
    shadow_strength=0.0,
    glare_strength=0.0,
    gi_amplitude=0.0,
    motion_blur=False,
)


@pytest.fixture(scope="module")
def pf():
    return load_playfield("default")


def _game(pf, pos=(0.12, 0.45), vel=(0.2, -0.1), seed=3):
    game = PinballGame(pf, seed=seed)
    game.place_ball(pos, vel)
    return game


def _ball_mask_centroid(with_ball: np.ndarray, without: np.ndarray) -> tuple[float, float]:
    diff = cv2.absdiff(with_ball, without).max(axis=2)
    mask = (diff > 6).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    blob = max(contours, key=cv2.contourArea)
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, [blob], -1, 1, -1)
    m = cv2.moments(filled, binaryImage=True)
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def test_frames_shape_timestamps_counter(pf):
    p = SyntheticCameraParams(**SMALL)
    cam = SyntheticCamera(pf, p, seed=1)
    game = _game(pf)
    frames = []
    for _ in range(4):
        game.advance(1 / p.fps)
        frames.append(cam.capture(game))
    for k, f in enumerate(frames):
        assert isinstance(f, Frame)
        assert f.image.shape == (356, 640, 3) and f.image.dtype == np.uint8
        assert f.counter == k
        assert isinstance(f.t_ns, int)
    steps = np.diff([f.t_ns for f in frames])
    assert (steps == 20_000_000).all()
    # Exposure start on the camera clock: simulation time + offset - half the exposure.
    expect = round((game.now + p.clock_offset_s) * 1e9) - round(p.exposure_s * 0.5e9)
    assert frames[-1].t_ns == expect
    truth = frames[-1].truth
    assert truth.ball_visible and truth.ball_xy == pytest.approx(game.ball_state()[:2])
    assert truth.ball_velocity == pytest.approx(game.ball_state()[2:])
    assert truth.flippers_up == {"left": False, "right": False}
    assert truth.flipper_angles["left"] == pytest.approx(game.flipper_angle("left"))


def test_fps_118(pf):
    p = SyntheticCameraParams(**SMALL, fps=118)
    cam = SyntheticCamera(pf, p, seed=1)
    frames = cam.empty_frames(5)
    steps = np.diff([f.t_ns for f in frames])
    assert np.abs(steps - 1e9 / 118).max() <= 1
    # The rig loop advances the 1 kHz game to each frame's time; stamps follow game.now.
    game = _game(pf)
    stamps = []
    for k in range(1, 5):
        game.advance(round(k * 1000 / 118) / 1000 - game.now)
        stamps.append(cam.capture(game).t_ns)
    np.testing.assert_array_equal(
        np.diff(stamps), np.diff([round(k * 1e9 / 118, -6) for k in range(1, 5)])
    )
    with pytest.raises(ValidationError, match="exceeds the frame period"):
        SyntheticCameraParams(fps=500, exposure_s=0.004)


def test_ball_truth_is_where_the_ball_pixels_are(pf):
    cam_a = SyntheticCamera(pf, SyntheticCameraParams(**CLEAN), seed=2)
    cam_b = SyntheticCamera(pf, SyntheticCameraParams(**CLEAN), seed=2)
    for pos in [(0.12, 0.45), (-0.05, 0.12), (0.25, 0.70), (0.2, -0.05)]:
        with_ball = _game(pf, pos, vel=(0.0, 0.0))
        without = PinballGame(pf, seed=3)
        with_ball.advance(0.01)
        without.advance(0.01)
        fa, fb = cam_a.capture(with_ball), cam_b.capture(without)
        u, v = _ball_mask_centroid(fa.image, fb.image)
        tu, tv = fa.truth.ball_uv
        assert math.hypot(u - tu, v - tv) < 1.0, (pos, (u, v), (tu, tv))
        # The truth is the 3-D ball centre: it is not the projection of its foot point.
        foot = cam_a.model.project(np.array([fa.truth.ball_xy]))[0]
        assert math.hypot(*(foot - (tu, tv))) > 0.5


def test_motion_blur_smears_along_velocity(pf):
    params = dict(CLEAN, exposure_s=0.004)
    sharp = SyntheticCamera(pf, SyntheticCameraParams(**dict(params, motion_blur=False)), seed=2)
    blurred = SyntheticCamera(pf, SyntheticCameraParams(**dict(params, motion_blur=True)), seed=2)
    game = _game(pf, (0.1, 0.4), vel=(0.0, 3.0))  # up the table: +u in the image
    game.advance(0.002)
    ref = PinballGame(pf, seed=3)
    ref.advance(0.002)
    base = sharp.capture(ref).image.astype(float)
    fs, fb = sharp.capture(game), blurred.capture(game)
    tu, tv = fs.truth.ball_uv
    assert fb.truth.ball_uv == fs.truth.ball_uv

    def moments(img):
        # Compositing premultiplied colour over a locally even background makes the signed
        # difference the sharp one convolved with the blur kernel: its mean stays, its
        # variance grows by the kernel's, L^2 / 12 for a box of length L.
        r0, c0 = int(tv) - 25, int(tu) - 25
        wgt = (img[r0 : r0 + 51, c0 : c0 + 51] - base[r0 : r0 + 51, c0 : c0 + 51]).sum(axis=2)
        cols = np.arange(c0, c0 + 51)[None, :]
        mean = (wgt * cols).sum() / wgt.sum()
        return mean, (wgt * (cols - mean) ** 2).sum() / wgt.sum()

    speed_px = (
        np.linalg.norm(
            np.diff(
                sharp.model.project(np.array([[0.1, 0.4, 0.0135], [0.1, 0.401, 0.0135]])), axis=0
            )
        )
        * 1000
        * game.ball_state()[3]
    )
    length = speed_px * 0.004
    assert length > 6
    ms, vs = moments(fs.image.astype(float))
    mb, vb = moments(fb.image.astype(float))
    assert abs(mb - ms) < 0.3 and abs(ms - tu) < 1.0
    assert vb - vs == pytest.approx(length**2 / 12, rel=0.25)


def test_lamps_blink_and_gi_drifts(pf):
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL, noise_sigma=0.0), seed=5)
    frames = cam.empty_frames(100)  # two seconds
    lit = np.array([cam.lamps_lit(f.t_ns / 1e9) for f in frames])
    blinkers = [i for i, lp in enumerate(cam.lamps) if lp.bumper is None]
    assert len(blinkers) >= 8
    assert all(0 < lit[:, i].sum() < len(frames) for i in blinkers)  # each turns on and off
    changes = np.flatnonzero(np.any(lit[1:] != lit[:-1], axis=1))
    k = int(changes[0])
    i = int(np.flatnonzero(lit[k + 1] != lit[k])[0])
    lamp = cam.lamps[i]
    u, v = PlayfieldMapping.from_pose(cam.model).to_pixels(np.array([lamp.center]))[0]
    before = frames[k].image[int(round(v)), int(round(u))].astype(int)
    after = frames[k + 1].image[int(round(v)), int(round(u))].astype(int)
    assert np.abs(after - before).max() > 40
    gi = np.array([cam.gi_colour(t) for t in np.linspace(0, 10, 50)])
    assert np.ptp(gi, axis=0).min() > 0.1  # every channel drifts
    means = np.array([f.image.reshape(-1, 3).mean(axis=0) for f in frames[::20]])
    assert np.ptp(means / means.mean(axis=0), axis=0).max() > 0.005


def test_empty_frames(pf):
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL), seed=1)
    frames = cam.empty_frames(3, seed=9)
    assert [f.counter for f in frames] == [0, 1, 2]
    assert all(not f.truth.ball_visible and f.truth.ball_uv is None for f in frames)
    again = cam.empty_frames(3, seed=9)
    assert all(np.array_equal(a.image, b.image) for a, b in zip(frames, again, strict=True))
    assert not np.array_equal(cam.empty_frames(1, seed=10)[0].image, frames[0].image)
    assert cam.empty_frames(0) == []
    # One frame period apart by default (50 Hz here), or as far apart as asked: a 118 fps
    # camera's background is taken over the thesis' 2 s, so every lamp blinks in it.
    steps = lambda fr: {b.t_ns - a.t_ns for a, b in zip(fr, fr[1:], strict=False)}  # noqa: E731
    assert steps(frames) == {20_000_000}
    fast = SyntheticCamera(pf, SyntheticCameraParams(**SMALL, fps=118), seed=1)
    assert steps(fast.empty_frames(3, seed=9, period_s=0.02)) == {20_000_000}
    assert max(steps(fast.empty_frames(3, seed=9))) < 9_000_000


def test_same_seed_same_frames(pf):
    def run(seed):
        cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL), seed=seed)
        game = _game(pf, vel=(0.5, -1.5))
        out = []
        for _ in range(6):
            game.advance(0.02)
            out.append(cam.capture(game))
        return out

    a, b, c = run(7), run(7), run(8)
    assert all(
        np.array_equal(x.image, y.image) and x.truth == y.truth for x, y in zip(a, b, strict=True)
    )
    assert not all(np.array_equal(x.image, y.image) for x, y in zip(a, c, strict=True))


def _shift(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """Integer (du, dv) with a[v, u] == b[v - dv, u - du] over the interior."""
    m = 8
    best = None
    for dv in range(-4, 5):
        for du in range(-4, 5):
            err = np.abs(
                a[m:-m, m:-m].astype(int)
                - b[m - dv : a.shape[0] - m - dv, m - du : a.shape[1] - m - du]
            ).mean()
            if best is None or err < best[0]:
                best = (err, du, dv)
    assert best[0] < 0.5
    return best[1], best[2]


def test_shake_after_hard_impact_moves_image_and_truth(pf):
    params = SyntheticCameraParams(**dict(CLEAN, shake_px=2.0))
    cam = SyntheticCamera(pf, params, seed=11)
    ref_cam = SyntheticCamera(pf, params, seed=11)
    game = _game(pf, (0.1, 0.4), vel=(0.0, 1.0))  # an open lane: nothing to hit for a while
    game.advance(0.02)
    first = cam.capture(game)
    assert _shift(first.image, ref_cam.capture(game).image) == (0, 0)
    ref_cam.reset()
    # A hard impact as the camera sees it: the velocity reverses between two frames.
    x, y, vx, vy = game.ball_state()
    game.place_ball((x, y), (-vx, -vy))
    game.advance(0.005)
    shaken = cam.capture(game)
    ref_cam.reset()
    still = ref_cam.capture(game)  # a camera that saw no impact
    du, dv = _shift(shaken.image, still.image)
    assert 1 <= max(abs(du), abs(dv)) <= 2
    assert shaken.truth.ball_uv[0] - still.truth.ball_uv[0] == pytest.approx(du, abs=1e-9)
    assert shaken.truth.ball_uv[1] - still.truth.ball_uv[1] == pytest.approx(dv, abs=1e-9)
    # It dies away within a few decay times.
    for _ in range(10):
        game.advance(0.02)
        late = cam.capture(game)
    ref_cam.reset()
    assert _shift(late.image, ref_cam.capture(game).image) == (0, 0)


def test_bumper_kick_moves_skirt_and_shakes(pf):
    params = SyntheticCameraParams(**dict(CLEAN, shake_px=2.0))
    cam = SyntheticCamera(pf, params, seed=1)
    bumper = pf.bumpers[0]
    game = _game(pf, (bumper.center[0], bumper.center[1] - 0.05), vel=(0.0, 1.5))
    frame = None
    for _ in range(30):
        game.advance(0.005)
        frame = cam.capture(game)
        if any(e.kind == ev.KICK and e.element == bumper.name for e in game.events):
            break
    else:
        pytest.fail("the ball never reached the bumper")
    part = cam._parts[bumper.name]
    assert bumper.name in cam._until
    quiet = SyntheticCamera(pf, params, seed=1)
    still = PinballGame(pf, seed=3)
    still.advance(game.now)
    calm = quiet.capture(still)
    du, dv = _shift(frame.image, calm.image)
    box = frame.image[part.r0 + dv - 2 : part.r1 + dv - 2, part.c0 + du - 2 : part.c1 + du - 2]
    ref = calm.image[part.r0 - 2 : part.r1 - 2, part.c0 - 2 : part.c1 - 2]
    assert cv2.absdiff(box, ref).max() > 60  # skirt down and cap lamp flashing


def test_bad_arguments(pf):
    with pytest.raises(ValueError, match="camera model is 2048x1140 but params ask for 640x356"):
        SyntheticCamera(pf, SyntheticCameraParams(**SMALL), model=overhead_camera(pf))
    with pytest.raises(ValueError, match="zero or more"):
        SyntheticCamera(pf, SyntheticCameraParams(**SMALL)).empty_frames(-1)
    with pytest.raises(ValueError, match="period_s"):
        SyntheticCamera(pf, SyntheticCameraParams(**SMALL)).empty_frames(2, period_s=0.0)


def test_full_size_frame(pf):
    cam = SyntheticCamera(pf, seed=0)
    game = _game(pf, (0.0, 0.1), vel=(0.3, 0.3))
    game.press("left")
    game.advance(0.06)
    frame = cam.capture(game)
    assert frame.image.shape == (1140, 2048, 3)
    assert frame.truth.flippers_up["left"] and not frame.truth.flippers_up["right"]
    u, v = frame.truth.ball_uv
    assert 0 <= u < 2048 and 0 <= v < 1140
    gray = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
    # The chrome ball is brighter than the blue playfield around it.
    patch = gray[int(v) - 3 : int(v) + 4, int(u) - 3 : int(u) + 4]
    ring = gray[int(v) - 30 : int(v) + 31, int(u) - 30 : int(u) + 31]
    assert patch.mean() > np.median(ring) + 30


def test_board_print_and_views(pf):
    from pipeline.camera.charuco import BoardSpec

    spec = BoardSpec()
    img = board_print(spec, 50)
    assert img.ndim == 2 and img.shape == (7 * 50 + 50, 5 * 50 + 50)
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL))
    views = cam.charuco_views(spec, count=1, seed=0, distance=(0.4, 0.45))
    assert views[0][1].shape == (356, 640)


@pytest.mark.slow
def test_bench_reports_figures():
    out = bench(frames=12)
    assert out["width"] == 2048 and out["height"] == 1140
    assert out["render_ms_median"] > 0 and out["render_ms_p99"] >= out["render_ms_median"]


def test_params_yaml_section(tmp_path):
    from pathlib import Path

    from pipeline.camera.synthetic import camera_params

    repo = Path(__file__).resolve().parent.parent
    assert camera_params(repo / "params.yaml", 50.0).fps == 50.0  # the loop's rate
    assert camera_params(repo / "params.yaml", 50.0, (512, 285)).width == 512
    bad = tmp_path / "params.yaml"
    bad.write_text("camera:\n  exposure: 0.001\n")
    with pytest.raises(ValueError, match=r"camera\.exposure.*did you mean 'exposure_s'"):
        camera_params(bad, 50.0)
    bad.write_text("camera:\n  fps: 50\n")
    with pytest.raises(ValueError, match=r"camera\.fps.*loop\.camera_hz"):
        camera_params(bad, 50.0)


def test_reseed_repeats_a_sequence(pf):
    cam = SyntheticCamera(pf, SyntheticCameraParams(**SMALL), seed=1)

    def run():
        cam.reseed(42)
        game = _game(pf)
        game.advance(0.02)
        return cam.capture(game)

    a = run()
    cam.capture(_game(pf))  # something else in between
    b = run()
    assert a.counter == b.counter == 0 and np.array_equal(a.image, b.image)
