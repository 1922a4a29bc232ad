"""dvc stage ``evaluate``: closed-loop shot aiming through the rig's control session (thesis 5.5).

Trials, each over ``targets`` x ``starts`` (shots per cell in ``shots``):

- ``sac_vs_asac``: the MLP with SAC and with A-SAC (thesis Figure 5.16);
- ``models``: the polynomial, SVR and MLP controllers, each with A-SAC (Figures 5.17-5.19 and
  the hit-rate table; 30 shots per cell of 4 targets x 2 starts x 3 models = 720 shots);
- ``oracle``: the oracle controller, the floor no learned controller can beat;
- ``train_size``: the MLP refitted on ``train_sizes`` training shots per start condition
  (hit rate versus training-set size), by :func:`pipeline.models.training.train_all` as
  the train stage fits it.

Every shot runs through :func:`rig.session.control_shot` on the simulator, the code ``rig
control --camera sim`` runs, with the loop profile the controller bundles
(``datasets/models/*.npz``) were trained under, and is judged with that profile's judging.
Recorded ``rig control`` sessions named in ``evaluate.sessions`` are judged alike (rows of
trial ``session``), under the bundles' loop profile. With every trial at 0 shots the stage
only judges the sessions (a real machine's scores): under params.yaml's ``loop``, with no
simulator, no background model and no controller bundle; their hit rates head
``reports/metrics/evaluate.json`` (``sessions``) either way. Every shot's seed derives
from ``evaluate.seed``, its trial, target, start and index (:func:`rig.session.shot_seed`),
so the results (all but the measured latencies) do not depend on the worker count. Writes
``datasets/evaluation/shots.parquet`` (one row per shot,
:data:`pipeline.control.evaluation.SHOTS_SCHEMA`),
``reports/details/evaluate.json`` (hit rates per model, start and target, counts, latencies,
the params, the sessions' figures), ``reports/metrics/evaluate.json`` (the sessions' hit
rates; the lowest hit rate over the targets and the mean |error| per model and start, SAC vs
A-SAC; git-tracked) and
``reports/plots/evaluate/train_size.csv`` (hit rate and mean |error| versus training-set
size, for ``dvc plots``).
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, field_validator

from pipeline.control.evaluation import SHOTS_SCHEMA, hit_rates, judge_shot, summarise
from pipeline.io import atomic_write, read_parquet, write_json
from pipeline.models.bundle import BundleError, load_bundle
from pipeline.params import load_section
from pipeline.profile import LoopProfile, load_profile
from pipeline.shots.schema import STARTS
from pipeline.sim.parallel import run_parallel
from rig.session import ControlTask, control_worker, shot_seed
from stages._cli import stage_main
from stages._outputs import details_path, lowest, metrics_path, plots_dir, write_csv, write_metrics
from stages.collect import check_session_paths, sim_setup
from stages.train import TrainParams, bundle_path, load_best, make_bundle

SHOTS_OUT = Path("datasets/evaluation/shots.parquet")
DETAILS = details_path("evaluate")
METRICS = metrics_path("evaluate")
PLOTS = plots_dir("evaluate")
LABELS_IN = Path("datasets/labels/shots.parquet")
BEST_IN = Path("datasets/tune/best.json")
MODEL_NAMES = ("polynomial", "svr", "mlp")
TARGETS = ("A", "B", "C", "D")


class TrialShots(BaseModel):
    """Shots per target per start of each trial (0 skips the trial)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    sac_vs_asac: Annotated[int, Field(ge=0)] = 20
    models: Annotated[int, Field(ge=0)] = 30
    oracle: Annotated[int, Field(ge=0)] = 10
    train_size: Annotated[int, Field(ge=0)] = 10


class EvaluateParams(BaseModel):
    """params.yaml ``evaluate:``; every field documented there."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    seed: int = 20261215
    targets: Annotated[list[str], Field(min_length=1)] = list(TARGETS)
    starts: Annotated[list[str], Field(min_length=1)] = ["ramp_middle", "cradled"]
    models: Annotated[list[Literal["polynomial", "svr", "mlp"]], Field(min_length=1)] = list(
        MODEL_NAMES
    )
    shots: TrialShots = TrialShots()
    train_sizes: list[Annotated[int, Field(ge=1)]] = [30, 60, 120]  # per start condition
    oracle_step_m: Annotated[float, Field(gt=0, le=0.02)] = 0.003
    processes: Annotated[int, Field(ge=1)] = 2
    sessions: list[str] = []  # recorded `rig control` sessions to judge

    @field_validator("targets")
    @classmethod
    def _known_targets(cls, targets: list[str]) -> list[str]:
        bad = [t for t in targets if t not in TARGETS]
        if bad or len(set(targets)) != len(targets):
            raise ValueError(f"targets must be distinct names from {list(TARGETS)}")
        return targets

    @field_validator("starts")
    @classmethod
    def _known_starts(cls, starts: list[str]) -> list[str]:
        bad = [s for s in starts if s not in STARTS]
        if bad or len(set(starts)) != len(starts):
            raise ValueError(f"starts must be distinct names from {list(STARTS)}, got {starts}")
        return starts

    @field_validator("sessions")
    @classmethod
    def _under_sessions(cls, sessions: list[str]) -> list[str]:
        check_session_paths(sessions, "evaluate.sessions")
        return sessions


def _cells(p: EvaluateParams, trial: str, n: int):
    for target in p.targets:
        for start in p.starts:
            for i in range(n):
                yield target, start, i, shot_seed(p.seed, trial, target, start, i)


def full_train_size(bundle) -> int:
    """Training shots per start condition a bundle's predictor learned from (-1: unknown)."""
    per = bundle.provenance.get("train_shots_per_start")
    return int(per) if per is not None else -1


