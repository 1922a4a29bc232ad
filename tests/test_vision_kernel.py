"""The C vision kernel (pipeline/vision/kernel.c) against the numpy path it replaces: the
same labels bit for bit, the same gains, shifts, centroids and circle fits, the same tracks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from test_tracker import RADIUS, H, W, _gi, geometry, scene

from pipeline.vision import kernel, steps
from pipeline.vision.background import GMMBackground
from pipeline.vision.illumination import GainCompensated
from pipeline.vision.tracker import BallTracker, TrackerParams

needs_c = pytest.mark.skipif(not kernel.COMPILED, reason="the C vision kernel is not built")


@pytest.fixture(scope="module")
def gmm() -> GMMBackground:
    """test_tracker's table with its blinking lamp: two background states, gaps."""
    rng = np.random.default_rng(1)
    return GMMBackground.fit(np.stack([scene(rng, lamp_on=rng.random() < 0.4) for _ in range(100)]))


def test_install_builds_the_vision_kernel():
    # `pip install -e .` (make test, make repro) builds it; without it the tracker runs the
    # numpy path, several times slower.
    assert kernel.COMPILED


def _pair(gmm, monkeypatch) -> tuple[GainCompensated, GainCompensated]:
    """The same model twice: through the C kernel, and through numpy."""
    compiled = GainCompensated(gmm)
    with monkeypatch.context() as m:
        m.setattr(kernel, "COMPILED", False)
        numpy_path = GainCompensated(gmm)
    assert compiled.compiled is not None and numpy_path.compiled is None
    return compiled, numpy_path


def _frames() -> list[np.ndarray]:
    """Frames with all the kernel tells apart: a ball and its shadow, a lit lamp (a second
    background state and a gap), a GI change and a shaken camera."""
    rng = np.random.default_rng(40)
    out = []
    for k, (gain, shift) in enumerate([((1, 1, 1), (0, 0)), ((0.9, 1.0, 1.1), (0, 0)),
                                       ((1.05, 0.95, 1.0), (2, -1))]):  # fmt: skip
        frame = scene(rng, ball=(60.0 + 120 * k, 100.0), lamp_on=k != 1).astype(np.float32)
        yy, xx = np.mgrid[0:H, 0:W]
        frame[np.hypot(xx - 70 - 120 * k, yy - 108) < 1.6 * RADIUS] *= 0.55  # a shadow
        frame = _gi(np.clip(frame, 0, 255), gain)
        out.append(np.roll(frame, shift[::-1], axis=(0, 1)))
    return out


@needs_c
def test_the_c_kernel_tests_a_lit_lamps_shadow_as_the_numpy_path(gmm, monkeypatch):
    """The lit state's reference is scaled by each frame's inverse gain (the lamp is its own
    light), which the C kernel reads from the model's lamp_gain: the same labels as numpy,
    and the shadow over the lit lamp a shadow, frame after frame as the gain changes."""
    from test_tracker import LAMP

    compiled, numpy_path = _pair(gmm, monkeypatch)
    rng = np.random.default_rng(42)
    region = (LAMP[1].start - 12, LAMP[0].start - 10, 60, 45)
    for gain in [(1.22, 0.97, 0.83), (0.85, 1.0, 1.15)]:
        unlit = _gi(scene(rng), gain).astype(np.float32)
        # The lamp's light: the lit colour less the unlit one (the darker background state).
        lamp = np.float32((60, 200, 240)) - np.minimum(*gmm.mixture.mean[:, LAMP[0], LAMP[1]])
        frame = unlit.copy()
        frame[LAMP] += lamp  # a lamp's light adds to the GI's, unscaled
        frame[LAMP] *= 0.55  # the ball's shadow over it
        frame = np.clip(np.rint(frame), 0, 255).astype(np.uint8)
        for m in (compiled, numpy_path):
            m.begin_frame(frame)
        a = compiled.foreground(frame, region)
        assert np.array_equal(a, numpy_path.foreground(frame, region)), gain
        for stride in (2, 4):
            coarse = (compiled.coarse(stride), numpy_path.coarse(stride))
            snapped = steps.snap_region(region, stride, (H, W))
            assert np.array_equal(*(c.region_foreground(frame, snapped) for c in coarse))
        inside = a[LAMP[0].start - region[1] + 1 : LAMP[0].stop - region[1] - 1,
                   LAMP[1].start - region[0] + 1 : LAMP[1].stop - region[0] - 1]  # fmt: skip
        assert np.mean(inside == 127) > 0.9, gain


REGIONS = [(0, 0, W, H), (40, 60, 120, 100), (-10, -7, 60, 50), (W - 30, H - 20, 50, 50),
           (300, 20, 40, 30), (8, 4, 1, 1)]  # fmt: skip


