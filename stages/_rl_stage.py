"""What the four ``rl_*`` stages share: read ``rl`` params, run an experiment over every
seed (and setup: the thesis' and the holding-cost ablation), write outputs.

The (experiment, setup, seed) runs are shared out over ``rl.workers`` processes. Each stage
writes ``datasets/rl/<name>/results.json`` (every job: its runs' config, history and
episodes, and the findings table of :mod:`pipeline.rl.findings`),
``reports/details/rl_<name>.json`` (per agent and setup, the band over seeds of the final
save point's figures and speeds; the findings), ``reports/metrics/rl_<name>.json`` (per agent
and setup, the mean over seeds of the final evaluation return and hit rate, git-tracked)
and, for ``dvc plots``, ``reports/plots/rl_<name>/<agent>[+<setup>].csv`` (per save point
the mean over seeds of the evaluation return and hits, epsilon and greedy, and of the
training return).
"""

from __future__ import annotations

import shutil
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.io import write_json
from pipeline.params import load_section
from pipeline.rl.experiments import RLParams, job_worker, jobs
from pipeline.rl.findings import band, curve_band, findings, flatten, peer_summary
from pipeline.rl.parallel import run_parallel
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, plots_dir, write_csv, write_metrics

RESULTS = Path("datasets/rl")
#: A save point's columns in the learning-curve plot files (those a run has): the mean over
#: the seeds.
CURVE_COLUMNS = ("samples", "eval_eps_mean_return", "eval_eps_hit_rate", "eval_mean_return",
                 "eval_hit_rate", "eval_mean_flips", "train_mean_return", "epsilon")  # fmt: skip
EPISODE_BINS = 50
FINAL = ("eval_eps_mean_return", "eval_eps_hit_rate", "eval_mean_return", "eval_hit_rate",
         "eval_mean_flips")  # fmt: skip


def load_params(path: Path) -> RLParams:
    """The ``rl`` section of ``path``, validated; errors name the file and the key."""
    return load_section(path, "rl", RLParams)


def agents(result: dict) -> dict[str, list[dict]]:
    """The runs of ``result`` by agent and setup (``<agent>[+<setup>]``), one per seed."""
    out: dict[str, list[dict]] = {}
    for run in flatten(result["jobs"]):
        key = run["agent"] + ("" if run["setup"] == "thesis" else f"+{run['setup']}")
        out.setdefault(key, []).append(run)
    return out


def summary(result: dict) -> dict:
    """Per agent and setup, the band over seeds of the final save point's figures and of
    the throughput (the stage's details)."""
    out = {}
    for key, runs in agents(result).items():
        row = {"seeds": [r["seed"] for r in runs], "samples": runs[0]["samples"]}
        for col in FINAL:
            row[f"final_{col}"] = band([r["history"][-1].get(col) for r in runs])
        row["samples_per_s"] = band([r["samples_per_s"] for r in runs])
        out[key] = row
    return out


def run(name: str, experiment: str, params: Path, root: Path) -> dict:
    """Run ``experiment`` over every seed (and setup) with the params of ``params``; writes
    ``datasets/rl/<name>/``, the details, metrics and plot files under ``root``, and returns
    the details."""
    p = load_params(params)
    out = root / RESULTS / name
    checkpoints = out / "checkpoints"
    shutil.rmtree(checkpoints, ignore_errors=True)  # a stage's outputs are made anew
    todo = jobs(p, experiment)
    done = run_parallel(job_worker, [(p.model_dump(), job, str(checkpoints)) for job in todo],
                        p.workers, desc=f"rl_{name}")  # fmt: skip
    result = {"params": p.model_dump(), "jobs": done, "findings": findings(done)}
    if experiment == "peer":
        result["summary"] = peer_summary(done)
    if experiment == "modular":
        result["long_game_s"] = done[0]["long_game_s"]
    write_json(out / "results.json", result)
    details = {"agents": summary(result), "findings": result["findings"]}
    if "summary" in result:
        details["peer"] = result["summary"]
    write_json(root / details_path(f"rl_{name}"), details)
    write_metrics(root / metrics_path(f"rl_{name}"), headline(result))
    write_plots(root / plots_dir(f"rl_{name}"), result)
    return details


def headline(result: dict) -> dict:
    """What ``dvc exp show`` compares, one number per agent and setup: the mean over seeds of
    the final target hits per game in the headline protocol (``rl.eval_epsilon``); the
    cradle agent has no target, its figure is its return (Table 3.5)."""
    out = {}
    for key, row in summary(result).items():
        col = "eval_eps_mean_return" if key.split("+")[0] == "cradle" else "eval_eps_hit_rate"
        if row[f"final_{col}"]["mean"] is None:  # SB3's runs: a greedy evaluation only
            col = col.replace("eps_", "")
        out[key] = {f"final_{col}": row[f"final_{col}"]["mean"]}
    return out


