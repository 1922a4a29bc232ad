"""dvc stage ``train``: the polynomial, SVR and MLP controllers with the tuned params.

Fits each predictor on the train split of ``datasets/labels/shots.parquet`` with its
params from ``datasets/tune/best.json`` (the MLP for the tuned epochs unless
``train.mlp_epochs`` says otherwise), scores it on the validation split and writes one
controller bundle per predictor, ``datasets/models/{polynomial,svr,mlp}.npz``
(:mod:`pipeline.models.bundle`: the predictor, the loop profile the labels were made with,
the playfield, what it was trained on, and a content digest that loading checks; the git
commit, the params file's digest and the dates are recorded beside them, in
``datasets/provenance/train.json`` by :func:`pipeline.provenance.record_stage`, never inside
the hashed bundles), the MLP's loss curves ``datasets/models/curves.json``
(Figure 5.11; also ``reports/plots/train/mlp_curves.csv`` for ``dvc plots``),
``reports/details/train.json`` (params and scores of each predictor) and
``reports/metrics/train.json`` (training shots and each predictor's validation relative MSE,
git-tracked). ``rig control`` and the evaluate stage drive each bundle with its own loop
profile.

:func:`train_all` (from :mod:`pipeline.models.training`) is the same fit for any
training-set size; the evaluation calls it for hit rate versus training-set size.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from pydantic import BaseModel, ConfigDict, Field

from pipeline.io import read_json, read_parquet, write_json
from pipeline.models import PREDICTORS
from pipeline.models.bundle import ControllerBundle, check_predictor, playfield_digest
from pipeline.models.training import per_start, scores, subsample, train_all
from pipeline.params import load_section
from pipeline.playfield import load_playfield
from pipeline.profile import LoopProfile
from pipeline.shots.labels import labelled
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, plots_dir, write_csv, write_metrics
from stages.label import labels_profile

SHOTS_IN = Path("datasets/labels/shots.parquet")
BEST_IN = Path("datasets/tune/best.json")
MODELS = Path("datasets/models")
DETAILS = details_path("train")
METRICS = metrics_path("train")
PLOTS = plots_dir("train")
BUNDLE_SUFFIX = ".npz"

__all__ = ["TrainParams", "bundle_path", "main", "make_bundle", "run", "train_all"]


class TrainParams(BaseModel):
    """The ``train`` section of params.yaml."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 3
    n_train: int | None = Field(None, ge=1)  # per start condition; None: the whole split
    mlp_epochs: int | None = Field(None, ge=1)  # None: the epochs the tuning scored


def bundle_path(root: Path, name: str) -> Path:
    """Where the train stage writes the bundle of predictor ``name``."""
    return root / MODELS / f"{name}{BUNDLE_SUFFIX}"


def make_bundle(name: str, model, profile: LoopProfile, provenance: dict) -> ControllerBundle:
    """The controller bundle of ``model`` trained under ``profile``."""
    pf = load_playfield(profile.playfield)
    return ControllerBundle(
        name, model, profile, profile.playfield, playfield_digest(pf), provenance
    )


def load_best(path: Path, p: TrainParams) -> dict:
    """The tuned params of ``path`` (the tune stage's best.json: predictor name -> params),
    the MLP's epochs overridden by ``train.mlp_epochs`` when set."""
    best = read_json(path, "tuned-params file (stage tune)")
    if not isinstance(best, dict) or not all(isinstance(v, dict) for v in best.values()):
        raise ValueError(
            f"{path}: must map predictor names ({', '.join(PREDICTORS)}) to their params; "
            "run the tune stage again"
        )
    if p.mlp_epochs is not None:
        best["mlp"] = {**best.get("mlp", {}), "epochs": p.mlp_epochs}
    return best


def run(p: TrainParams, root: Path, params_path: Path = Path("params.yaml")) -> dict:
    path, best_path = root / SHOTS_IN, root / BEST_IN
    for f, stage in ((path, "label"), (best_path, "tune")):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing; run the {stage} stage first")
    shots = read_parquet(path, "labelled shot table (stage label)")
    profile = labels_profile(path)
    best = load_best(best_path, p)
    models = train_all(shots, best, n_train=p.n_train, seed=p.seed, key="train.n_train")
    val = labelled(shots, "validation")
    train = subsample(labelled(shots, "train"), p.n_train, p.seed)  # what train_all fits
    metrics = {
        "train_shots": int(len(train)),
        "train_shots_per_start": per_start(train),
        "validation_shots": int(len(val)),
        "profile_digest": profile.digest(),
    }
    # What the bundle was made from, and nothing that changes with the commit or the day:
    # the same labels and params give the same bundle bytes.
    made_from = {
        "train_shots": int(len(train)),
        "train_shots_per_start": per_start(train),
        "train_params": p.model_dump(),
    }
    bundles = {name: make_bundle(name, m, profile, made_from) for name, m in models.items()}
    for name, b in bundles.items():  # a diverged fit is refused before any bundle is written
        check_predictor(b.predictor, bundle_path(root, name))
    digests = {}
    for name, model in models.items():
        digests[name] = bundles[name].save(bundle_path(root, name))
        metrics[name] = {"params": model.get_params(), "train": scores(model, train)}
        if len(val):
            metrics[name]["validation"] = scores(model, val)
    metrics["bundle_digests"] = digests  # content digests: the same labels, the same digests
    write_json(root / MODELS / "curves.json", models["mlp"].curves_)
    write_csv(root / PLOTS / "mlp_curves.csv", curves_table(models["mlp"].curves_))
    write_json(root / DETAILS, metrics)
    write_metrics(root / METRICS, headline(metrics))
    return metrics


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: the training shots and each predictor's validation
    relative MSE (the tuning's objective; None without validation shots)."""
    return {
        "train_shots": details["train_shots"],
        "validation_relative_mse": {
            name: details[name].get("validation", {}).get("relative_mse")
            for name in ("polynomial", "svr", "mlp")
            if name in details
        },
    }


def curves_table(curves: dict) -> pd.DataFrame:
    """The MLP's loss per epoch (MSE in the label's units), one column per label and split:
    ``beta1_train``, ``beta1_validation``, ``beta0_train``, ..."""
    cols = {f"{label}_{split}": v for label, c in curves.items() for split, v in c.items()}
    n = max((len(v) for v in cols.values()), default=0)
    df = pd.DataFrame({k: pd.Series(v, dtype=float) for k, v in cols.items()})
    df.insert(0, "epoch", range(1, n + 1))
    return df


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.train [--params FILE] [--root DIR]``."""
    return stage_main(
        "train",
        __doc__,
        argv,
        lambda a: run(load_section(a.params, "train", TrainParams), a.root, a.params),
        lambda m: print(json.dumps(m, indent=1, default=str)),
    )


if __name__ == "__main__":
    sys.exit(main())
