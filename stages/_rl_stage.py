"""What the four ``rl_*`` stages share: read ``rl`` params, run an experiment, write outputs."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.rl.experiments import RLParams

RESULTS = Path("datasets/rl")
METRICS = Path("reports/metrics")


def load_params(path: Path) -> RLParams:
    """The ``rl`` section of ``path``, validated; errors name the file and the key."""
    return load_section(path, "rl", RLParams)


def summary(result: dict) -> dict:
    """Final save-point figures of every run: what ``dvc metrics`` shows."""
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


def main(name: str, experiment: Callable[..., dict], argv: Sequence[str] | None = None) -> int:
    """Run ``experiment`` with the params and write ``datasets/rl/<name>/`` and metrics."""
    ap = argparse.ArgumentParser(prog=f"stages.rl_{name}")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--root", type=Path, default=Path("."))
    args = ap.parse_args(argv)
    try:
        p = load_params(args.params)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = args.root / RESULTS / name
    checkpoints = out / "checkpoints"
    shutil.rmtree(checkpoints, ignore_errors=True)  # a stage's outputs are made anew
    result = experiment(p, checkpoints)
    result["params"] = p.model_dump()
    write_json(out / "results.json", result)
    metrics = summary(result)
    metrics.update(result.get("summary", {}))
    write_json(args.root / METRICS / f"rl_{name}.json", metrics)
    print(json.dumps(metrics, indent=1)[:2000])
    return 0