def write_plots(folder: Path, result: dict) -> list[Path]:
    """Per agent and setup, the learning curve's mean over seeds as CSV under ``folder``
    (made anew)."""
    shutil.rmtree(folder, ignore_errors=True)
    written = []
    for key, runs in agents(result).items():
        cols = [c for c in CURVE_COLUMNS[1:] if any(c in h for r in runs for h in r["history"])]
        means = {c: {b["samples"]: b["mean"] for b in curve_band(runs, c)} for c in cols}
        samples = sorted({h["samples"] for r in runs for h in r["history"]})
        rows = [{"samples": x, **{c: means[c].get(x) for c in cols}} for x in samples]
        df = pd.DataFrame(rows, columns=["samples", *cols])
        written.append(write_csv(folder / f"{key}.csv", df))
        if any("episodes" in r for r in runs):  # (SB3's runs keep none)
            written.append(write_csv(folder / f"{key}_episodes.csv", episode_curve(runs)))
    return written


def episode_curve(runs: list[dict], bins: int = EPISODE_BINS) -> pd.DataFrame:
    """The training episodes' return against samples, as the mean over the seeds' episodes
    ending in each of ``bins`` equal spans of samples (one seed's episodes are thousands of
    rows at the thesis budget)."""
    eps = [e for r in runs for e in r.get("episodes") or []]
    if not eps:
        return pd.DataFrame(columns=["samples", "return", "episodes"])
    df = pd.DataFrame(eps)
    top = max(r["samples"] for r in runs)
    span = max(top / bins, 1.0)
    df["bin"] = np.minimum((df["samples"] / span).astype(int), bins - 1)
    g = df.groupby("bin")
    out = pd.DataFrame({"samples": ((g.size().index + 0.5) * span).round().astype(int),
                        "return": g["return"].mean().to_numpy(),
                        "episodes": g.size().to_numpy()})  # fmt: skip
    return out.reset_index(drop=True)


def main(name: str, argv: Sequence[str] | None = None) -> int:
    """Command line of stage ``rl_<name>``: experiment ``name`` over the seeds with the
    params, its outputs written; a bad param is one line on stderr and exit code 2."""
    return stage_main(
        f"rl_{name}",
        f"the rl_{name} stage (thesis chapter 3)",
        argv,
        lambda a: run(name, name, a.params, a.root),
        lambda m: print("\n".join(summary_lines(f"rl_{name}", m))),
    )


def _fmt(b: dict) -> str:
    """A band over seeds as ``mean [min, max]`` (just the mean for one seed)."""
    if b["mean"] is None:
        return "-"
    if b["n"] < 2:
        return f"{b['mean']:.3g}"
    return f"{b['mean']:.3g} [{b['min']:.3g}, {b['max']:.3g}]"


def summary_lines(stage: str, details: dict) -> list[str]:
    """What a stage prints when it is done: one line for the stage, one per agent and setup
    (final evaluation hit rate and return over the seeds, throughput) and the findings'
    verdicts; the whole of it is in ``reports/details/<stage>.json``."""
    rows = details["agents"]
    seeds = sorted({len(r["seeds"]) for r in rows.values()})
    samples = sorted({r["samples"] for r in rows.values()})
    lines = [f"{stage}: {len(rows)} agent/setup run(s) x {'/'.join(map(str, seeds))} seed(s), "
             f"{'/'.join(map(str, samples))} samples each -> {details_path(stage)}"]  # fmt: skip
    for key, r in rows.items():
        proto = "eps" if r["final_eval_eps_hit_rate"]["mean"] is not None else "greedy"
        infix = "eps_" if proto == "eps" else ""
        hits, ret = r[f"final_eval_{infix}hit_rate"], r[f"final_eval_{infix}mean_return"]
        lines.append(f"  {key}: final hit rate {_fmt(hits)}, return {_fmt(ret)} ({proto}), "
                     f"{_fmt(r['samples_per_s'])} samples/s")  # fmt: skip
    verdicts = Counter(
        row[proto]["verdict"].split(" (")[0]
        for row in details.get("findings") or []
        for proto in row
        if isinstance(row[proto], dict) and "verdict" in row[proto]
    )
    if verdicts:
        lines.append("  findings: " + ", ".join(f"{n} {v}" for v, n in sorted(verdicts.items())))
    return lines
