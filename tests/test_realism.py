"""The synthetic camera's realism knobs (pipeline/camera/realism.py, issue 26): all off, the
frames are the committed renderer's byte for byte; each knob, on alone, changes the frames
the way its docstring says; the randomiser is seeded and stays in its ranges; a bad value is
refused naming the key."""

from __future__ import annotations

import hashlib
import math

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.camera import realism as rl
from pipeline.camera.realism_samples import ball_radius_px, foreground_fraction
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams, camera_params
from pipeline.sim import events as ev
from pipeline.sim.game import PinballGame

W, H = 480, 270  # small: every camera here builds in well under a second
# Clean frames (no noise, GI drift or shake) for the knobs measured against a reference.
CLEAN = {"noise_sigma": 0.0, "gi_amplitude": 0.0, "shake_px": 0.0}


def _cam(seed: int = 1, width: int = W, height: int = H, **kw) -> SyntheticCamera:
    return SyntheticCamera(
        "default", SyntheticCameraParams(width=width, height=height, **kw), seed=seed
    )


def _digest(image: np.ndarray) -> str:
    return hashlib.sha256(image.tobytes()).hexdigest()[:16]


def _default_frames(cam: SyntheticCamera) -> dict[str, str]:
    """Hashes of a shot (20 frames, a flip in it), empty frames, stills and a noise stream."""
    game = PinballGame("default", seed=1)
    game.place_ball((0.18, 0.52), (-0.4, -0.3))
    shot = []
    for k in range(20):
        if k == 8:
            game.press("left")
            game.press("right")
        if k == 14:
            game.release("left")
            game.release("right")
        game.advance(1 / cam.params.fps)
        if not game.ball_in_play:
            game.place_ball((0.18, 0.52), (-0.4, -0.3))
        shot.append(_digest(cam.capture(game).image))
    empty = [_digest(f.image) for f in cam.empty_frames(5, seed=7, period_s=0.3)]
    stills = [_digest(cam.ball_frame((0.1, 0.4, 1.0, -0.5), t).image) for t in (1.0, 2.5)]
    with cam.noise_stream(5):
        stream = _digest(cam.ball_frame((0.2, 0.3, 0, 0), 3.0).image)
    return {"shot": shot, "empty": empty, "stills": stills, "stream": stream}


# What the committed renderer (HEAD d617fda, before the realism knobs) gives for
# _default_frames at 320x180, camera seed 3: measured from a `git worktree` of it.
HEAD_320x180 = {
    "shot": ("a1af61924bcf1c85", "f63bf4d506378bcf"),  # first and last of the 20
    "empty": ("a0d913e6c84220bd", "b0c57f8324aa0b68"),
    "stills": ("fb850ce09318b2d9", "09842f0c57c3f7bf"),
    "stream": "af0bfab94d581e57",
}


def test_the_default_camera_renders_the_committed_renderers_frames():
    got = _default_frames(_cam(seed=3, width=320, height=180))
    assert (got["shot"][0], got["shot"][-1]) == HEAD_320x180["shot"]
    assert (got["empty"][0], got["empty"][-1]) == HEAD_320x180["empty"]
    assert tuple(got["stills"]) == HEAD_320x180["stills"]
    assert got["stream"] == HEAD_320x180["stream"]


# Every knob off, each in its own way, with its other settings far from their defaults:
# an off knob must not leak into the frames through a setting it only uses when on.
KNOBS_OFF = {
    "mirror": {"enabled": False, "reflectance": 0.2, "room_level": 250, "highlight_gain": 3},
    "sensor": {"lens_blur_px": 0, "full_well_e": 0, "read_noise_e": 50},
    "shutter": {"row_time_s": 0},
    "compression": {"jpeg_quality": 0, "h264_crf": -1},
    "colour": {"light_k": 0, "white_balance_k": 2000},
    "flicker": {"depth": 0, "mains_hz": 60},
    "game_lights": {"insert_hold_s": 0, "flasher_s": 0, "insert_reach_m": 0.5},
    "hands": {"period_s": 0, "duty": 0.9},
    "art": {"features_per_m2": 0, "size_m": (0.01, 0.05)},
}