def make_tasks(p: EvaluateParams, models: dict[str, Path], sized: dict[int, Path],
               n_full: int = -1) -> list[ControlTask]:  # fmt: skip
    """Every shot of the stage; the oracle's (the slowest: it plans on forks) first, so
    that the two workers finish together. ``n_full`` is the training-set size of ``models``."""
    tasks = []
    step = p.oracle_step_m
    for target, start, i, seed in _cells(p, "oracle", p.shots.oracle):
        tasks.append(
            ControlTask("oracle", "oracle", "oracle", target, start, i, seed, None, 0, step)
        )
    for target, start, i, seed in _cells(p, "sac_vs_asac", p.shots.sac_vs_asac):
        for ctl in ("sac", "asac"):
            tasks.append(ControlTask(
                "sac_vs_asac", "mlp", ctl, target, start, i, seed, str(models["mlp"]), n_full
            ))  # fmt: skip
    for target, start, i, seed in _cells(p, "models", p.shots.models):
        for name in p.models:
            tasks.append(ControlTask(
                "models", name, "asac", target, start, i, seed, str(models[name]), n_full
            ))  # fmt: skip
    for target, start, i, seed in _cells(p, "train_size", p.shots.train_size):
        for n, path in sized.items():
            tasks.append(
                ControlTask("train_size", "mlp", "asac", target, start, i, seed, str(path), n)
            )
    return tasks


def size_inputs(p: EvaluateParams, tp: TrainParams, root: Path):
    """(labelled shots, tuned params) the train_size trial refits the MLP on, every one of
    ``train_sizes`` checked against the data first (before any trial runs); None when the
    trial is off."""
    if not p.shots.train_size or not p.train_sizes:
        return None
    from pipeline.models.training import check_per_start

    for f, stage in ((root / LABELS_IN, "label"), (root / BEST_IN, "tune")):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing; run the {stage} stage first")
    shots = read_parquet(root / LABELS_IN, "labelled shot table (stage label)")
    for n in sorted(set(p.train_sizes)):
        check_per_start(shots, n, "evaluate.train_sizes")
    return shots, load_best(root / BEST_IN, tp)


def _fit_sizes(p: EvaluateParams, tp: TrainParams, inputs, tmp: Path,
               profile: LoopProfile) -> dict[int, Path]:  # fmt: skip
    """The MLP fitted on each of ``train_sizes`` training shots per start (train_all, as
    the train stage fits it) on ``inputs`` (:func:`size_inputs`), saved as bundles under
    ``tmp`` for the workers."""
    if inputs is None:
        return {}
    from pipeline.models.training import train_all

    shots, best = inputs
    out = {}
    for n in sorted(set(p.train_sizes)):
        model = train_all(shots, best, n_train=n, seed=tp.seed, names=("mlp",),
                          key="evaluate.train_sizes")["mlp"]  # fmt: skip
        out[n] = tmp / f"mlp_{n}.npz"
        make_bundle("mlp", model, profile, {"train_shots_per_start": n}).save(out[n])
    return out


def bundles_profile(models: dict[str, Path], needed) -> LoopProfile:
    """The loop profile the controller bundles were trained under (one for all of them)."""
    profile, first = None, None
    for name in sorted(needed):
        try:
            b = load_bundle(models[name])
        except FileNotFoundError:
            raise FileNotFoundError(f"{models[name]}: missing; run the train stage first") from None
        except BundleError as e:
            raise ValueError(str(e)) from None
        if profile is None:
            profile, first = b.profile, name
        elif b.profile.digest() != profile.digest():
            raise ValueError(
                f"{models[name]} was trained under another loop profile than {models[first]}: "
                f"{', '.join(profile.differences(b.profile)[:3])}; train them together"
            )
    return profile


