"""dvc stage ``train``: the polynomial, SVR and MLP predictors with the tuned params.

Fits each predictor on the train split of ``datasets/labels/shots.parquet`` with its
params from ``datasets/tune/best.json`` (the MLP for the tuned epochs unless
``train.mlp_epochs`` says otherwise), scores
it on the validation split and writes ``datasets/models/{polynomial,svr,mlp}.pkl``
(:func:`pipeline.models.load_predictor` reads them), the MLP's loss curves
``datasets/models/curves.json`` (Figure 5.11) and ``reports/metrics/train.json``.

:func:`train_all` (from :mod:`pipeline.models.training`) is the same fit for any
training-set size; the evaluation calls it for hit rate versus 30, 60 and 120 shots.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from pydantic import BaseModel, ConfigDict, Field

from pipeline.io import write_json
from pipeline.models.training import per_start, scores, subsample, train_all
from pipeline.params import load_section
from pipeline.shots.labels import labelled
from stages._cli import stage_main

SHOTS_IN = Path("datasets/labels/shots.parquet")
BEST_IN = Path("datasets/tune/best.json")
MODELS = Path("datasets/models")
METRICS = Path("reports/metrics/train.json")

__all__ = ["TrainParams", "main", "run", "train_all"]


class TrainParams(BaseModel):
    """The ``train`` section of params.yaml."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 3
    n_train: int | None = Field(None, ge=1)  # per start condition; None: the whole split
    mlp_epochs: int | None = Field(None, ge=1)  # None: the epochs the tuning scored


def run(p: TrainParams, root: Path) -> dict:
    path, best_path = root / SHOTS_IN, root / BEST_IN
    for f, stage in ((path, "label"), (best_path, "tune")):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing; run the {stage} stage first")
    shots = pd.read_parquet(path)
    best = json.loads(best_path.read_text())
    if p.mlp_epochs is not None:
        best["mlp"] = {**best.get("mlp", {}), "epochs": p.mlp_epochs}
    models = train_all(shots, best, n_train=p.n_train, seed=p.seed)
    val = labelled(shots, "validation")
    train = subsample(labelled(shots, "train"), p.n_train, p.seed)  # what train_all fits
    metrics = {
        "train_shots": int(len(train)),
        "train_shots_per_start": per_start(train),
        "validation_shots": int(len(val)),
    }
    for name, model in models.items():
        model.save(root / MODELS / f"{name}.pkl")
        metrics[name] = {"params": model.get_params(), "train": scores(model, train)}
        if len(val):
            metrics[name]["validation"] = scores(model, val)
    write_json(root / MODELS / "curves.json", models["mlp"].curves_)
    write_json(root / METRICS, metrics)
    return metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.train [--params FILE] [--root DIR]``."""
    return stage_main(
        "train",
        __doc__,
        argv,
        lambda a: run(load_section(a.params, "train", TrainParams), a.root),
        lambda m: print(json.dumps(m, indent=1, default=str)),
    )


if __name__ == "__main__":
    sys.exit(main())