def test_every_knob_off_gives_the_bytes_of_a_camera_without_realism_keys():
    plain = _default_frames(_cam(seed=3, width=320, height=180))
    off = _default_frames(_cam(seed=3, width=320, height=180, preset="none", realism=KNOBS_OFF))
    assert off == plain


def test_the_art_detail_busies_the_print_and_only_its_camera():
    plain = _cam(**CLEAN).empty_frames(1, start_s=1.0)[0].image
    busy_cam = _cam(**CLEAN, realism={"art": {"features_per_m2": 800}})
    busy = busy_cam.empty_frames(1, start_s=1.0)[0].image
    # No texture is shared between cameras: one built after the busy one is plain again.
    again = _cam(**CLEAN).empty_frames(1, start_s=1.0)[0].image
    assert np.array_equal(again, plain)

    def edges(img):  # fine detail: mean absolute Laplacian of the grey image
        return float(
            np.abs(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.CV_32F)).mean()
        )

    assert edges(busy) > 1.3 * edges(plain)
    # Features, not a tint: most pixels are as they were.
    assert np.mean(np.abs(busy.astype(int) - plain.astype(int)).max(axis=2) <= 2) > 0.6


def test_the_mirror_lowers_the_foreground_share_of_the_ball_disc():
    # Measured on this test's camera: mirror off 0.99, on 0.95 of pi r^2 (median). Real
    # footage reads ~0.45 (issue 26): the mirror alone does not take the renderer there.
    shares = {}
    for on in (False, True):
        cam = _cam(seed=2, width=640, height=356, realism={"mirror": {"enabled": on}})
        shares[on] = float(np.median(foreground_fraction(cam, balls=10, background_frames=20)))
    assert shares[True] < shares[False] - 0.03, shares


def test_the_mirror_shows_the_table_around_the_ball_in_its_outer_ring():
    """Over the rim (rho 0.8-1) a chrome ball mirrors the table beside it: its colour follows
    the table's from place to place, where the flat environment model's grey does less."""
    ring, table = {False: [], True: []}, []
    for on in (False, True):
        cam = _cam(seed=2, **CLEAN, realism={"mirror": {"enabled": on}}, shadow_strength=0.0)
        for x, y in ((0.03, 0.3), (0.2, 0.45), (0.1, 0.55), (0.25, 0.3), (0.0, 0.45), (0.15, 0.38)):
            f = cam.ball_frame((x, y, 0, 0), 2.0)
            e = cam.empty_frames(1, start_s=2.0)[0].image.astype(np.float64)
            u, v = f.truth.ball_uv
            r = ball_radius_px(cam, (x, y))
            yy, xx = np.mgrid[0:H, 0:W]
            rho = np.hypot(xx - u, yy - v) / r
            ring[on].append(f.image[(rho > 0.8) & (rho < 1.0)].mean(axis=0))
            if on:
                table.append(e[(rho > 1.2) & (rho < 2.5)].mean(axis=0))
    table = np.asarray(table)

    def follows(colours):  # correlation over places and channels, each channel centred
        c = np.asarray(colours) - np.mean(colours, axis=0)
        t = table - table.mean(axis=0)
        return float((c * t).sum() / math.sqrt((c * c).sum() * (t * t).sum()))

    assert follows(ring[True]) > 0.8
    assert follows(ring[True]) > follows(ring[False])


