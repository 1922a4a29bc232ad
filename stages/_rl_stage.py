"""What the four ``rl_*`` stages share: read ``rl`` params, run an experiment, write outputs.

Each writes ``datasets/rl/<name>/results.json`` (every run's config, history and episodes),
``reports/details/rl_<name>.json`` (final save-point figures and speeds),
``reports/metrics/rl_<name>.json`` (each run's final evaluation return and hit rate,
git-tracked) and, for ``dvc plots``, ``reports/plots/rl_<name>/<run>.csv`` (the learning
curve: evaluation return, hits and the mean training return per save point) and
``<run>_episodes.csv`` (every training episode's return).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.rl.experiments import RLParams
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, plots_dir, write_csv, write_metrics

RESULTS = Path("datasets/rl")
#: A save point's columns in the learning-curve plot files (those a run has).
CURVE_COLUMNS = ("samples", "eval_mean_return", "eval_hit_rate", "eval_mean_flips",
                 "train_mean_return", "epsilon")  # fmt: skip
EPISODE_COLUMNS = ("samples", "return", "length", "target_hits", "flips", "epsilon")


def load_params(path: Path) -> RLParams:
    """The ``rl`` section of ``path``, validated; errors name the file and the key."""
    return load_section(path, "rl", RLParams)


def summary(result: dict) -> dict:
    """Final save-point figures of every run (the stage's details)."""
    out = {}
    for run in result["runs"]:
        last = run["history"][-1]
        out[run["name"]] = {
            "samples": run["samples"],
            "final_eval_mean_return": last.get("eval_mean_return"),
            "final_eval_hit_rate": last.get("eval_hit_rate"),
            "final_eval_mean_flips": last.get("eval_mean_flips"),
            "samples_per_s": run["samples_per_s"],
        }
    return out


def run(name: str, experiment: Callable[..., dict], params: Path, root: Path) -> dict:
    """Run ``experiment`` with the params of ``params``; writes ``datasets/rl/<name>/``, the
    details, metrics and plot files under ``root``, and returns the details."""
    p = load_params(params)
    out = root / RESULTS / name
    checkpoints = out / "checkpoints"
    shutil.rmtree(checkpoints, ignore_errors=True)  # a stage's outputs are made anew
    result = experiment(p, checkpoints)
    result["params"] = p.model_dump()
    write_json(out / "results.json", result)
    details = summary(result)
    details.update(result.get("summary", {}))
    write_json(root / details_path(f"rl_{name}"), details)
    write_metrics(root / metrics_path(f"rl_{name}"), headline(result))
    write_plots(root / plots_dir(f"rl_{name}"), result)
    return details


def headline(result: dict) -> dict:
    """What ``dvc exp show`` compares: each run's final evaluation return and hit rate."""
    return {
        run["name"]: {
            "final_eval_mean_return": run["history"][-1].get("eval_mean_return"),
            "final_eval_hit_rate": run["history"][-1].get("eval_hit_rate"),
        }
        for run in result["runs"]
    }


def write_plots(folder: Path, result: dict) -> list[Path]:
    """Each run's learning curve and training episodes as CSV under ``folder`` (made anew)."""
    shutil.rmtree(folder, ignore_errors=True)
    written = []
    for run in result["runs"]:
        tables = [("", run["history"], CURVE_COLUMNS)]
        if "episodes" in run:  # (SB3's runs have none) also when no episode ended yet
            tables.append(("_episodes", run["episodes"], EPISODE_COLUMNS))
        for suffix, rows, columns in tables:
            df = pd.DataFrame(rows, columns=None if rows else list(columns))
            df = df[[c for c in columns if c in df.columns]]
            written.append(write_csv(folder / f"{run['name']}{suffix}.csv", df))
    return written


def main(name: str, experiment: Callable[..., dict], argv: Sequence[str] | None = None) -> int:
    """Command line of stage ``rl_<name>``: ``experiment`` with the params, its outputs
    written; a bad param is one line on stderr and exit code 2."""
    return stage_main(
        f"rl_{name}",
        f"the rl_{name} stage (thesis chapter 3)",
        argv,
        lambda a: run(name, experiment, a.params, a.root),
        lambda m: print(json.dumps(m, indent=1)[:2000]),
    )
