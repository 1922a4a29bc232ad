"""dvc stage ``learned_tracker``: a learned ball detector trained on synthetic frames only.

Issue 26, deliverable 3: the TrackNet-style heatmap network of
:mod:`pipeline.vision.learned` is trained on frame triplets rendered through randomised
synthetic cameras (:mod:`pipeline.vision.learned_data`; no real frame anywhere), then scored
beside the loop's own tracker on held-out randomised sessions (other seeds, other playfield
prints; :mod:`pipeline.vision.learned_score`). Reads params ``learned_tracker``, ``loop``
(the playfield, and the perception settings of the tracker it is scored beside),
``background`` (that tracker's GMM) and ``camera`` (the base the randomiser varies). Writes
``datasets/learned_tracker/model.pt`` (the checkpoint: weights, the network settings they
were trained with, a digest), ``reports/details/learned_tracker.json`` (both methods'
figures, the training curve, timings) and ``reports/metrics/learned_tracker.json`` (recall,
precision and median centre error of both, git-tracked).

Deterministic: the same params give the same bytes of the metrics file and of the weights
(seeded streams, one torch thread, ``torch.use_deterministic_algorithms``). At the
params.yaml budget the whole stage takes ~5 CPU minutes on one core (render ~2, train ~2.5,
score ~1), so it keeps no checkpoints while training and a stopped run starts over; a budget
that trains for longer than a working stretch would need save points and a resume
(:class:`pipeline.rl.checkpoint.SavePoints`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import torch

from pipeline.camera.synthetic import SyntheticCameraParams, camera_params
from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.playfield import load_playfield
from pipeline.profile import LoopProfile, load_profile
from pipeline.vision.background import BackgroundParams
from pipeline.vision.learned import save_detector
from pipeline.vision.learned_data import make_triplets
from pipeline.vision.learned_score import score, summarise
from pipeline.vision.learned_train import LearnedTrackerParams, train
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, write_metrics

MODEL_PATH = Path("datasets/learned_tracker/model.pt")
DETAILS_PATH = details_path("learned_tracker")
METRICS_PATH = metrics_path("learned_tracker")
#: What ``dvc exp show`` compares, per method.
HEADLINE_KEYS = ("recall", "precision", "median_error_px")


def load_params(path: Path):
    """The ``learned_tracker`` section, the loop profile, ``background`` and ``camera``."""
    profile = load_profile(path)
    return (
        load_section(path, "learned_tracker", LearnedTrackerParams),
        profile,
        load_section(path, "background", BackgroundParams),
        camera_params(path, profile.camera_hz),
    )


def run(
    p: LearnedTrackerParams,
    profile: LoopProfile,
    bg: BackgroundParams,
    cam: SyntheticCameraParams,
    root: Path,
) -> dict:
    """Render, train, score side by side, write the outputs under ``root``; returns the
    details."""
    cv2.setNumThreads(1)
    pf = load_playfield(profile.playfield)
    t0 = time.perf_counter()
    data = make_triplets(
        pf, cam, p.randomise, p.net.input_size, p.sequences, p.per_camera,
        p.frames_per_sequence, p.seed, progress=p.progress,
    )  # fmt: skip
    render_s = time.perf_counter() - t0
    detector, history = train(p, data)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # scored (and timed) on one core, as the loop would run it
    try:
        t0 = time.perf_counter()
        rows = score(
            pf, cam, p.randomise, detector, p.held_out_sequences, p.per_camera,
            p.frames_per_sequence, p.seed, profile.perception, bg, p.background_frames,
            progress=p.progress,
        )  # fmt: skip
        score_s = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    methods = summarise(rows)
    sizes = rows.drop_duplicates("sequence")[["width", "height"]].value_counts()
    details = {
        "methods": methods,
        "held_out": {
            "sequences": p.held_out_sequences,
            "sessions": int(rows["session"].nunique()),
            "sizes": {f"{w}x{h}": int(n) for (w, h), n in sizes.items()},
        },
        "training": {
            "sequences": p.sequences,
            "render_s": render_s,
            **history,
        },
        "score_s": score_s,
        "net": p.net.model_dump(mode="json"),
    }
    extra = {
        "seed": p.seed,
        "steps": p.steps,
        "sequences": p.sequences,
        "final_loss": history["final_loss"],
        "held_out_recall": methods["learned"]["recall"],
    }
    save_detector(root / MODEL_PATH, detector.net, p.net, extra)
    write_json(root / DETAILS_PATH, details)
    write_metrics(root / METRICS_PATH, headline(details))
    return details


def headline(details: dict) -> dict:
    """Both methods' recall, precision and median centre error (px) on the held-out frames."""
    return {name: {k: m[k] for k in HEADLINE_KEYS} for name, m in details["methods"].items()}


def _print(details: dict) -> None:
    t = details["training"]
    print(
        f"learned_tracker: {t['triplets']} training triplets rendered in {t['render_s']:.0f} s, "
        f"{t['steps']} steps in {t['train_s']:.0f} s (loss {t['final_loss']:.4f})"
    )
    for name, m in details["methods"].items():
        err = m["median_error_px"]
        print(
            f"learned_tracker {name}: recall {m['recall'] or 0:.2%}, precision "
            f"{m['precision'] or 0:.2%}, median error "
            f"{err if err is not None else float('nan'):.2f} px over {m['visible_frames']} "
            f"frames with a ball ({m['ms_median']:.2f} ms a frame)"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.learned_tracker [--params FILE] [--root DIR]``."""
    return stage_main(
        "learned_tracker", __doc__, argv, lambda a: run(*load_params(a.params), a.root), _print
    )


if __name__ == "__main__":
    sys.exit(main())
