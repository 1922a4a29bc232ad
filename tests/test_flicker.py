"""Mains flicker under a rolling shutter (pipeline/vision/flicker.py): the GI of each band
of rows measured and divided out, so that a phone's banded frames do not read as
foreground; frames without bands are handed on untouched (the same object, no cost)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.profile import load_profile
from pipeline.vision.background import BackgroundParams, fit_backgrounds
from pipeline.vision.build import compensated
from pipeline.vision.evaluate import tracker_for
from pipeline.vision.flicker import BAND_ROWS, RowBands

W, H = 640, 356


def _camera(depth: float) -> SyntheticCamera:
    # 2 ms exposure: a 100 Hz flicker of 15% leaves +-14% bands across the frame.
    realism = {"flicker": {"depth": depth}, "shutter": {"row_time_s": 20e-6}}
    p = SyntheticCameraParams(width=W, height=H, fps=50.0, exposure_s=0.002, realism=realism)
    return SyntheticCamera("default", p, seed=6)


def _band_means(image: np.ndarray) -> np.ndarray:
    rows = image.astype(np.float32).mean(axis=(1, 2))
    return np.array([rows[b : b + BAND_ROWS].mean() for b in range(0, H - BAND_ROWS, BAND_ROWS)])


@pytest.fixture(scope="module")
def banded():
    # 13 ms apart: every frame at another phase of the 10 ms flicker cycle.
    flat = _camera(0.0).empty_frames(45, seed=2, period_s=0.013)
    frames = _camera(0.15).empty_frames(45, seed=2, period_s=0.013)
    return [f.image for f in flat], [f.image for f in frames]


def test_flat_frames_are_handed_on_untouched():
    cam = SyntheticCamera("default", SyntheticCameraParams(width=W, height=H), seed=3)
    frames = np.stack([f.image for f in cam.empty_frames(25, period_s=0.37)])
    bands = RowBands.from_frames(frames[:20])
    assert bands.enabled
    for f in frames[20:]:
        assert bands.prepare(f) is f


def test_bands_are_measured_and_divided_out(banded):
    flat, frames = banded
    bands = RowBands.from_frames(np.stack(frames[:25]))
    # What the bands are measured against: the fitting frames' median, whose own bands
    # (a median over 25 phases) are what a debanded frame keeps.
    kept = _band_means(np.median(frames[:25], axis=0)) / _band_means(np.median(flat[:25], axis=0))
    for f, ref in zip(frames[25:], flat[25:], strict=True):
        before = _band_means(f) / _band_means(ref)
        assert np.ptp(before) > 0.15  # the flicker's bands
        out = bands.prepare(f)
        assert out is not f
        after = _band_means(out) / _band_means(ref) / kept
        assert np.ptp(after) < 0.05, np.round(after, 3)  # from > 0.15


def test_the_tracker_sees_no_ball_in_banded_empty_frames(banded):
    _, frames = banded
    gmm, _ = fit_backgrounds(np.stack(frames[:25]), BackgroundParams(frames=25), True)
    tp = load_profile("params.yaml").perception.tracker
    counts, foreground = {}, {}
    for deband in (True, False):
        model = compensated(gmm, SimpleNamespace(gi_compensation=True))
        model.bands.enabled = deband
        tracker = tracker_for(_camera(0.15), model, tp)
        found, fg = 0, []
        for f in frames[25:]:
            tracker.reset()
            found += tracker.track(f).found
            f = model.prepare_frame(f)
            model.begin_frame(f)
            fg.append(np.mean(model.foreground(f) == 255))
        counts[deband], foreground[deband] = found, float(np.mean(fg))
    print(counts, foreground)
    assert counts[True] <= 1 and counts[False] > counts[True], counts
    assert foreground[True] < 0.5 * foreground[False], foreground