def _spread_along(cam, ball, t):
    """Variance (px^2) along the ball's image motion of how much the frame differs from the
    empty table around the ball (the difference as weight), and the image speed (px/s)."""
    f = cam.ball_frame(ball, t)
    e = cam.empty_frames(1, start_s=t)[0].image
    weight = np.abs(f.image.astype(np.float64) - e).sum(axis=2)
    u, v = f.truth.ball_uv
    x, y, vx, vy = ball
    r = cam.pf.ball.radius
    q = cam.model.project(np.array([[x, y, r], [x + vx * 1e-3, y + vy * 1e-3, r]]))
    direction = (q[1] - q[0]) / np.linalg.norm(q[1] - q[0])
    yy, xx = np.mgrid[0 : weight.shape[0], 0 : weight.shape[1]]
    weight[np.hypot(xx - u, yy - v) > 40] = 0
    along = (xx - u) * direction[0] + (yy - v) * direction[1]
    mean = (weight * along).sum() / weight.sum()
    return float((weight * (along - mean) ** 2).sum() / weight.sum()), float(
        np.linalg.norm(q[1] - q[0]) / 1e-3
    )


def test_the_exposure_draws_a_streak_as_long_as_speed_times_exposure():
    """A box blur of length L adds L^2 / 12 to the ball's spread along its motion."""
    exposure = 1 / 60
    cam = _cam(fps=50, exposure_s=exposure, **CLEAN, shadow_strength=0.0)
    short = _cam(fps=50, exposure_s=1e-4, **CLEAN, shadow_strength=0.0)
    ball = (0.12, 0.4, 1.6, 1.2)
    streak, px_per_s = _spread_along(cam, ball, 2.0)
    still, _ = _spread_along(short, ball, 2.0)
    length = math.sqrt(12 * (streak - still))
    expected = px_per_s * exposure  # the centre's travel during the exposure
    assert expected > 2 * ball_radius_px(cam, ball[:2])  # a streak, longer than the ball
    assert abs(length - expected) <= 0.15 * expected, (length, expected)


def test_the_sensor_noise_grows_with_the_signal():
    fw = 2000.0
    cam = _cam(**CLEAN, realism={"sensor": {"full_well_e": fw, "read_noise_e": 3.0}})
    frames = np.stack([f.image for f in cam.empty_frames(24, period_s=1e-6)]).astype(np.float64)
    mean, var = frames.mean(axis=0).ravel(), frames.var(axis=0, ddof=1).ravel()
    k = 255.0 / fw
    for lo, hi in ((20, 50), (80, 120), (150, 230)):
        sel = (mean >= lo) & (mean < hi)
        assert sel.sum() > 1000
        m = mean[sel].mean()
        expected = m * k + (3.0 * k) ** 2  # Poisson in electrons + read noise, in grey^2
        assert abs(var[sel].mean() / expected - 1) < 0.2, (lo, hi, var[sel].mean(), expected)


def test_jpeg_compression_is_the_codecs_round_trip_with_its_block_artefacts():
    q = 30
    plain = _cam(**CLEAN).ball_frame((0.1, 0.4, 0, 0), 2.0).image
    coded = _cam(**CLEAN, realism={"compression": {"jpeg_quality": q}})
    got = coded.ball_frame((0.1, 0.4, 0, 0), 2.0).image
    ok, buf = cv2.imencode(".jpg", plain, [cv2.IMWRITE_JPEG_QUALITY, q])
    assert ok and np.array_equal(got, cv2.imdecode(buf, cv2.IMREAD_COLOR))

    def blockiness(img):  # steps across 8 px block borders over steps inside the blocks
        d = np.abs(np.diff(img.astype(np.float64), axis=1)).mean(axis=(0, 2))
        border = np.arange(7, d.size, 8)
        return d[border].mean() / np.delete(d, border).mean()

    assert blockiness(got) > 1.15 * blockiness(plain)


