"""dvc stage ``tune``: optuna studies of the MLP, SVR and polynomial hyper-parameters.

Each predictor's finite space (:data:`pipeline.models.tuning.SPACES`) is searched by a
seeded TPE sampler with ``n_jobs`` parallel trials, fitting on the train split of
``datasets/labels/shots.parquet`` and scoring on its validation split. Studies are kept in
the journal file ``tune.storage`` (a persistent dvc output): a stopped run resumes, and
raising a trial count only adds the missing trials. Writes ``datasets/tune/best.json``
(constructor arguments per predictor), ``datasets/tune/studies.json`` (full summaries,
trial histories), ``reports/details/tune.json`` (trials and best value per predictor) and
``reports/plots/tune/<predictor>.csv`` (the optimisation history: each trial's objective and
the best so far, for ``dvc plots``). Its headline number, the tuned predictors' validation
error, is the train stage's metric.

The defaults are small (the stage takes about a minute on 2 cores). The thesis-sized run
(preset ``thesis`` in params.yaml's comment) is trials ``{mlp: 200, svr: 200,
polynomial: 5}`` with ``mlp_epochs: 1500``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from pydantic import BaseModel, ConfigDict, Field

from pipeline.io import read_parquet, write_json
from pipeline.models.tuning import tune
from pipeline.params import load_section
from pipeline.shots.labels import arrays, labelled
from stages._cli import stage_main
from stages._outputs import details_path, plots_dir, write_csv

SHOTS_IN = Path("datasets/labels/shots.parquet")
BEST = Path("datasets/tune/best.json")
STUDIES = Path("datasets/tune/studies.json")
DETAILS = details_path("tune")
PLOTS = plots_dir("tune")


class Trials(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mlp: int = Field(20, ge=1)
    svr: int = Field(60, ge=1)
    polynomial: int = Field(5, ge=1)


class TuneParams(BaseModel):
    """The ``tune`` section of params.yaml."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 5
    n_jobs: int = Field(2, ge=1)
    storage: str = "datasets/tune/journal.log"
    trials: Trials = Trials()
    mlp_epochs: int = Field(500, ge=1)  # per trial; the train stage uses the same


def run(p: TuneParams, root: Path) -> dict:
    path = root / SHOTS_IN
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no labelled shots; run the label stage first")
    shots = read_parquet(path, "labelled shot table (stage label)")
    train, val = labelled(shots, "train"), labelled(shots, "validation")
    if len(train) < 3 or len(val) < 1:
        raise ValueError(
            f"{path}: {len(train)} usable train and {len(val)} validation shots; "
            "tuning needs >= 3 and >= 1 (collect more shots)"
        )
    data = (*arrays(train), *arrays(val))
    fixed = {"mlp": {"epochs": p.mlp_epochs, "seed": p.seed}, "svr": {}, "polynomial": {}}
    studies, best = {}, {}
    for name in ("polynomial", "svr", "mlp"):
        s = tune(
            name,
            *data,
            n_trials=getattr(p.trials, name),
            storage=root / p.storage,
            seed=p.seed,
            n_jobs=p.n_jobs,
            fixed=fixed[name],
        )
        studies[name] = s
        best[name] = s["best_params"]
    write_json(root / BEST, best)
    write_json(root / STUDIES, studies)
    metrics = {
        name: {k: s[k] for k in ("trials", "failed", "best_value", "best_params")}
        | ({"best_value_per_kernel": s["best_value_per_kernel"]} if name == "svr" else {})
        for name, s in studies.items()
    }
    metrics["train_shots"], metrics["validation_shots"] = len(train), len(val)
    write_json(root / DETAILS, metrics)
    for name, s in studies.items():
        write_csv(root / PLOTS / f"{name}.csv", history_table(s["history"]))
    return metrics


def history_table(values: Sequence[float]) -> pd.DataFrame:
    """A study's optimisation history: each complete trial's objective (validation relative
    MSE; a diverged trial is orders of magnitude off) and the best so far."""
    v = pd.Series(values, dtype=float)
    return pd.DataFrame({"trial": range(len(v)), "value": v, "best_value": v.cummin()})


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.tune [--params FILE] [--root DIR]``."""
    return stage_main(
        "tune",
        __doc__,
        argv,
        lambda a: run(load_section(a.params, "tune", TuneParams), a.root),
        lambda m: print(json.dumps(m, indent=1, default=str)),
    )


if __name__ == "__main__":
    sys.exit(main())
