"""dvc stage ``background``: the per-pixel GMM background from N empty-table frames.

Thesis section 4.2.2: before a game the camera captures N = 100 frames of the empty table
(lamps blinking); EM fits K = 2 Gaussians per pixel and channel (eq 4.3). The frames come
from the synthetic overhead camera of params section ``camera``; each frame's general
illumination gain is divided out first (``pipeline.vision.illumination``).
Writes ``datasets/background/model.npz`` (the GMM), ``datasets/background/averaging.npz``
(the eq 4.2 average of the same frames, the tracking evaluation's peer) and
``reports/metrics/background.json``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.vision.background import MIN_SIGMA, AveragingBackground, GMMBackground
from pipeline.vision.illumination import GainCompensated, normalise_frames
from stages._cli import stage_main

MODEL_PATH = Path("datasets/background/model.npz")
AVERAGING_PATH = Path("datasets/background/averaging.npz")
METRICS_PATH = Path("reports/metrics/background.json")


class BackgroundParams(BaseModel):
    """params.yaml ``background:``."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 21
    playfield: str = "default"
    frames: int = Field(100, ge=2)  # N, the thesis' 100
    k_sigma: float = Field(2.5, gt=0)  # foreground beyond this many sigma (thesis: 2.5)
    min_sigma: float = Field(MIN_SIGMA, gt=0)  # a component's sigma floor (MOG2's: 2)
    background_ratio: float = Field(0.9, ge=0, le=1)  # 0: the thesis' one-component rule
    averaging_threshold: float = Field(25.0, gt=0)  # eq 4.2 peer: grey levels
    gi_normalise: bool = True  # divide each frame's GI gain out before fitting


def load_params(path: Path) -> tuple[BackgroundParams, SyntheticCameraParams]:
    """The ``background`` and ``camera`` sections of ``path``, validated."""
    return (
        load_section(path, "background", BackgroundParams),
        load_section(path, "camera", SyntheticCameraParams),
    )


def run(p: BackgroundParams, cam: SyntheticCameraParams, root: Path) -> dict:
    """Render the empty frames, fit both models, write the outputs under ``root``."""
    camera = SyntheticCamera(p.playfield, cam, seed=p.seed)
    t0 = time.perf_counter()
    frames = np.stack([f.image for f in camera.empty_frames(p.frames)])
    render_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    if p.gi_normalise:
        frames = normalise_frames(frames, seed=p.seed)
    gmm = GMMBackground.fit(
        frames, k_sigma=p.k_sigma, background_ratio=p.background_ratio, min_sigma=p.min_sigma
    )
    fit_s = time.perf_counter() - t0  # with the GI normalisation
    avg = AveragingBackground.fit(frames, threshold=p.averaging_threshold)
    gmm.save(root / MODEL_PATH)
    avg.save(root / AVERAGING_PATH)
    # How much of an empty frame each model calls foreground: noise the tracker must absorb.
    # (Other frames of the same camera: another start time, so another GI and lamp phase.)
    held_out = [f.image for f in camera.empty_frames(5, seed=p.seed + 1)]
    false_fg = {}
    for name, model in (("gmm", gmm), ("averaging", avg)):
        test = GainCompensated(model) if p.gi_normalise else model
        fractions = []
        for f in held_out:
            if p.gi_normalise:
                test.begin_frame(f)
            fractions.append(np.count_nonzero(test.foreground(f) == 255) / f[..., 0].size)
        false_fg[name] = float(np.mean(fractions))
    h, w, c = frames.shape[1:]
    m = gmm.mixture
    second = m.weight[0] < gmm.background_ratio
    metrics = {
        "frames": int(frames.shape[0]),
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
    write_json(root / METRICS_PATH, metrics)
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
