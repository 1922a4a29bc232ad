"""Small stand-ins for the stage outputs the report draws, for the report's tests.

:func:`labelled_tables` is a labelled shot table and its track table (datasets/labels) of a
few made-up shots per start with straight launches; :func:`rl_results` an RL experiment's
results.json with one run trained under two seeds; :func:`fresh_root` a repository root as a
fresh clone's first stages leave it: the background, calibrate and simulate stages run small
(a 1024x570 camera, 20 background frames, 4 ChArUco views, two 3-s games), plus the two
stand-ins above and the vendored ChArUco photo.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from shotdata import merged, project_params

ROOT = Path(__file__).resolve().parents[1]


def labelled_tables(starts=("cradled", "ramp_middle"), per_start: int = 5, seed: int = 0):
    """(shots, tracks) in the columns the report reads: per shot an approach from the left
    inlane to the bat, a launch along x = beta1 y + beta0 and a short track after it."""
    rng = np.random.default_rng(seed)
    shots, tracks = [], []
    sid = 0
    for start in starts:
        for _ in range(per_start):
            b1, b0 = rng.uniform(0.05, 0.4), rng.uniform(0.02, 0.05)
            n = int(rng.integers(4, 9))
            shots.append({"shot_id": sid, "split": "train", "start": start, "flags": "",
                          "beta1": b1, "beta0": b0, "launch_points": n, "x_F": 0.02,
                          "y_F": 0.0})  # fmt: skip
            t = 0.0
            for k in range(6):  # the approach down the inlane
                tracks.append((sid, t, -0.09 + 0.018 * k, 0.3 - 0.05 * k, "approach"))
                t += 0.02
            for y in np.linspace(0.08, 0.5, n):
                tracks.append((sid, t, b1 * y + b0, y, "launch"))
                t += 0.02
            for k in range(4):
                tracks.append((sid, t, b1 * 0.55 + b0 + 0.01 * k, 0.55 + 0.02 * k, "after"))
                t += 0.02
            sid += 1
    shots = pd.DataFrame(shots)
    tracks = pd.DataFrame(tracks, columns=["shot_id", "t", "x", "y", "phase"])
    return shots, tracks


def rl_results(seeds=(1, 2)) -> dict:
    """A results.json of the features experiment: ``features_none`` under each of ``seeds``
    in the thesis' setup, greedy scores flat at 0, epsilon ones and training returns rising;
    its findings table (no claim: two seeds)."""
    from pipeline.rl.findings import findings

    jobs = []
    for s in seeds:
        rng = np.random.default_rng(s)
        history = [{"samples": n, "eval_mean_return": 0.0, "eval_hit_rate": 0.0,
                    "eval_eps_mean_return": n / 2000, "eval_eps_hit_rate": n / 20000,
                    "eval_mean_flips": 0.0, "train_mean_return": -100 + n / 100}
                   for n in (2000, 4000, 6000)]  # fmt: skip
        episodes = [{"samples": 300 * (k + 1), "return": -120 + 5 * k + rng.normal(0, 5)}
                    for k in range(20)]  # fmt: skip
        runs = [{"name": name, "history": history, "episodes": episodes, "samples": 6000,
                 "samples_per_s": 2000.0}
                for name in ("features_none", "features_field")]  # fmt: skip
        jobs.append({"experiment": "features", "setup": "thesis", "seed": s, "runs": runs,
                     "random": {"hit_rate": 0.1, "mean_return": -110.0}})  # fmt: skip
    params = {"budget": "small", "holding_cost": 0.1}
    return {"jobs": jobs, "params": params, "findings": findings(jobs)}


def fresh_root(root: Path) -> Path:
    """A repository root with the outputs a fresh clone's cheap stages make (see the module
    doc); returns it."""
    from stages import background, calibrate, simulate

    root.mkdir(parents=True, exist_ok=True)
    doc = merged(project_params(), {
        "camera": {"width": 1024, "height": 570},
        "background": {"frames": 20},
        "calibrate": {"views": 4},
        "simulate": {"seed": 3, "playfields": ["default"], "games_per_playfield": 2,
                     "max_game_seconds": 3, "decision_hz": 50},
    })  # fmt: skip
    params = root / "params.yaml"
    params.write_text(yaml.safe_dump(doc, sort_keys=False))
    background.run(*background.load_params(params), root)
    calibrate.run(calibrate.load_params(params), root)
    simulate.run(params, root, processes=1, progress=False)
    shots, tracks = labelled_tables(("cradled", "ramp_lower", "ramp_middle", "ramp_upper"))
    (root / "datasets/labels").mkdir(parents=True, exist_ok=True)
    shots.to_parquet(root / "datasets/labels/shots.parquet")
    tracks.to_parquet(root / "datasets/labels/tracks.parquet")
    (root / "datasets/rl/features").mkdir(parents=True, exist_ok=True)
    (root / "datasets/rl/features/results.json").write_text(json.dumps(rl_results()))
    photo = Path("tests/data/charuco-opencv-tutorial/img_00.jpg")
    (root / photo.parent).mkdir(parents=True, exist_ok=True)
    shutil.copy2(ROOT / photo, root / photo)
    return root
