"""dvc stage ``background``: the per-pixel GMM background from N empty-table frames.

Thesis section 4.2.2: before a game the camera captures N = 100 frames of the empty table
(lamps blinking); EM fits K = 2 Gaussians per pixel and channel (eq 4.3). The frames come
from the synthetic overhead camera of params section ``camera``; each frame's general
illumination gain is divided out first (``pipeline.vision.illumination``).
Writes ``datasets/background/model.npz`` (the GMM), ``datasets/background/averaging.npz``
(the eq 4.2 average of the same frames, the tracking evaluation's peer) and
``reports/details/background.json`` (sizes, timings, the empty-frame foreground share; a
plain output: what experiments compare is the tracking stage's metric). Whether the GI gain
is divided out is the loop profile's ``perception.gi_compensation`` (the tracker then
corrects each frame alike);
``rig background`` fits a real camera's model with the same function.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams, camera_params
from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.profile import LoopProfile, load_profile
from pipeline.vision.background import BackgroundParams, fit_backgrounds
from pipeline.vision.illumination import GainCompensated
from stages._cli import stage_main
from stages._outputs import details_path

__all__ = ["BackgroundParams", "load_params", "run"]

MODEL_PATH = Path("datasets/background/model.npz")
AVERAGING_PATH = Path("datasets/background/averaging.npz")
DETAILS_PATH = details_path("background")


def load_params(path: Path) -> tuple[BackgroundParams, SyntheticCameraParams, LoopProfile]:
    """The ``background`` and ``camera`` sections of ``path`` and the loop profile (its
    playfield and GI switch)."""
    profile = load_profile(path)
    return (
        load_section(path, "background", BackgroundParams),
        camera_params(path, profile.camera_hz),
        profile,
    )


def run(p: BackgroundParams, cam: SyntheticCameraParams, profile: LoopProfile, root: Path) -> dict:
    """Render the empty frames, fit both models, write the outputs under ``root``."""
    gi = profile.perception.gi_compensation
    camera = SyntheticCamera(profile.playfield, cam, seed=p.seed)
    t0 = time.perf_counter()
    frames = np.stack([f.image for f in camera.empty_frames(p.frames)])
    render_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    gmm, avg = fit_backgrounds(frames, p, gi)
    fit_s = time.perf_counter() - t0  # with the GI normalisation and the average
    gmm.save(root / MODEL_PATH)
    avg.save(root / AVERAGING_PATH)
    # How much of an empty frame each model calls foreground: noise the tracker must absorb.
    # (Other frames of the same camera: another start time, so another GI and lamp phase.)
    held_out = [f.image for f in camera.empty_frames(5, seed=p.seed + 1)]
    false_fg = {}
    for name, model in (("gmm", gmm), ("averaging", avg)):
        test = GainCompensated(model) if gi else model
        fractions = []
        for f in held_out:
            if gi:
                f = test.prepare_frame(f)
                test.begin_frame(f)
            fractions.append(np.count_nonzero(test.foreground(f) == 255) / f[..., 0].size)
        false_fg[name] = float(np.mean(fractions))
    h, w, c = gmm.shape
    m = gmm.mixture
    second = m.weight[0] < gmm.background_ratio
    metrics = {
        "frames": int(len(frames)),
        "width": int(w),
        "height": int(h),
        "channels": int(c),
        "render_s": render_s,
        "fit_s": fit_s,
        "k_sigma": gmm.k_sigma,
        "min_sigma": p.min_sigma,
        "background_ratio": gmm.background_ratio,
        "bimodal_fraction": float(second.mean()),  # values whose both components are background
        "gap_fraction": float(np.mean(gmm.gap_lower <= gmm.gap_upper))
        if gmm.gap_lower is not None
        else 0.0,
        "median_sigma": float(np.median(m.sigma[0])),
        "empty_frame_foreground_fraction": false_fg,
    }
    write_json(root / DETAILS_PATH, metrics)
    return metrics


def _print(metrics: dict) -> None:
    print(
        f"background: GMM of {metrics['frames']} frames {metrics['width']}x{metrics['height']} "
        f"in {metrics['fit_s']:.1f} s; empty-frame foreground "
        f"{metrics['empty_frame_foreground_fraction']['gmm']:.3%}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.background [--params FILE] [--root DIR]``."""
    return stage_main(
        "background", __doc__, argv, lambda a: run(*load_params(a.params), a.root), _print
    )


if __name__ == "__main__":
    sys.exit(main())