def test_h264_needs_pyav_and_says_so_in_one_line():
    try:
        import av  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="pip install av") as e:
            _cam(realism={"compression": {"h264_crf": 28}})
        assert "\n" not in str(e.value)
    else:  # pragma: no cover - PyAV installed: the codec must change the frame
        plain = _cam(**CLEAN).ball_frame((0.1, 0.4, 0, 0), 2.0).image
        got = _cam(**CLEAN, realism={"compression": {"h264_crf": 35}}).ball_frame(
            (0.1, 0.4, 0, 0), 2.0
        )
        assert not np.array_equal(got.image, plain)


def _hand_time(p: rl.HandParams, phases) -> float:
    """A time at which both hands are all the way in."""
    for t in np.arange(0, 4 * p.period_s, 0.01):
        if all(rl.hand_progress(p, float(t), ph) >= 1 for ph in phases):
            return float(t)
    raise AssertionError("no time with both hands in")


def test_hands_cover_the_bottom_corners_only():
    hands = {"period_s": 4.0, "duty": 0.9}
    cam = _cam(**CLEAN, realism={"hands": hands})
    plain = _cam(**CLEAN)
    t_cam = _hand_time(rl.HandParams(**hands), cam._hand_phase)
    t = t_cam - cam.params.clock_offset_s
    a = cam.empty_frames(1, start_s=t)[0].image
    b = plain.empty_frames(1, start_s=t)[0].image
    changed = np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 10
    assert changed.mean() > 0.01  # hands and sleeves in view
    tb = cam.pf.table
    hp = rl.HandParams(**hands)
    corners = cam.model.project(np.array([[tb.x_min, tb.y_min, 0.05], [tb.x_max, tb.y_min, 0.05]]))
    # Within the hand's reach (plus its half width) of a front corner, in pixels.
    px_per_m = ball_radius_px(cam, (0.1, 0.3)) / cam.pf.ball.radius
    reach_px = (hp.reach_m + hp.width_m) * px_per_m * 1.3
    yy, xx = np.nonzero(changed)
    dist = np.min([np.hypot(xx - c[0], yy - c[1]) for c in corners], axis=0)
    assert np.all(dist <= reach_px), float(dist.max() / reach_px)
    both = [np.any(np.hypot(xx - c[0], yy - c[1]) <= reach_px) for c in corners]
    assert all(both)


def test_the_white_balance_casts_the_colour_of_a_warm_light():
    gains = rl.white_balance_gains(rl.ColourParams(light_k=3000, white_balance_k=5500))
    assert gains[1] == pytest.approx(1.0) and gains[2] > 1.2 > 1 / 1.2 > gains[0]
    same = rl.white_balance_gains(rl.ColourParams(light_k=4000, white_balance_k=4000))
    np.testing.assert_allclose(same, 1.0)
    plain = _cam(**CLEAN).empty_frames(1, start_s=1.0)[0].image.astype(np.float64)
    warm = _cam(**CLEAN, realism={"colour": {"light_k": 3000, "white_balance_k": 5500}})
    img = warm.empty_frames(1, start_s=1.0)[0].image.astype(np.float64)
    ok = (plain > 20).all(axis=2) & (plain < 200).all(axis=2)  # no clipping either way
    ratio = (img[ok] + 0.5) / (plain[ok] + 0.5)
    np.testing.assert_allclose(np.median(ratio, axis=0), gains, rtol=0.03)


