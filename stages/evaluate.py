"""dvc stage ``evaluate``: closed-loop shot aiming through the rig loop (thesis 5.5).

Trials, each over ``targets`` x ``starts`` (shots per cell in ``shots``):

- ``sac_vs_asac``: the MLP with SAC and with A-SAC (thesis Figure 5.16);
- ``models``: the polynomial, SVR and MLP predictors, each with A-SAC (Figures 5.17-5.19 and
  the hit-rate table; 30 shots per cell of 4 targets x 2 starts x 3 models = 720 shots);
- ``oracle``: the oracle controller, the floor no learned controller can beat;
- ``train_size``: the MLP refitted on ``train_sizes`` training shots per start condition
  (hit rate versus training-set size), by :func:`pipeline.models.training.train_all` as
  the train stage.

The rig (perception path, noise, camera rate, actuator jitter, hold time, shot end) is the
``collect`` section's, the launch segmentation and Deming fit the ``label`` section's, so
evaluation shots are made and judged as the training shots were. Shots run on
``processes`` worker processes; every shot's seed derives from ``evaluate.seed``, its trial,
target, start and index, so the results (all but the measured latencies) do not depend on
the worker count. Writes ``datasets/evaluation/shots.parquet`` (one row per shot,
:data:`pipeline.control.evaluation.SHOTS_SCHEMA`) and ``reports/metrics.json``.
"""

from __future__ import annotations

import dataclasses
import json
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

from pipeline.control.evaluation import (
    SHOTS_SCHEMA,
    TOLERANCE_IN,
    ShotConfig,
    ShotTask,
    run_shot,
    shot_seed,
    summarise,
)
from pipeline.io import atomic_write, write_json
from pipeline.params import load_section
from pipeline.shots.labels import LabelParams
from pipeline.shots.schema import STARTS
from pipeline.sim.parallel import run_parallel
from stages._cli import stage_main
from stages._machine import tracker_machine
from stages.collect import CollectParams
from stages.train import TrainParams

SHOTS_OUT = Path("datasets/evaluation/shots.parquet")
METRICS = Path("reports/metrics.json")
MODELS_IN = Path("datasets/models")
LABELS_IN = Path("datasets/labels/shots.parquet")
BEST_IN = Path("datasets/tune/best.json")
MODEL_NAMES = ("polynomial", "svr", "mlp")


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
    targets: Annotated[list[str], Field(min_length=1)] = ["A", "B", "C", "D"]
    starts: Annotated[list[str], Field(min_length=1)] = ["ramp_middle", "cradled"]
    models: Annotated[list[Literal["polynomial", "svr", "mlp"]], Field(min_length=1)] = list(
        MODEL_NAMES
    )
    solver: Literal["sampling", "secant"] = "sampling"
    samples: Annotated[int, Field(ge=2)] = 20  # N of the sampling solver
    shots: TrialShots = TrialShots()
    train_sizes: list[Annotated[int, Field(ge=1)]] = [30, 60, 120]  # per start condition
    oracle_step_m: Annotated[float, Field(gt=0, le=0.02)] = 0.003
    processes: Annotated[int, Field(ge=1)] = 2

    @field_validator("targets")
    @classmethod
    def _known_targets(cls, targets: list[str]) -> list[str]:
        bad = [t for t in targets if t not in TOLERANCE_IN]
        if bad or len(set(targets)) != len(targets):
            raise ValueError(f"targets must be distinct names from {sorted(TOLERANCE_IN)}")
        return targets

    @field_validator("starts")
    @classmethod
    def _known_starts(cls, starts: list[str]) -> list[str]:
        bad = [s for s in starts if s not in STARTS]
        if bad or len(set(starts)) != len(starts):
            raise ValueError(f"starts must be distinct names from {list(STARTS)}, got {starts}")
        return starts


def shot_config(p: EvaluateParams, c: CollectParams, lp: LabelParams) -> ShotConfig:
    """The rig of ``collect``, the judging of ``label``, the solver of ``evaluate``."""
    return ShotConfig(
        playfield=c.playfield,
        perception=c.perception,
        sigma_m=c.noise_sigma_m,
        camera_hz=c.camera_hz,
        jitter_s=c.actuator_jitter_s,
        hold_s=c.hold_s,
        after_flip_s=c.after_flip_s,
        timeout_s=c.timeout_s,
        solver=p.solver,
        n=p.samples,
        launch=lp.launch(),
        delta=lp.delta,
        kalman=lp.kalman(),
        oracle_step_m=p.oracle_step_m,
    )


def _cells(p: EvaluateParams, trial: str, n: int):
    for target in p.targets:
        for start in p.starts:
            for i in range(n):
                yield target, start, i, shot_seed(p.seed, trial, target, start, i)


