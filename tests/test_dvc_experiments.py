"""DVC experiments that compare (issue 21): the headline metrics are git-tracked, so
``dvc exp show`` and ``dvc metrics diff`` show them for a commit and for an experiment.

The whole pipeline runs in a temporary copy of the repository (its own git repository) with
tiny params: a baseline ``dvc repro``, committed, then ``dvc exp run -S train.n_train=40``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from rig.rehearsal import workspace

#: Tiny params, merged into the project's params.yaml: every stage runs, in a minute or two.
TINY = {
    "simulate": {"playfields": ["default"], "games_per_playfield": 1, "max_game_seconds": 10},
    "rl": {
        "seeds": [7],
        "image": {"samples": 400, "save_every": 200, "eval_games": 1},
        "features": {"samples": 300, "save_every": 150, "eval_games": 1},
        "modular": {"samples": 300, "save_every": 150, "eval_games": 1},
        "long_game_s": 2.0,
        "long_game_points": 1,
    },
    "calibrate": {"views": 4},
    # The small camera of tests/test_tracking_stage.py, with its tracker settings.
    "camera": {"width": 512, "height": 285},
    "loop": {
        "perception": {
            "rim_bias": {"samples": 100},
            "tracker": {"kernel": 3, "acquire_stride": 2, "min_blob_area": 4.0},
        }
    },
    "background": {"frames": 10},
    "tracking": {
        "duration_s": 1.0,
        "mog2": {"every": 2, "prime_frames": 10, "threads": 1},
        "randomised": {"sessions": 1, "seconds": 0.5, "empty": 8, "empty_span_s": 3.3},
        "progress": False,
    },
    "learned_tracker": {
        # The smallest budget at which the learned peer finds balls (its precision and
        # error then exist: a headline holds finite numbers only).
        "sequences": 24,
        "per_camera": 4,
        "held_out_sequences": 8,
        "steps": 150,
        "background_frames": 6,
        "progress": False,
    },
    "collect": {
        "train_shots": 48,
        "validation_shots": 6,
        "starts": ["ramp_middle", "cradled"],
        "processes": 1,
    },
    "tune": {"n_jobs": 1, "trials": {"mlp": 2, "svr": 4, "polynomial": 2}, "mlp_epochs": 30},
    "evaluate": {
        "targets": ["A", "D"],
        "shots": {"sac_vs_asac": 1, "models": 1, "oracle": 1, "train_size": 1},
        "train_sizes": [10, 40],
        "processes": 1,
    },
}
MAX_METRIC_COLUMNS = 60  # the goal for `dvc exp show`


def _merge(base: dict, over: dict) -> dict:
    for k, v in over.items():
        base[k] = _merge(base.get(k, {}), v) if isinstance(v, dict) else v
    return base


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    ws = workspace(tmp_path_factory.mktemp("exp") / "ws")
    params = ws / "params.yaml"
    params.write_text(yaml.safe_dump(_merge(yaml.safe_load(params.read_text()), TINY),
                                     sort_keys=False))  # fmt: skip
    venv = Path(sys.executable).parent
    env = {**os.environ, "PATH": f"{venv}{os.pathsep}{os.environ['PATH']}",
           "DVC_NO_ANALYTICS": "1", "SDL_VIDEODRIVER": "dummy", "PYTHONPATH": str(ws)}  # fmt: skip
    git = ["git", "-c", "user.name=test", "-c", "user.email=t@localhost"]

    def run(*cmd, timeout=900):
        p = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=timeout)
        assert p.returncode == 0, f"{' '.join(cmd)}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        return p.stdout

    run("dvc", "repro")
    run(*git, "add", "-A")
    run(*git, "commit", "-q", "-m", "baseline: tiny params")
    baseline = run("git", "rev-parse", "HEAD").strip()
    files = sorted((ws / "reports/metrics").glob("*.json"))
    headline = {f.name: _flat(json.loads(f.read_text())) for f in files}
    run("dvc", "exp", "run", "-n", "n40", "-S", "train.n_train=40")
    return ws, run, baseline, headline


@pytest.mark.slow
def test_headline_metrics_are_few_numbers_and_tracked_by_git(repo):
    ws, run, _, headline = repo
    names = [k for m in headline.values() for k in m]
    assert 20 <= len(names) <= MAX_METRIC_COLUMNS, len(names)
    assert all(isinstance(v, int | float) and math.isfinite(v) for m in headline.values()
               for v in m.values()), headline  # fmt: skip
    # Every headline file is in the baseline commit, none of the details are.
    tracked = run("git", "ls-files", "reports").split()
    assert {f"reports/metrics/{f}" for f in headline} <= set(tracked)
    assert not [f for f in tracked if f.startswith("reports/details/")]
    assert any(f.startswith("reports/plots/") for f in tracked)


@pytest.mark.slow
def test_exp_show_has_every_headline_metric_for_the_commit_and_the_experiment(repo):
    ws, run, baseline, headline = repo
    rows = json.loads(run("dvc", "exp", "show", "--json"))
    commit = next(r for r in rows if r["rev"] == baseline)
    exps = [e for ex in commit.get("experiments") or [] for e in ex["revs"]]
    exp = next(e for e in exps if e["name"] == "n40")
    for row in (commit, exp):
        metrics = row["data"]["metrics"]
        for name, values in headline.items():
            got = _flat(metrics[f"reports/metrics/{name}"]["data"])
            assert set(got) == set(values), (row["rev"], name)
            assert all(isinstance(v, int | float) for v in got.values()), (row["rev"], got)
    columns = {k for m in commit["data"]["metrics"].values() for k in _flat(m["data"])}
    assert len(columns) <= MAX_METRIC_COLUMNS
    assert exp["data"]["params"]["params.yaml"]["data"]["train"]["n_train"] == 40
    got = exp["data"]["metrics"]["reports/metrics/train.json"]["data"]["train_shots"]
    assert got == 80  # 40 per start, 2 starts


@pytest.mark.slow
def test_metrics_diff_shows_the_change(repo):
    ws, run, baseline, _ = repo
    # The workspace holds the experiment's results (dvc exp run ran there).
    diff = json.loads(run("dvc", "metrics", "diff", baseline, "--json"))
    train = diff["reports/metrics/train.json"]
    # Baseline: every usable training shot (of 2 x 48); the experiment: 40 per start.
    assert train["train_shots"]["new"] == 80 < train["train_shots"]["old"] <= 96
    assert "validation_relative_mse.mlp" in train
    assert diff["reports/metrics/evaluate.json"]  # the refitted models aim differently
    text = run("dvc", "metrics", "diff", baseline)
    assert "train_shots" in text and " 80 " in f" {text} "


@pytest.mark.slow
def test_plots_diff_draws_every_declared_curve_for_both_revisions(repo):
    ws, run, baseline, _ = repo
    declared = [next(iter(p)) for p in yaml.safe_load((ws / "dvc.yaml").read_text())["plots"]]
    out = json.loads(run("dvc", "plots", "diff", baseline, "n40", "--json"))
    assert not out.get("errors"), out.get("errors")
    data = out["data"]
    assert set(declared) <= set(data)
    for pid in declared:
        revs = {r for entry in data[pid] for r in entry.get("revisions", [])}
        assert len(revs) == 2 and "n40" in revs, (pid, revs)


def test_headlines_are_rounded_numbers_without_timings(tmp_path):
    from stages import _rl_stage, evaluate
    from stages._outputs import lowest, rounded, write_metrics

    assert rounded({"a": [1 / 3, float("nan")], "b": True, "c": 7}) == {
        "a": [0.333333, None], "b": True, "c": 7}  # fmt: skip
    assert lowest([None, 0.5, float("nan"), 0.25]) == 0.25 and lowest([None]) is None
    details = {
        "hit_rate": {"mlp": {"cradled": {"A": 1.0, "D": 0.5}}},
        "mean_abs_error_in": {"mlp": {"cradled": 0.2}},
        "sac_vs_asac": {
            "hit_rate": {"sac": {"cradled": {"A": 0.4}, "ramp_middle": {"A": 0.9}}},
            "mean_abs_error_in": {"sac": 0.6},
        },
        "wall_s": 17.5,
        "decision_latency_us": {"p50": 60.0},
    }
    got = write_metrics(tmp_path / "m.json", evaluate.headline(details))
    assert _flat(got) == {
        "lowest_hit_rate.mlp.cradled": 0.5,
        "mean_abs_error_in.mlp.cradled": 0.2,
        "sac_vs_asac.lowest_hit_rate.sac": 0.4,
        "sac_vs_asac.mean_abs_error_in.sac": 0.6,
    }
    assert json.loads((tmp_path / "m.json").read_text()) == got
    run = {"name": "r", "samples_per_s": 2000.0, "samples": 100, "history": [
        {"samples": 100, "eval_mean_return": 1.0, "eval_hit_rate": 0.5, "wall_s": 3.0,
         "eval_eps_mean_return": 2.0, "eval_eps_hit_rate": 0.7}], "episodes": []}  # fmt: skip
    result = {"jobs": [{"experiment": "features", "setup": "thesis", "seed": 1,
                        "runs": [run]}]}  # fmt: skip
    # One number per agent and setup: the headline (epsilon) hit rate, mean over seeds.
    assert _rl_stage.headline(result) == {"r": {"final_eval_eps_hit_rate": 0.7}}
    # A run with no finished episode still has its (empty) plot file: dvc plots finds it.
    written = _rl_stage.write_plots(tmp_path / "plots", result)
    assert [p.name for p in written] == ["r.csv", "r_episodes.csv"]
    assert (tmp_path / "plots/r_episodes.csv").read_text().startswith("samples,return")
    assert "wall_s" not in (tmp_path / "plots/r.csv").read_text()


def test_tracking_error_vs_speed_bins_the_frames_by_true_speed():
    import numpy as np
    import pandas as pd

    from stages.tracking import error_vs_speed

    frames = pd.DataFrame({
        "method": ["gmm"] * 4,
        "truth_visible": [True, True, True, False],
        "truth_vx": [0.1, 0.1, 2.5, 0.0],
        "truth_vy": [0.0, 0.0, 0.0, 0.0],
        "found": [True, True, False, True],
        "error_px": [1.0, 2.0, np.nan, 50.0],
    })  # fmt: skip
    df = error_vs_speed(frames, radius_px=10.0, detect_px=3.0)["gmm"]
    assert list(df.speed_mps) == [0.125, 2.5] and list(df.frames) == [2, 1]
    assert list(df.detection_rate) == [1.0, 0.0]
    assert df.centroid_rms_px.iloc[0] == np.sqrt(2.5) and np.isnan(df.centroid_rms_px.iloc[1])
