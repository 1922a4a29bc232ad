"""Chapter 3's claims judged over seeds: the seed bands and the findings table.

A run of the ``rl_*`` stages or of the thesis-budget campaign is one (experiment, setup,
seed) job (:func:`pipeline.rl.experiments.run_job`). Here they are pooled: :func:`flatten`
names each agent's run ``<agent>[+<setup>]_seed<seed>`` so that the report draws the seeds of
one agent and setup as a mean with a band, and :func:`findings` measures each claim once per
seed and gives a verdict only when every seed agrees (issue 22's "several seeds or no claim").

The claims, each as a difference d measured per seed that the thesis says is > 0:

- *the feature agent learns the task* (section 3.5): its target hits per evaluation game over
  the last third of the save points, minus a uniformly random policy's on the same games;
- *the field incentive helps* (Figure 3.4: "brought some stability"): hits per game of the
  field-incentive agent minus the original one's, over the last half of the save points;
- *modular leads early* (Figure 3.8): the modular scheme's long-game score minus the direct
  agent's, at the first compared save point;
- *direct catches up* (Figure 3.8): how much the direct agent gains on the modular scheme from
  the first compared save point to the last, in long-game score.

Each is measured in the headline protocol (``rl.eval_epsilon``, the Nature DQN's) and
greedily. Verdict: *reproduced* if d > 0 for every seed, *reversed* if d < 0 for every seed,
*not reproduced* otherwise; with fewer than :data:`MIN_SEEDS` seeds, *no claim*.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

MIN_SEEDS = 3
PROTOCOLS = {"epsilon": "eval_eps_hit_rate", "greedy": "eval_hit_rate"}


def run_name(name: str, setup: str, seed: int) -> str:
    """The name a run is drawn under: its agent, its setup unless the thesis', its seed."""
    return f"{name}{'' if setup == 'thesis' else '+' + setup}_seed{seed}"


def flatten(jobs: list[dict]) -> list[dict]:
    """Every agent's run of ``jobs``, renamed by :func:`run_name`, in job order."""
    runs = []
    for job in jobs:
        for run in job["runs"]:
            setup, seed = job["setup"], job["seed"]
            runs.append({**run, "name": run_name(run["name"], setup, seed),
                         "agent": run["name"], "setup": setup, "seed": seed})  # fmt: skip
    return runs


def band(values: list[float]) -> dict[str, Any]:
    """Mean, standard deviation, min and max over seeds (NaN-free values only)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not v.size:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            "max": float(v.max()), "n": int(v.size)}  # fmt: skip


def verdict(ds: list[float]) -> str:
    """reproduced / reversed / not reproduced from per-seed differences; no claim below
    :data:`MIN_SEEDS` seeds."""
    if len(ds) < MIN_SEEDS:
        return f"no claim ({len(ds)} seed{'s' if len(ds) != 1 else ''} < {MIN_SEEDS})"
    if all(d > 0 for d in ds):
        return "reproduced"
    if all(d < 0 for d in ds):
        return "reversed"
    return "not reproduced"


def _tail_mean(history: list[dict], key: str, fraction: float) -> float:
    """Mean of ``key`` over the last ``fraction`` of the save points (at least one)."""
    vals = [h[key] for h in history if h.get(key) is not None]
    if not vals:
        return math.nan
    k = max(1, int(round(len(vals) * fraction)))
    return float(np.mean(vals[-k:]))


def _agent(job: dict, name: str) -> dict:
    return next(r for r in job["runs"] if r["name"] == name)


def _long_scores(job: dict, epsilon: bool) -> list[tuple[int, float]]:
    """(samples, modular score - direct score) of a modular job's long games, in order."""
    games = [g for g in job.get("long_games", []) if bool(g["epsilon"]) == epsilon]
    return [(g["samples"], g["modular"]["score"] - g["direct"]["score"]) for g in games]


CLAIMS = (
    ("the feature agent learns the task", "features",
     "target hits per game, last third of the save points, minus a random policy's"),
    ("the field incentive helps", "features",
     "target hits per game, field minus original incentive, last half of the save points"),
    ("modular leads early", "modular",
     "long-game score, modular minus direct, first compared save point"),
    ("direct catches up", "modular",
     "long-game score gained by direct on modular, first to last compared save point"),
)  # fmt: skip


