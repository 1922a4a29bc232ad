"""The thesis-budget runs of chapter 3 (``make thesis-budget``) and the holding-cost sweep
(``make holding-sweep``): hours of CPU, kept as small JSON files that git tracks.

Every (experiment, setup, seed) run of :func:`pipeline.rl.experiments.jobs` at the thesis
budget is one file, ``reports/thesis-budget/rl_<experiment>/<setup>_seed<seed>.json``: the
save-point curves of its agents (greedy and epsilon evaluations, the training episodes'
mean return), its long games, the random baseline, and what made it (commit, the ``rl``
params, their digest). No weights, no per-episode rows. A file is written atomically when
its run is done, so an interrupted campaign resumes where it stopped: a run whose file is
there, reads back, and was made under the same params is kept; only the others run (the
run in progress starts again, from its seed: the result is the same). The report reads
these files and draws them when present.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from pipeline.cli import OneLineParser
from pipeline.io import read_json, write_json
from pipeline.params import load_section
from pipeline.provenance import git_commit
from pipeline.rl.experiments import (
    ABLATED,
    EXPERIMENTS,
    SETUPS,
    RLParams,
    config,
    job_worker,
    jobs,
)
from pipeline.rl.findings import (
    PEER_HEADER,
    TABLE_HEADER,
    findings,
    mean_sd,
    peer_rows,
    peer_summary,
    table_rows,
)
from pipeline.rl.parallel import run_parallel

OUT = Path("reports/thesis-budget")
# What the campaign runs, in this order (the peer last: its "ours" run is the features'
# original-incentive agent again, next to SB3's).
CAMPAIGN = ("features", "modular", "peer")
SWEEP_FILE = "holding_sweep.json"


def thesis(p: RLParams, budget: str = "thesis") -> RLParams:
    """The params at the thesis budget (or at ``budget``: ``small`` tries the campaign out
    in minutes)."""
    return p.model_copy(update={"budget": budget})


# What does not shape a thesis-budget run: the small budget's sizes, the processes, the sweep.
NOT_SHAPING = {"workers", "image", "features", "modular", "long_game_s", "long_game_points",
               "holding_sweep"}  # fmt: skip


def params_digest(p: RLParams) -> str:
    """A short sha256 of the ``rl`` params that shape a run at ``p``'s budget (at the thesis
    budget, all but :data:`NOT_SHAPING`): a run made under other ones is not kept."""
    shaping = p.model_dump(exclude=NOT_SHAPING if p.budget == "thesis" else {"workers"})
    text = json.dumps(shaping, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def job_path(out: Path, job: tuple[str, str, int]) -> Path:
    experiment, setup, seed = job
    return Path(out) / f"rl_{experiment}" / f"{setup}_seed{seed}.json"


def compact(result: dict) -> dict:
    """A run's result without what git should not hold: per-episode rows (the save points
    keep their mean training return) and checkpoint paths."""
    out = dict(result)
    out["runs"] = []
    for run in result["runs"]:
        run = {k: v for k, v in run.items() if k != "episodes"}
        if "config" in run:
            run["config"] = {k: v for k, v in run["config"].items() if k != "checkpoint_dir"}
        out["runs"].append(run)
    return out


def read_done(out: Path, job: tuple[str, str, int], digest: str) -> dict | None:
    """The saved result of ``job`` if it is there, reads back and has ``digest``'s params."""
    path = job_path(out, job)
    if not path.is_file():
        return None
    try:
        doc = read_json(path, "thesis-budget result", expect=dict)
    except ValueError as e:
        print(f"campaign: {e}; running it again", file=sys.stderr)
        return None
    if doc.get("params_digest") != digest or tuple(doc.get("job", ())) != tuple(job):
        print(f"campaign: {path} was made under other params; running it again",
              file=sys.stderr)  # fmt: skip
        return None
    return doc


def run_campaign(p: RLParams, out: Path = OUT, experiments: Sequence[str] = CAMPAIGN,
                 workers: int | None = None, budget: str = "thesis") -> list[dict]:  # fmt: skip
    """Every thesis-budget run of ``experiments`` not yet in ``out``; returns all of them."""
    p = thesis(p, budget)
    digest = params_digest(p)
    todo = [job for e in experiments for job in jobs(p, e)]
    done = {job: read_done(out, job, digest) for job in todo}
    pending = [job for job in todo if done[job] is None]
    n = workers or p.workers
    print(f"campaign: {len(todo) - len(pending)} of {len(todo)} runs already in {out}; "
          f"running {len(pending)} on {n} processes", file=sys.stderr)  # fmt: skip
    commit = git_commit()

    def save(args, result):
        job = args[1]
        doc = {"job": list(job), "commit": commit, "params_digest": digest,
               "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
               "rl_params": p.model_dump(), **compact(result)}  # fmt: skip
        write_json(job_path(out, job), doc)
        done[job] = doc

    # The peer last, on the features' finished runs: its "ours" is the original-incentive
    # agent of the same seed and setup, so only SB3 trains there.
    first = [job for job in pending if job[0] != "peer"]
    run_parallel(job_worker, [(p.model_dump(), job, None) for job in first], n,
                 on_done=save, desc="thesis-budget runs")  # fmt: skip
    peers = []
    for job in (j for j in pending if j[0] == "peer"):
        made = done.get(("features", job[1], job[2])) or read_done(
            out, ("features", job[1], job[2]), digest)  # fmt: skip
        extra = {}
        if made is not None:
            extra["ours"] = next(r for r in made["runs"] if r["name"] == "features_none")
        peers.append((p.model_dump(), job, None, extra))
    run_parallel(job_worker, peers, n, on_done=save, desc="thesis-budget peer runs")
    return [done[job] for job in todo]