def judge_sessions(folders, profile: LoopProfile, against: str = "params.yaml's loop",
                   sessions_of: list | None = None) -> list[dict]:  # fmt: skip
    """Rows of trial ``session``: every shot of the recorded control sessions, judged from
    its recorded frames with ``profile``'s judging (``against`` names whose profile it is),
    as the trials' shots are; ``sessions_of`` gets each row's session folder."""
    from types import SimpleNamespace

    from pipeline.playfield import load_playfield
    from pipeline.shots.sessions import read_control_sessions

    pf = load_playfield(profile.playfield)
    rows = []
    for s in read_control_sessions(folders, profile, against=against):
        r = s["row"]
        frames = [
            SimpleNamespace(t=f["t"], found=f["found"], x=f["x"], y=f["y"]) for f in s["frames"]
        ]
        flip = r["flip_time"] if r["fired"] and r["flip_time"] is not None else math.nan
        judged = judge_shot(
            frames,
            flip,
            math.nan if r["delay_s"] is None else r["delay_s"],
            pf,
            profile.judging,
            r["target"],
        )
        judged.update(
            trial="session", model=r["model"], controller=r["controller"], start=r["start"],
            train_size=-1, index=r["shot"], seed=r["seed"],
            decision_latency_us=r["decision_latency_us"] or math.nan,
        )  # fmt: skip
        rows.append(judged)
        if sessions_of is not None:
            sessions_of.append(s["session"])
    return rows


def session_metrics(rows: list[dict], sessions_of: list[str]) -> dict:
    """The recorded sessions' figures: shots, hits and hit rate over all of them, per
    session, and per model, start and target; the mean |error| (in) of the judged shots."""
    mine = [(r, s) for r, s in zip(rows, sessions_of, strict=True)]

    def rate(group) -> dict:
        hits = sum(bool(r["hit"]) for r, _ in group)
        errors = [abs(r["error_in"]) for r, _ in group if math.isfinite(r["error_in"])]
        return {
            "shots": len(group),
            "fired": sum(bool(r["fired"]) for r, _ in group),
            "hits": hits,
            "hit_rate": hits / len(group) if group else None,
            "mean_abs_error_in": float(np.mean(errors)) if errors else None,
        }

    folders = list(dict.fromkeys(sessions_of))
    return {
        **rate(mine),
        "by_session": {f: rate([(r, s) for r, s in mine if s == f]) for f in folders},
        "hit_rate_by_cell": hit_rates(rows) if rows else {},
    }


def _session_folders(p: EvaluateParams, root: Path) -> list[Path]:
    return [root / s for s in p.sessions]


def run_sessions(p: EvaluateParams, params_path: Path, root: Path) -> dict:
    """Only judge the recorded sessions (every trial at 0 shots): params.yaml's loop profile,
    nothing simulated, no bundle or background model read. Every session is read and checked
    before any output is written."""
    t0 = time.perf_counter()
    profile = load_profile(params_path)
    sessions_of: list[str] = []
    rows = judge_sessions(_session_folders(p, root), profile, sessions_of=sessions_of)
    return _write(p, root, profile, rows, sessions_of, [], np.empty(0), t0)


def run(params_path: Path, root: Path, processes: int | None = None, progress: bool = True) -> dict:
    """Run every trial (and judge the sessions) and write the stage's outputs under ``root``;
    returns the metrics. Every trial at 0 shots: only the sessions (:func:`run_sessions`)."""
    p = load_section(params_path, "evaluate", EvaluateParams)
    tp = load_section(params_path, "train", TrainParams)
    if not any(p.shots.model_dump().values()):
        if not p.sessions:
            raise ValueError(
                f"{params_path}: evaluate.shots are all 0 and no sessions: nothing to do"
            )
        return run_sessions(p, params_path, root)
    models = {name: bundle_path(root, name) for name in MODEL_NAMES}
    needed = set(p.models) if p.shots.models else set()
    needed |= {"mlp"} if p.shots.sac_vs_asac or p.shots.train_size else set()
    if not needed:
        needed = {"mlp"}  # the loop profile of the machine the oracle and sessions run on
    profile = bundles_profile(models, needed)
    sizes = size_inputs(p, tp, root)
    sessions_of: list[str] = []
    against = "the controller bundles' loop"
    # The sessions are read and checked before the trials run (minutes) and anything is written.
    session_rows = (
        judge_sessions(_session_folders(p, root), profile, against, sessions_of)
        if p.sessions
        else []
    )
    setup = sim_setup(params_path, root, profile)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="evaluate-") as tmp:
        sized = _fit_sizes(p, tp, sizes, Path(tmp), profile)
        n_full = full_train_size(load_bundle(models["mlp"])) if models["mlp"].is_file() else -1
        tasks = make_tasks(p, models, sized, n_full)
        if not tasks and not p.sessions:
            raise ValueError(
                f"{params_path}: evaluate.shots and train_sizes make no shot and there are no "
                "sessions: nothing to do"
            )
        results = run_parallel(
            control_worker, tasks, processes=processes or p.processes, progress=progress,
            desc="evaluate", setup=setup,
        )  # fmt: skip
    rows = [r["row"] for r in results]
    lat = np.concatenate([r["latency_us"] for r in results] or [np.empty(0)]).astype(float)
    return _write(p, root, profile, rows + session_rows, sessions_of, results, lat, t0)