@needs_c
def test_the_c_kernel_labels_as_the_numpy_path(gmm, monkeypatch):
    compiled, numpy_path = _pair(gmm, monkeypatch)
    fixed = geometry().fixed_mask
    ys, xs = np.nonzero(np.random.default_rng(41).random((H, W)) < 0.05)
    samples = (compiled.sampler(xs, ys), numpy_path.sampler(xs, ys))
    labels = 0
    for frame in _frames():
        for m in (compiled, numpy_path):
            m.begin_frame(frame)
        assert np.array_equal(compiled.gain, numpy_path.gain)
        assert compiled.shift == numpy_path.shift
        for region in REGIONS:
            for shadows in (True, False):
                a = compiled.foreground(frame, region, shadows)
                b = numpy_path.foreground(frame, region, shadows)
                assert np.array_equal(a, b), (region, shadows)
                labels += np.count_nonzero(a == 127) + np.count_nonzero(a == 255)
            r = steps.clip_region(region, frame.shape)
            binary = numpy_path.foreground(frame, r)
            binary = steps.apply_mask(steps.threshold(binary, 200, 5), fixed, r)
            assert np.array_equal(compiled.binary(frame, r, 200, 5, [fixed]), binary), region
        for stride in (2, 4):
            fast, slow = compiled.coarse(stride), numpy_path.coarse(stride)
            for region in REGIONS:  # step 9a's strided square, as the tracker's numpy steps
                r = steps.snap_region(region, stride, frame.shape)
                want = slow.region_foreground(frame, r)
                if want is None:  # numpy reads a square the shake moves off the frame in full
                    want = steps.sample(numpy_path.foreground(frame, r), None, stride)
                want = steps.threshold(want, 200, 5) & steps.sample(fixed, r, stride)
                assert np.array_equal(fast.binary(frame, r, 200, 5, [fixed]), want), (r, stride)
            grid = steps.sample(frame, None, stride)
            # Step 9b's whole-frame pass: as the tracker's numpy steps give it.
            want = steps.threshold(slow.foreground(grid), 200, 5)
            want = cv2.bitwise_and(want, np.ascontiguousarray(fixed[::stride, ::stride]))
            assert np.array_equal(fast.acquire(frame, 200, 5, [fixed]), want), stride
        assert np.array_equal(samples[0].foreground(frame), samples[1].foreground(frame))
    assert labels > 1000  # the frames do have foreground and shadows to label


@needs_c
def test_c_centroids_and_circle_fits_agree_with_numpy(monkeypatch):
    rng = np.random.default_rng(42)
    for _ in range(40):
        u, v, r = rng.uniform(20, 40), rng.uniform(20, 40), rng.uniform(6, 12)
        mask = np.zeros((64, 64), np.uint8)
        cv2.circle(mask, (round(u * 4), round(v * 4)), round(r * 4), 255, -1, cv2.LINE_8, 2)
        mask[rng.random(mask.shape) < 0.03] = 255  # noise glued to it
        contour = max(cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0],
                      key=len)  # fmt: skip
        start = (u + rng.normal(0, 2), v + rng.normal(0, 2))
        region = (5, 3, 64, 64)  # the mask is a crop at (5, 3)
        results = []
        for compiled in (True, False):
            monkeypatch.setattr(kernel, "COMPILED", compiled)
            c = steps.refine_centroid(mask, region, (start[0] + 5, start[1] + 3), r)
            fit = steps._fit_circle(contour, start, r, 0.1 * r + 1, min_arc=0.3)
            results.append((c, fit))
        (c1, f1), (c2, f2) = results
        assert np.allclose(c1, c2, rtol=0, atol=1e-9)
        assert (f1 is None) == (f2 is None)
        if f1 is not None:
            assert np.allclose(f1[:2], f2[:2], rtol=0, atol=1e-9) and f1[2] == f2[2]


@needs_c
def test_a_tracker_on_the_c_kernel_tracks_as_on_numpy(gmm, monkeypatch):
    compiled, numpy_path = _pair(gmm, monkeypatch)
    params = TrackerParams(kernel=3, acquire_stride=2)
    trackers = [BallTracker(m, geometry(), params) for m in (compiled, numpy_path)]
    rng = np.random.default_rng(43)
    found = 0
    for k in range(30):
        t = 0.1 * k
        ball = (200 + 120 * math.cos(t), 120 + 60 * math.sin(2 * t)) if k % 10 != 9 else None
        frame = scene(rng, ball=ball, up=("left",) if k % 4 == 0 else (), lamp_on=k % 3 == 0)
        a = trackers[0].track(frame)
        with monkeypatch.context() as m:  # the numpy tracker's centroids and fits too
            m.setattr(kernel, "COMPILED", False)
            b = trackers[1].track(frame)
        assert a.found == b.found and a.flippers_up == b.flippers_up and a.area == b.area
        if a.found:
            found += 1
            assert np.allclose(a.uv, b.uv, rtol=0, atol=1e-9)
    assert found >= 25


@needs_c
def test_a_bare_model_reads_in_c_as_in_numpy(gmm):
    # `rig replay --background FILE` tracks on the saved model itself, without GI
    # compensation: its steps 1-3 run in C too, with the same results as its numpy test.
    fixed = geometry().fixed_mask
    ys, xs = np.nonzero(np.random.default_rng(44).random((H, W)) < 0.05)
    for frame in _frames():
        for region in REGIONS:
            r = steps.clip_region(region, frame.shape)
            want = steps.apply_mask(steps.threshold(gmm.foreground(frame, r), 200, 5), fixed, r)
            assert np.array_equal(gmm.binary(frame, r, 200, 5, [fixed]), want), region
        for stride in (2, 4):
            coarse = gmm.coarse(stride)
            for region in REGIONS:
                r = steps.snap_region(region, stride, frame.shape)
                want = steps.threshold(coarse.region_foreground(frame, r), 200, 5)
                want &= steps.sample(fixed, r, stride)
                assert np.array_equal(coarse.binary(frame, r, 200, 5, [fixed]), want), r
            want = steps.threshold(coarse.foreground(steps.sample(frame, None, stride)), 200, 5)
            want &= np.ascontiguousarray(fixed[::stride, ::stride])
            assert np.array_equal(coarse.acquire(frame, 200, 5, [fixed]), want), stride
        fast = gmm.sampler(xs, ys).foreground(frame)
        assert np.array_equal(fast, gmm.foreground(frame)[ys, xs])
        assert np.count_nonzero(fast) > 0