# -- the holding-cost sweep -------------------------------------------------------------------


def sweep_worker(args: tuple[dict, float, int]) -> dict:
    """One (cost, seed) point of the sweep: the direct agent trained with holding cost
    ``cost`` for ``rl.holding_sweep.samples``, then one long game greedily and one with
    ``rl.eval_epsilon``, from its final network."""
    from pipeline.rl.evaluate import greedy_policy
    from pipeline.rl.experiments import _run
    from pipeline.rl.modular import long_game

    params, cost, seed = args
    p = thesis(RLParams.model_validate(params))
    s = p.holding_sweep
    cfg = config(p, p.modular, "features", "direct", seed, decision_hz=p.modular_decision_hz,
                 target_obs=p.modular_target_obs, holding_cost=cost)  # fmt: skip
    cfg = cfg.replace(total_steps=s.samples, save_every=max(s.samples // 4, 1))
    record, _, result = _run(cfg, "direct", None, progress=False)
    policy = greedy_policy(result.q_network)
    games = {}
    for name, eps in (("greedy", 0.0), ("epsilon", p.eval_epsilon)):
        games[name] = long_game(policy, seconds=s.long_game_s, seed=seed + 20_000,
                                playfield=p.playfield, decision_hz=p.modular_decision_hz,
                                epsilon=eps, target_obs=p.modular_target_obs)  # fmt: skip
    return {"cost": cost, "seed": seed, "history": record["history"], "long_games": games}


def choose_cost(points: list[dict], max_held_share: float) -> dict:
    """Per cost, the mean over seeds of the greedy long games' held share and of both
    scores; the chosen cost is the smallest positive one whose held share is at most
    ``max_held_share`` (else the one with the least held share)."""
    by_cost: dict[float, list[dict]] = {}
    for pt in points:
        by_cost.setdefault(pt["cost"], []).append(pt)
    table = []
    for cost, pts in sorted(by_cost.items()):

        def mean(key, game, pts=pts):
            return sum(q["long_games"][game][key] for q in pts) / len(pts)

        seconds = pts[0]["long_games"]["greedy"]["seconds"]
        table.append({"cost": cost, "seeds": [q["seed"] for q in pts],
                      "greedy_held_share": mean("held_s", "greedy") / seconds,
                      "epsilon_held_share": mean("held_s", "epsilon") / seconds,
                      "greedy_score": mean("score", "greedy"),
                      "epsilon_score": mean("score", "epsilon")})  # fmt: skip
    positive = [row for row in table if row["cost"] > 0]
    if not positive:
        raise ValueError("rl.holding_sweep.costs holds no cost > 0 to choose from")
    fits = [row for row in positive if row["greedy_held_share"] <= max_held_share]
    chosen = fits[0] if fits else min(positive, key=lambda r: r["greedy_held_share"])
    return {"table": table, "chosen": chosen["cost"], "rule": (
        f"the smallest cost > 0 at which the greedy direct agent holds a still ball for at "
        f"most {max_held_share:.0%} of its long games (mean over seeds)"
        + ("" if fits else "; none did, so the one with the least holding"))}  # fmt: skip


def run_sweep(p: RLParams, out: Path = OUT, workers: int | None = None) -> dict:
    """The sweep of ``rl.holding_sweep`` at the thesis' hyper-parameters; writes
    ``out/holding_sweep.json`` and returns it."""
    p = thesis(p)
    commit = git_commit()  # what starts the runs (the tree may change while they run)
    s = p.holding_sweep
    args = [(p.model_dump(), c, seed) for c in s.costs for seed in s.seeds]
    points = run_parallel(sweep_worker, args, workers or p.workers, desc="holding sweep")
    doc = {"commit": commit, "params_digest": params_digest(p),
           "rl_params": p.model_dump(), "finished_utc": datetime.now(UTC).isoformat(
               timespec="seconds"), **choose_cost(points, s.max_held_share),
           "points": points}  # fmt: skip
    write_json(Path(out) / SWEEP_FILE, doc)
    return doc


SETUP_ORDER = {setup: i for i, setup in enumerate(SETUPS)}


def load_results(folder: Path = OUT) -> dict | None:
    """The campaign's files in ``folder`` as stage-like results (per experiment: its jobs in
    setup and seed order, the findings over them; the peer's summary) and what made them;
    None when there are none."""
    files = sorted(Path(folder).glob("rl_*/*.json"))
    if not files:
        return None
    docs = [read_json(f, "thesis-budget result", expect=dict) for f in files]
    results: dict[str, dict] = {}
    for exp in CAMPAIGN:
        mine = sorted((d for d in docs if d["experiment"] == exp),
                      key=lambda d: (SETUP_ORDER.get(d["setup"], 9), d["seed"]))  # fmt: skip
        if not mine:
            continue
        res = {"params": mine[0]["rl_params"], "jobs": mine, "findings": findings(mine)}
        if exp == "modular":
            res["long_game_s"] = mine[0]["long_game_s"]
        if exp == "peer":
            res["summary"] = peer_summary(mine)
        results[exp] = res
    made = {"commits": sorted({d["commit"] for d in docs}),
            "digests": sorted({d["params_digest"] for d in docs}),
            "first": min(d["finished_utc"] for d in docs),
            "last": max(d["finished_utc"] for d in docs)}  # fmt: skip
    return {"results": results, "count": len(docs), "made": made}


def findings_markdown(loaded: dict) -> str:
    """The findings table and the peer comparison of :func:`load_results` as Markdown."""

    def md(header, rows):
        return [f"| {' | '.join(header)} |", "|" + "---|" * len(header),
                *(f"| {' | '.join(map(str, r))} |" for r in rows)]  # fmt: skip

    rows = [r for e in ("features", "modular")
            for r in loaded["results"].get(e, {}).get("findings", [])]  # fmt: skip
    lines = md(TABLE_HEADER, table_rows(rows))
    peer = loaded["results"].get("peer")
    if peer:
        sm = peer["summary"]
        ratio = mean_sd(sm["speed_ratio_ours_over_sb3"])
        lines += ["", *md(PEER_HEADER, peer_rows(sm)), "", f"speed ratio ours/SB3: {ratio}"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline.rl.campaign {run,sweep,status}``."""
    ap = OneLineParser(prog="python -m pipeline.rl.campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("what", choices=("run", "sweep", "status", "findings"),
                    help="run: the thesis-budget runs; sweep: the holding-cost sweep; "
                         "status: which runs are done; findings: the findings table of the "
                         "runs in --out, as Markdown")  # fmt: skip
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--only", choices=CAMPAIGN, action="append",
                    help="run only this experiment (repeatable)")  # fmt: skip
    ap.add_argument("--workers", type=int, default=None, help="processes (default rl.workers)")
    ap.add_argument("--budget", choices=("thesis", "small"), default="thesis",
                    help="small: the stages' budget, to try it out in minutes")  # fmt: skip
    a = ap.parse_args(argv)
    if a.workers is not None and a.workers < 1:
        ap.error(f"--workers {a.workers}: must be >= 1")
    if a.out.exists() and not a.out.is_dir():
        ap.error(f"--out {a.out}: is a file, not a folder for the results")
    try:
        p = load_section(a.params, "rl", RLParams)
    except (ValueError, FileNotFoundError) as e:
        print(f"campaign: {e}", file=sys.stderr)
        return 2
    if a.what == "sweep":
        doc = run_sweep(p, a.out, a.workers)
        print(json.dumps({"chosen": doc["chosen"], "table": doc["table"]}, indent=1))
        return 0
    experiments = a.only or CAMPAIGN
    if a.what == "findings":
        loaded = load_results(a.out)
        if loaded is None:
            print(f"campaign: no results in {a.out} (make thesis-budget makes them)",
                  file=sys.stderr)  # fmt: skip
            return 1
        print(findings_markdown(loaded))
        return 0
    if a.what == "status":
        tp = thesis(p, a.budget)
        digest = params_digest(tp)
        for job in (j for e in experiments for j in jobs(tp, e)):
            state = "done" if read_done(a.out, job, digest) else "to run"
            print(f"{job_path(a.out, job)}: {state}")
        return 0
    try:
        run_campaign(p, a.out, experiments, a.workers, a.budget)
    except KeyboardInterrupt:
        print(f"campaign: stopped; finished runs are in {a.out}, a rerun resumes",
              file=sys.stderr)  # fmt: skip
        return 130
    return 0


assert set(CAMPAIGN) <= set(EXPERIMENTS) and set(ABLATED) <= set(CAMPAIGN)


if __name__ == "__main__":
    from pipeline.cli import exit_code

    sys.exit(exit_code("campaign", main))
