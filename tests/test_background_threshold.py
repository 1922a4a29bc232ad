"""The GMM's threshold from held-out empty frames (background.max_empty_foreground): a
compressed, noisy camera, whose per-pixel sigma a few frames underestimate, gets a higher
k_sigma; the simulated camera of the stages keeps the thesis' 2.5."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.vision.background import BackgroundParams, fit_backgrounds, held_out_k_sigma
from pipeline.vision.illumination import normalise_frames

W, H = 480, 268


def _frames(quality: int | None, noise: float) -> np.ndarray:
    p = SyntheticCameraParams(width=W, height=H, noise_sigma=noise)
    cam = SyntheticCamera("default", p, seed=9)
    out = []
    for f in cam.empty_frames(24, seed=1, period_s=0.413):
        image = f.image
        if quality is not None:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            image = cv2.imdecode(data, cv2.IMREAD_COLOR)
        out.append(image)
    return normalise_frames(np.stack(out))


def test_a_clean_camera_keeps_k_sigma_a_compressed_one_gets_a_higher_one():
    p = BackgroundParams(frames=24, max_empty_foreground=0.03)
    assert held_out_k_sigma(_frames(None, 2.0), p) == p.k_sigma
    k = held_out_k_sigma(_frames(55, 6.0), p)
    assert p.k_sigma < k <= 2 * p.k_sigma


def test_fit_backgrounds_uses_the_held_out_threshold_only_when_asked():
    raw = _frames(55, 6.0)
    fixed, _ = fit_backgrounds(raw, BackgroundParams(frames=24), False)
    held, _ = fit_backgrounds(raw, BackgroundParams(frames=24, max_empty_foreground=0.03), False)
    assert fixed.k_sigma == 2.5 and held.k_sigma > 2.5
    # The same mixture, a wider interval: no pixel the fixed model calls background is
    # foreground to the held-out one.
    test = raw[-1]
    assert np.all((held.foreground(test) == 255) <= (fixed.foreground(test) == 255))
