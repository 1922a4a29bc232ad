"""Background models (thesis section 4.2.2): EM fit, lamp robustness, regions, save/load."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.vision import (
    AveragingBackground,
    FrameError,
    GMMBackground,
    fit_mixture,
    load_background,
)

H, W, N = 64, 96, 100
LAMP = (slice(10, 20), slice(60, 75))  # rows, cols of a lamp insert
LAMP_OFF, LAMP_ON = 60.0, 190.0
BALL_CENTRE, BALL_RADIUS = (40, 30), 6  # (row, col)


def _scene(rng: np.random.Generator, lamp_on: bool) -> np.ndarray:
    """One frame: a smooth gradient playfield with sensor noise and a lamp in a given state."""
    yy, xx = np.mgrid[0:H, 0:W]
    base = np.stack([40 + xx, 60 + yy, 90 + 0.5 * (xx + yy)], axis=-1).astype(np.float64)
    base[LAMP] = LAMP_ON if lamp_on else LAMP_OFF
    frame = base + rng.normal(0.0, 3.0, base.shape)
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    """N empty-table frames; the lamp is on in 40% of them."""
    rng = np.random.default_rng(1)
    return np.stack([_scene(rng, lamp_on=rng.random() < 0.4) for _ in range(N)])


@pytest.fixture(scope="module")
def gmm(frames) -> GMMBackground:
    return GMMBackground.fit(frames)


@pytest.fixture(scope="module")
def averaging(frames) -> AveragingBackground:
    return AveragingBackground.fit(frames, threshold=25.0)


def _with_ball(frame: np.ndarray) -> np.ndarray:
    out = frame.copy()
    yy, xx = np.mgrid[0:H, 0:W]
    disc = (yy - BALL_CENTRE[0]) ** 2 + (xx - BALL_CENTRE[1]) ** 2 <= BALL_RADIUS**2
    out[disc] = 250
    return out


def test_em_recovers_a_known_mixture():
    rng = np.random.default_rng(7)
    n, h, w, c = 5000, 4, 5, 3
    truth_w, truth_mu, truth_sd = (0.7, 0.3), (80.0, 170.0), (4.0, 8.0)
    first = rng.random((n, h, w, c)) < truth_w[0]
    x = np.where(
        first,
        rng.normal(truth_mu[0], truth_sd[0], (n, h, w, c)),
        rng.normal(truth_mu[1], truth_sd[1], (n, h, w, c)),
    )
    # Continuous samples quantised to uint8 add 1/12 to the variance; negligible at these sigmas.
    mix = fit_mixture(np.clip(np.rint(x), 0, 255).astype(np.uint8))
    low = np.argmin(mix.mean, axis=0)[None]  # component order is arbitrary; sort by mean
    pick = lambda a, k: np.take_along_axis(a, low if k == 0 else 1 - low, 0)[0]  # noqa: E731
    for k in (0, 1):
        # Against the generating values, within their sampling error at n = 5000...
        np.testing.assert_allclose(pick(mix.weight, k), truth_w[k], rtol=0.06)
        np.testing.assert_allclose(pick(mix.mean, k), truth_mu[k], rtol=0.01)
        np.testing.assert_allclose(pick(mix.sigma, k), truth_sd[k], rtol=0.06)
    # ...and, tighter, against the statistics of the samples each component really drew.
    np.testing.assert_allclose(pick(mix.weight, 0), first.mean(axis=0), rtol=0.01)
    q = np.clip(np.rint(x), 0, 255)
    mu_first = np.where(first, q, 0).sum(axis=0) / first.sum(axis=0)
    np.testing.assert_allclose(pick(mix.mean, 0), mu_first, rtol=0.005)


def test_unimodal_pixels_get_a_tight_background(gmm):
    # Off the lamp the background component is the noise itself: sigma ~3, not wider.
    sigma = gmm.sigma[40:60, 0:40]
    assert 1.5 < float(np.median(sigma)) < 4.0


@pytest.mark.parametrize("lamp_on", [False, True])
def test_blinking_lamp_is_background_for_gmm_but_not_for_averaging(gmm, averaging, lamp_on):
    frame = _scene(np.random.default_rng(99), lamp_on)
    # 2.5 sigma of Gaussian noise flags ~1.2% per channel, ~4% of pixels over three channels.
    assert gmm.foreground(frame)[LAMP].mean() < 0.1 * 255
    # The average lies between the lamp's two states, far from both.
    assert averaging.foreground(frame)[LAMP].mean() > 0.99 * 255


def test_thesis_literal_rule_keeps_only_the_dominant_lamp_state(frames):
    literal = GMMBackground.fit(frames, background_ratio=0.0)
    off = literal.foreground(_scene(np.random.default_rng(5), lamp_on=False))[LAMP]
    on = literal.foreground(_scene(np.random.default_rng(5), lamp_on=True))[LAMP]
    assert off.mean() < 0.1 * 255 and on.mean() > 0.99 * 255


@pytest.mark.parametrize("model_name", ["gmm", "averaging"])
def test_ball_is_foreground_and_empty_table_is_not(model_name, request):
    model = request.getfixturevalue(model_name)
    empty = _scene(np.random.default_rng(3), lamp_on=False)
    fg = model.foreground(_with_ball(empty))
    r, c = BALL_CENTRE
    ball = fg[r - 3 : r + 4, c - 3 : c + 4]
    assert ball.min() == 255
    # Outside the ball and the lamp, 2.5 sigma of Gaussian noise flags ~1% per channel.
    rest = model.foreground(empty).astype(bool)
    rest[LAMP] = False
    assert rest.mean() < 0.1
    assert fg.dtype == np.uint8 and fg.shape == (H, W)


@pytest.mark.parametrize("model_name", ["gmm", "averaging"])
@pytest.mark.parametrize(
    "region",
    [
        (20, 5, 40, 30),
        (55, 8, 30, 20),
        (74, 10, 9, 9),
        (75, 10, 9, 9),
        (-10, -10, 30, 30),
        (80, 50, 40, 40),
    ],
)
def test_region_equals_cropped_full_frame(model_name, region, request):
    model = request.getfixturevalue(model_name)
    frame = _with_ball(_scene(np.random.default_rng(4), lamp_on=True))
    full = model.foreground(frame)
    x, y, w, h = region
    x0, y0 = max(x, 0), max(y, 0)
    np.testing.assert_array_equal(model.foreground(frame, region), full[y0 : y + h, x0 : x + w])


def test_region_outside_the_frame_is_empty(gmm, frames):
    assert gmm.foreground(frames[0], (500, 500, 10, 10)).shape == (0, 0)


def test_numpy_fallback_matches_opencv(gmm, monkeypatch):
    from pipeline.vision import background

    frame = _with_ball(_scene(np.random.default_rng(6), lamp_on=True))
    fast = gmm.foreground(frame)
    monkeypatch.setattr(background, "cv2", None)
    np.testing.assert_array_equal(gmm.foreground(frame), fast)


@pytest.mark.parametrize("model_name", ["gmm", "averaging"])
def test_save_load_round_trip(model_name, request, tmp_path):
    model = request.getfixturevalue(model_name)
    path = tmp_path / "bg.npz"
    model.save(path)
    loaded = load_background(path)
    assert type(loaded) is type(model)
    for name in ("lower", "upper", "gap_lower", "gap_upper"):
        a, b = getattr(model, name), getattr(loaded, name)
        assert (a is None and b is None) or np.array_equal(a, b)
    frame = _with_ball(_scene(np.random.default_rng(8), lamp_on=True))
    np.testing.assert_array_equal(loaded.foreground(frame), model.foreground(frame))
    assert [p.name for p in tmp_path.iterdir()] == ["bg.npz"]  # no temporary left behind


def test_corrupt_model_file_names_the_file(tmp_path):
    path = tmp_path / "bad.npz"
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        load_background(path)
    np.savez(path, kind=np.array("gmm"))  # missing arrays
    with pytest.raises(ValueError, match="bad.npz"):
        load_background(path)


@pytest.mark.parametrize(
    "frame, message",
    [
        (np.zeros((H, W + 1, 3), np.uint8), r"\(64, 97, 3\), expected \(64, 96, 3\)"),
        (np.zeros((H, W), np.uint8), r"\(64, 96, 1\), expected \(64, 96, 3\)"),
        (np.zeros((H, W, 3), np.float32), "float32, expected uint8"),
        (np.zeros((0, 0, 3), np.uint8), "empty"),
        (None, "missing"),
        (b"\x00" * 10, "bytes"),
    ],
)
def test_bad_frames_raise_clear_errors(gmm, frame, message):
    with pytest.raises(FrameError, match=message):
        gmm.foreground(frame)


def test_bad_training_frames_raise_clear_errors(frames):
    with pytest.raises(FrameError, match="no frames"):
        GMMBackground.fit([])
    with pytest.raises(FrameError, match=r"frame 1 has shape \(64, 95, 3\)"):
        AveragingBackground.fit([frames[0], frames[1][:, :95]])
    with pytest.raises(FrameError, match="uint8"):
        GMMBackground.fit(frames.astype(np.float32))


@pytest.mark.slow
def test_full_size_model_builds():
    # 100 frames of 2048x1140x3: 700 MB as uint8; the fit works in row chunks, so its float32
    # working set stays at a few MB per thread instead of 2.8 GB.
    rng = np.random.default_rng(0)
    h, w = 1140, 2048
    base = rng.integers(20, 230, (h, w, 3), dtype=np.uint8)
    stack = np.empty((100, h, w, 3), np.uint8)
    for i in range(100):
        noise = rng.integers(-3, 4, (h, w, 3), dtype=np.int16)
        stack[i] = np.clip(base + noise, 0, 255).astype(np.uint8)
    model = GMMBackground.fit(stack)
    assert model.shape == (h, w, 3)
    assert model.foreground(stack[0]).mean() < 0.05 * 255


def test_sparse_and_dense_lamp_tests_agree(gmm, monkeypatch):
    # A full frame tests lamp pixels by gather (few of them); a region, densely.
    assert gmm._sparse
    frame = _with_ball(_scene(np.random.default_rng(9), lamp_on=True))
    sparse = gmm.foreground(frame)
    monkeypatch.setattr(gmm, "_sparse", False)
    np.testing.assert_array_equal(gmm.foreground(frame), sparse)