def test_the_flicker_follows_the_mains_and_bands_the_rows_under_a_rolling_shutter():
    f = {"mains_hz": 50.0, "depth": 0.3}
    glob = _cam(**CLEAN, exposure_s=0.001, realism={"flicker": f})
    plain = _cam(**CLEAN, exposure_s=0.001)
    times = np.linspace(1.0, 1.02, 9)  # two periods of the 100 Hz light
    a = np.array([glob.empty_frames(1, start_s=t)[0].image.mean() for t in times])
    b = np.array([plain.empty_frames(1, start_s=t)[0].image.mean() for t in times])
    fin = glob._finish
    expected = [fin.light_gain(t + glob.params.clock_offset_s) for t in times]
    np.testing.assert_allclose(a / b, expected, rtol=0.02)
    assert max(expected) - min(expected) > 0.4  # the light did swing
    # A rolling shutter reads the rows over 10 ms: a frame shows a full period, as bands.
    roll = _cam(
        **CLEAN, exposure_s=0.001, realism={"flicker": f, "shutter": {"row_time_s": 0.01 / H}}
    )
    img = roll.empty_frames(1, start_s=1.0)[0].image.astype(np.float64)
    ref = plain.empty_frames(1, start_s=1.0)[0].image.astype(np.float64)
    rows = img.mean(axis=(1, 2)) / ref.mean(axis=(1, 2))
    gain = roll._finish.light_gain(1.0 + roll.params.clock_offset_s)
    np.testing.assert_allclose(rows, gain, rtol=0.03)
    assert rows.max() - rows.min() > 0.4


def test_the_rolling_shutter_moves_the_ball_by_its_rows_exposure_time():
    rt = 40e-6
    ball = (0.25, 0.30, 2.5, 0.0)  # playfield x runs down the image rows
    roll = _cam(**CLEAN, realism={"shutter": {"row_time_s": rt}})
    glob = _cam(**CLEAN)
    u0, v0 = glob.ball_frame(ball, 2.0).truth.ball_uv
    f = roll.ball_frame(ball, 2.0)
    u1, v1 = f.truth.ball_uv
    assert math.hypot(u1 - u0, v1 - v0) > 2.5  # px: it did move
    # The row it is drawn on is exposed (row - middle) x rt from the middle row's time: the
    # ball's position then (its column and row both move, with its image velocity).
    x, y, vx, vy = ball
    dt = (v1 - (H - 1) / 2) * rt
    expect = glob.ball_frame((x + vx * dt, y + vy * dt, vx, vy), 2.0).truth.ball_uv
    assert math.dist(expect, (u1, v1)) < 0.05
    # And it is drawn there: the frame is a global shutter's of the ball at that place.
    moved = glob.ball_frame((x + vx * dt, y + vy * dt, vx, vy), 2.0).image.astype(int)
    still = glob.ball_frame(ball, 2.0).image.astype(int)
    img = f.image.astype(int)
    assert np.abs(img - moved).max() <= 3 < np.abs(img - still).max()


def _kicked_frames(cam):
    """Frames of a ball rolled into bumper_1 (one before the kick, then after), and the kick."""
    game = PinballGame("default", seed=3)
    b = next(b for b in cam.pf.bumpers if b.name == "bumper_1")
    game.place_ball((b.center[0], b.center[1] - 0.06), (0.0, 1.2))
    frames = []
    for _ in range(40):
        game.advance(0.01)
        frames.append((game.now, cam.capture(game)))
        kicks = [e for e in game.events if e.kind == ev.KICK and e.element == "bumper_1"]
        if kicks and game.now > kicks[0].t + 0.05:
            return frames, kicks[0], b
    raise AssertionError("the ball did not reach bumper_1")


def test_a_kick_lights_the_flasher_over_the_bumper_for_its_time():
    gl = {"flasher_s": 0.04, "flasher_gain": 1.5, "insert_hold_s": 0.0}
    lit = _cam(**CLEAN, realism={"game_lights": gl})
    frames, kick, b = _kicked_frames(lit)
    plain_frames, _, _ = _kicked_frames(_cam(**CLEAN))
    ((bu, bv),) = lit.model.project(np.array([[*b.center, 0.0]]))
    px_per_m = ball_radius_px(lit, b.center) / lit.pf.ball.radius
    yy, xx = np.mgrid[0:H, 0:W]
    pool = (np.hypot(xx - bu, yy - bv) < 0.1 * px_per_m) & (
        np.hypot(xx - bu, yy - bv) > 0.04 * px_per_m
    )
    for (t, f), (_, g) in zip(frames, plain_frames, strict=True):
        gain = f.image[pool].mean() / g.image[pool].mean()
        if kick.t <= t <= kick.t + gl["flasher_s"]:
            assert gain > 1.3, (t, gain)
        elif t < kick.t or t > kick.t + gl["flasher_s"] + 0.011:
            assert gain < 1.05, (t, gain)