def measure(claim: str, job: dict, protocol: str) -> float:
    """The difference ``d`` of ``claim`` in one seed's job (see the module docstring)."""
    key = PROTOCOLS[protocol]
    if claim == "the feature agent learns the task":
        return _tail_mean(_agent(job, "features_none")["history"], key, 1 / 3) - job[
            "random"]["hit_rate"]  # fmt: skip
    if claim == "the field incentive helps":
        field = _tail_mean(_agent(job, "features_field")["history"], key, 1 / 2)
        return field - _tail_mean(_agent(job, "features_none")["history"], key, 1 / 2)
    diffs = _long_scores(job, protocol == "epsilon")
    if not diffs:
        return math.nan
    if claim == "modular leads early":
        return float(diffs[0][1])
    if claim == "direct catches up":
        return float(diffs[0][1] - diffs[-1][1])
    raise ValueError(f"unknown claim {claim!r}")


def findings(jobs: list[dict]) -> list[dict]:
    """The findings table: per setup and claim, each seed's d in both protocols, their
    band and verdict. Claims whose experiment has no job are left out."""
    rows = []
    setups = list(dict.fromkeys(j["setup"] for j in jobs))
    for setup in setups:
        for claim, experiment, what in CLAIMS:
            mine = [j for j in jobs if j["experiment"] == experiment and j["setup"] == setup]
            if not mine:
                continue
            row = {"setup": setup, "claim": claim, "measure": what,
                   "seeds": [j["seed"] for j in mine]}  # fmt: skip
            for protocol in PROTOCOLS:
                ds = [measure(claim, j, protocol) for j in mine]
                ds_ok = [d for d in ds if math.isfinite(d)]
                row[protocol] = {"per_seed": ds, **band(ds_ok), "verdict": verdict(ds_ok)}
            rows.append(row)
    return rows


def curve_band(runs: list[dict], key: str) -> list[dict]:
    """Per save point of same-named-agent runs (one per seed): samples and the band of
    ``key`` over the seeds: what the plots files hold for ``dvc plots``."""
    by_samples: dict[int, list[float]] = {}
    for run in runs:
        for h in run["history"]:
            if h.get(key) is not None:
                by_samples.setdefault(h["samples"], []).append(h[key])
    return [{"samples": x, **band(v)} for x, v in sorted(by_samples.items())]


def peer_summary(jobs: list[dict]) -> dict:
    """Ours vs SB3 over seeds: per sample (the mean greedy evaluation return over the save
    points) and per wall second (samples/s), each a band; and the ratios of the means."""
    out: dict[str, Any] = {}
    for agent in ("ours", "sb3_dqn"):
        s = [j["summary"][agent] for j in jobs if j["experiment"] == "peer"]
        out[agent] = {
            "mean_eval_return_over_save_points": band(
                [x["mean_eval_return_over_save_points"] for x in s]),
            "final_eval_hit_rate": band([x["final_eval_hit_rate"] for x in s]),
            "samples_per_s": band([x["samples_per_s"] for x in s]),
        }  # fmt: skip
    speeds = [j["summary"]["speed_ratio_ours_over_sb3"] for j in jobs if j["experiment"] == "peer"]
    out["speed_ratio_ours_over_sb3"] = band(speeds)
    return out


TABLE_HEADER = ["claim", "setup", "measure (d, thesis: > 0)", "epsilon: d per seed",
                "epsilon: mean ± sd", "verdict", "greedy: mean ± sd", "greedy verdict"]  # fmt: skip


def mean_sd(b: dict) -> str:
    """``mean ± sd`` of a :func:`band` (``-`` when it has no value)."""
    return "-" if b.get("mean") is None else f"{b['mean']:.2f} ± {b['std']:.2f}"


def table_rows(rows: list[dict]) -> list[list[str]]:
    """The findings table's rows (under :data:`TABLE_HEADER`), for the report and the note."""
    out = []
    for r in rows:
        e, g = r["epsilon"], r["greedy"]
        seeds = ", ".join("-" if not math.isfinite(d) else f"{d:.2f}" for d in e["per_seed"])
        out.append([r["claim"], r["setup"], r["measure"], seeds, mean_sd(e), e["verdict"],
                    mean_sd(g), g["verdict"]])  # fmt: skip
    return out


PEER_HEADER = ["agent", "samples/s", "mean greedy return over save points", "final hits/game"]


def peer_rows(summary: dict) -> list[list[str]]:
    """The rows of :func:`peer_summary` under :data:`PEER_HEADER`, each figure mean ± sd."""
    keys = ("samples_per_s", "mean_eval_return_over_save_points", "final_eval_hit_rate")
    return [[agent, *(mean_sd(summary[agent][k]) for k in keys)] for agent in ("ours", "sb3_dqn")]