def _write(p: EvaluateParams, root: Path, profile: LoopProfile, rows: list[dict],
           sessions_of: list[str], results: list[dict], lat, t0: float) -> dict:  # fmt: skip
    """Write the stage's outputs of ``rows`` (trials' shots, then the sessions'); returns
    the details."""
    table = pa.Table.from_pylist(rows, schema=SHOTS_SCHEMA)
    metrics = summarise(rows, lat)
    session_rows = [r for r in rows if r["trial"] == "session"]
    metrics["sessions"] = session_metrics(session_rows, sessions_of)
    metrics["params"] = {"evaluate": p.model_dump(), "perception": profile.perception.kind}
    metrics["profile_digest"] = profile.digest()
    metrics["tolerance_in"] = dict(profile.judging.tolerance_in)
    visible = sum(r["visible"] for r in results)
    found = sum(min(r["found"], r["visible"]) for r in results)
    metrics["detection"] = found / visible if visible else None
    metrics["wall_s"] = time.perf_counter() - t0
    atomic_write(root / SHOTS_OUT, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    write_json(root / DETAILS, metrics)
    write_metrics(root / METRICS, headline(metrics))
    write_csv(root / PLOTS / "train_size.csv", train_size_table(rows))
    return metrics


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: the recorded sessions' shots, hit rate, lowest hit
    rate over their cells and mean |error| (in); per model (the oracle too) and start the
    lowest hit rate over the targets and the mean |error| (in); SAC and A-SAC alike over all
    cells."""
    sac = details["sac_vs_asac"]
    sessions = details.get("sessions") or {}
    out = {}
    if sessions.get("shots"):
        # A real machine's score: the recorded control sessions (evaluate.sessions); none
        # without sessions (a headline holds numbers only, `dvc metrics diff` compares them).
        out["sessions"] = {
            "shots": sessions["shots"],
            "hit_rate": sessions.get("hit_rate"),
            "lowest_hit_rate": lowest(
                v
                for starts in sessions.get("hit_rate_by_cell", {}).values()
                for t in starts.values()
                for v in t.values()
            ),
            "mean_abs_error_in": sessions.get("mean_abs_error_in"),
        }
    return out | {
        "lowest_hit_rate": {
            m: {s: lowest(t.values()) for s, t in starts.items()}
            for m, starts in details["hit_rate"].items()
        },
        "mean_abs_error_in": details["mean_abs_error_in"],
        "sac_vs_asac": {
            "lowest_hit_rate": {
                c: lowest(v for t in starts.values() for v in t.values())
                for c, starts in sac["hit_rate"].items()
            },
            "mean_abs_error_in": sac["mean_abs_error_in"],
        },
    }


def train_size_table(rows: list[dict]) -> pd.DataFrame:
    """Hit rate and mean |error| (in) of the ``train_size`` trial per training-set size
    (shots per start condition), over all its targets and starts."""
    df = pd.DataFrame([r for r in rows if r["trial"] == "train_size"],
                      columns=["train_size", "hit", "error_in"])  # fmt: skip
    err = df["error_in"].where(np.isfinite(df["error_in"].astype(float)))
    g = df.assign(abs_error=err.abs()).groupby("train_size", sort=True)
    return pd.DataFrame({
        "train_shots": g.size().index.astype(int),
        "shots": g.size().to_numpy(),
        "hit_rate": g["hit"].mean().astype(float).to_numpy(),
        "mean_abs_error_in": g["abs_error"].mean().to_numpy(),
    })  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.evaluate [--params FILE] [--root DIR] [-j N]``."""
    return stage_main(
        "evaluate",
        __doc__,
        argv,
        lambda a: run(a.params, a.root, a.processes, progress=not a.no_progress),
        _print,
        processes=True,
    )


def _print(m: dict) -> None:
    for trial, cnt in m["counts"].items():
        rate = cnt["hit_rate"]
        print(
            f"evaluate: {trial}: {cnt['shots']} shots, hit rate "
            f"{'n/a' if rate is None else f'{100 * rate:.1f}%'}, {cnt['outliers']} beyond 7 in"
        )
    lat = m["decision_latency_us"]
    if lat["p50"] is not None:
        print(f"evaluate: decision latency p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us")


if __name__ == "__main__":
    sys.exit(main())