def full_train_size(root: Path, tp: TrainParams) -> int:
    """Training shots per start condition the train stage's predictors learned from (-1: no
    labels here)."""
    from pipeline.models.training import per_start, subsample
    from pipeline.shots.labels import labelled

    if not (root / LABELS_IN).is_file():
        return -1
    train = labelled(pd.read_parquet(root / LABELS_IN), "train")
    return per_start(subsample(train, tp.n_train, tp.seed))


def make_tasks(
    p: EvaluateParams,
    cfg: ShotConfig,
    models: dict[str, Path],
    sized: dict[int, Path],
    n_full: int = -1,
) -> list[ShotTask]:
    """Every shot of the stage; the oracle's (the slowest: it plans on forks) first, so
    that the two workers finish together. ``n_full`` is the training-set size of
    ``models`` (the ``train_size`` column of their shots)."""
    tasks = []
    for target, start, i, seed in _cells(p, "oracle", p.shots.oracle):
        tasks.append(ShotTask("oracle", "oracle", "oracle", target, start, i, seed, None, 0, cfg))
    for target, start, i, seed in _cells(p, "sac_vs_asac", p.shots.sac_vs_asac):
        for ctl in ("sac", "asac"):
            mlp = str(models["mlp"])
            tasks.append(
                ShotTask("sac_vs_asac", "mlp", ctl, target, start, i, seed, mlp, n_full, cfg)
            )
    for target, start, i, seed in _cells(p, "models", p.shots.models):
        for name in p.models:
            path = str(models[name])
            tasks.append(
                ShotTask("models", name, "asac", target, start, i, seed, path, n_full, cfg)
            )
    for target, start, i, seed in _cells(p, "train_size", p.shots.train_size):
        for n, path in sized.items():
            tasks.append(
                ShotTask("train_size", "mlp", "asac", target, start, i, seed, str(path), n, cfg)
            )
    return tasks


def _fit_sizes(p: EvaluateParams, tp: TrainParams, root: Path, tmp: Path) -> dict[int, Path]:
    """The MLP fitted on each of ``train_sizes`` training shots per start (train_all, as
    the train stage fits it), saved under ``tmp`` for the workers."""
    if not p.shots.train_size or not p.train_sizes:
        return {}
    from pipeline.models.training import train_all

    for f, stage in ((root / LABELS_IN, "label"), (root / BEST_IN, "tune")):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing; run the {stage} stage first")
    shots = pd.read_parquet(root / LABELS_IN)
    best = json.loads((root / BEST_IN).read_text())
    if tp.mlp_epochs is not None:
        best["mlp"] = {**best.get("mlp", {}), "epochs": tp.mlp_epochs}
    out = {}
    for n in sorted(set(p.train_sizes)):
        model = train_all(shots, best, n_train=n, seed=tp.seed, names=("mlp",))["mlp"]
        out[n] = tmp / f"mlp_{n}.pkl"
        model.save(out[n])
    return out


def run(params_path: Path, root: Path, processes: int | None = None, progress: bool = True) -> dict:
    """Run every trial and write the stage's outputs under ``root``; returns the metrics."""
    p = load_section(params_path, "evaluate", EvaluateParams)
    c = load_section(params_path, "collect", CollectParams)
    lp = load_section(params_path, "label", LabelParams)
    tp = load_section(params_path, "train", TrainParams)
    cfg = shot_config(p, c, lp)
    if c.perception == "tracker":
        cfg = dataclasses.replace(cfg, machine=tracker_machine(params_path, root))
    models = {name: root / MODELS_IN / f"{name}.pkl" for name in MODEL_NAMES}
    needed = set(p.models) if p.shots.models else set()
    needed |= {"mlp"} if p.shots.sac_vs_asac else set()
    missing = [str(models[n]) for n in sorted(needed) if not models[n].is_file()]
    if missing:
        raise FileNotFoundError(f"{', '.join(missing)}: missing; run the train stage first")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="evaluate-") as tmp:
        sized = _fit_sizes(p, tp, root, Path(tmp))
        tasks = make_tasks(p, cfg, models, sized, full_train_size(root, tp))
        if not tasks:
            raise ValueError(f"{params_path}: evaluate.shots are all 0: nothing to evaluate")
        results = run_parallel(
            run_shot, tasks, processes=processes or p.processes, progress=progress,
            desc="evaluate",
        )  # fmt: skip
    rows = [r["row"] for r in results]
    lat = np.concatenate([r["latency_us"] for r in results]).astype(float)
    table = pa.Table.from_pylist(rows, schema=SHOTS_SCHEMA)
    atomic_write(root / SHOTS_OUT, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    metrics = summarise(rows, lat)
    metrics["params"] = {"evaluate": p.model_dump(), "perception": c.perception}
    metrics["wall_s"] = time.perf_counter() - t0
    write_json(root / METRICS, metrics)
    return metrics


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