def test_randomised_is_seeded_and_stays_in_its_ranges():
    base = SyntheticCameraParams(width=W, height=H, fps=50)
    a = [rl.randomised(base, np.random.default_rng(9), vary_size=True) for _ in range(2)]
    assert a[0] == a[1]
    draws = [rl.randomised(base, np.random.default_rng(s)) for s in range(40)]
    assert len({d.art_seed for d in draws}) == 40
    for d in draws:
        assert d.preset == "realistic" and d.exposure_s <= 1 / d.fps + 1e-12
        flat = d.model_dump()
        for key, (kind, lo, hi) in rl.RANGES.items():
            if key == "shutter.readout_s":
                key, lo, hi = "shutter.row_time_s", lo / d.height, hi / d.height
            *path, leaf = key.split(".")
            value = (flat["realism"][path[0]] if path else flat)[leaf]
            if kind == "choice":
                assert value in (lo, hi)
            else:
                assert lo - 1e-12 <= value <= hi + 1e-12, (key, value)
    sizes = {(d.width, d.height) for d in (rl.randomised(base, np.random.default_rng(s), True)
                                            for s in range(30))}  # fmt: skip
    assert sizes <= set(rl.SIZES) and len(sizes) >= 3


def test_the_realistic_preset_fills_what_the_params_leave_and_fits_the_frame_period():
    p = SyntheticCameraParams(width=W, height=H, fps=100, preset="realistic")
    assert p.exposure_s == pytest.approx(0.01)  # 1/60 s capped at the 100 Hz frame period
    assert p.realism.mirror.enabled and p.realism.compression.jpeg_quality == 75
    own = SyntheticCameraParams(
        width=W, height=H, preset="realistic", realism={"compression": {"jpeg_quality": 90}}
    )
    assert own.realism.compression.jpeg_quality == 90 and own.realism.mirror.enabled
    assert rl.realistic(SyntheticCameraParams(width=W, height=H)).realism == p.realism


def test_the_params_file_shows_the_preset_and_renders_the_default_camera():
    from pathlib import Path

    p = camera_params(Path(__file__).parents[1] / "params.yaml", 50.0, (W, H))
    assert p.preset == "none" and p.realism == rl.RealismParams()
    assert p == SyntheticCameraParams(**p.model_dump(exclude={"preset", "realism"}))


@pytest.mark.parametrize(
    "camera, key",
    [
        ({"realism": {"sensor": {"full_well_e": -5}}}, "camera.realism.sensor.full_well_e"),
        ({"realism": {"compression": {"jpeg_quality": 101}}}, "camera.realism.compression"),
        ({"realism": {"mirror": {"reflectance": 1.5}}}, "camera.realism.mirror.reflectance"),
        ({"realism": {"flicker": {"deep": 0.1}}}, "camera.realism.flicker.deep"),
        ({"realism": {"art": {"size_m": [0.02, 0.01]}}}, "camera.realism.art"),
        ({"preset": "cinematic"}, "camera.preset"),
    ],
)
def test_a_bad_realism_value_is_refused_naming_its_key(tmp_path, camera, key):
    import yaml

    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"camera": {"width": W, "height": H, **camera}}))
    with pytest.raises(ValueError) as e:
        camera_params(path, 50.0)
    lines = str(e.value).splitlines()
    # One problem, one line that names the key and what is wrong with it.
    named = [line for line in lines if key in line]
    assert len(named) == 1 and len(lines) <= 2, str(e.value)
    assert any(w in named[0] for w in ("got", "must", "did you mean")), named[0]
    with pytest.raises(ValidationError):
        SyntheticCameraParams(**camera)
