"""Fitting the three predictors on labelled shots, and scoring them (thesis 5.3-5.4).

Only usable shots (``flags == ""``) are fitted or scored; the train split fits, the
validation split scores and gives the MLP's validation curve. ``train_all`` is what the
``train`` stage runs and what the evaluation calls for its hit rate versus training-set
size (30, 60, 120 shots per start condition).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.models import PREDICTORS, Predictor
from pipeline.models.tuning import validation_error
from pipeline.shots.labels import arrays, labelled


def subsample(shots: pd.DataFrame, n: int | None, seed: int) -> pd.DataFrame:
    """Up to ``n`` shots of each start condition, drawn without replacement (seeded); all of
    them when ``n`` is None (:func:`train_all` first refuses an ``n`` beyond what collect
    took per start: fewer here only where some of those shots are unusable). Training-set
    sizes count shots per start condition, as the collection does ("120 training + 80
    validation shots for each start", thesis 5.1.2)."""
    if n is None:
        return shots
    if n < 1:
        raise ValueError(f"n_train = {n}: take at least one shot per start condition")
    rng = np.random.default_rng(seed)
    picked = [
        idx if len(idx) <= n else rng.choice(idx, n, replace=False)
        for _, idx in sorted(shots.groupby("start").indices.items())
    ]
    return shots.iloc[np.sort(np.concatenate(picked))] if picked else shots


def check_per_start(shots: pd.DataFrame, n: int | None, key: str = "n_train") -> None:
    """Refuse ``n`` shots per start condition when the train split of ``shots`` (every shot
    collect took, usable or not) has fewer for some start: a request the data cannot meet is
    an error that says what there is, never a silent cap."""
    if n is None:
        return
    counts = shots.loc[shots["split"] == "train", "start"].value_counts().sort_index()
    have = int(counts.min()) if len(counts) else 0
    if n > have:
        per = ", ".join(f"{s} {c}" for s, c in counts.items()) or "none"
        raise ValueError(
            f"{key} = {n} shots per start condition, but the train split has {have} for its "
            f"smallest start ({per}): ask for at most {have}, or collect more"
        )


def per_start(shots: pd.DataFrame) -> int:
    """Shots per start condition of a training set (the largest count: a few shots of a
    start may be flagged unusable)."""
    return int(shots["start"].value_counts().max()) if len(shots) else 0


def train_all(
    shots: pd.DataFrame,
    best_params: Mapping[str, Mapping],
    n_train: int | None = None,
    seed: int = 0,
    names: Sequence[str] = tuple(PREDICTORS),
    key: str = "n_train",
) -> dict[str, Predictor]:
    """Fit each predictor in ``names`` with its ``best_params`` (missing: defaults) on the
    train split (``n_train`` shots per start condition when given, at most what collect took
    per start: more is refused, naming ``key``), seeded by ``seed``.

    The MLP also gets the validation split, for its validation loss curve.
    """
    check_per_start(shots, n_train, key)
    train = subsample(labelled(shots, "train"), n_train, seed)
    val = labelled(shots, "validation")
    if len(train) < 3:
        raise ValueError(f"only {len(train)} usable training shots: collect and label more")
    Z, Y = arrays(train)
    out = {}
    for name in names:
        if name not in PREDICTORS:
            raise ValueError(f"unknown predictor {name!r}; known: {sorted(PREDICTORS)}")
        params = dict(best_params.get(name, {}))
        cls = PREDICTORS[name]
        if "seed" in cls().get_params():
            params["seed"] = seed
        model = cls(**params)
        if name == "mlp" and len(val) >= 1:
            model.fit(Z, Y, *arrays(val))
        else:
            model.fit(Z, Y)
        out[name] = model
    return out


def scores(model: Predictor, shots: pd.DataFrame) -> dict:
    """RMSE of beta1 and beta0, the tuning objective, and the line's miss at y = 0.42 m (the
    height of target A, a typical shot length), on ``shots``."""
    Z, Y = arrays(shots)
    pred = model.predict(Z)
    err = pred - Y
    at = 0.42
    miss = err[:, 0] * at + err[:, 1]
    return {
        "n": int(len(Y)),
        "rmse_beta1": float(np.sqrt((err[:, 0] ** 2).mean())),
        "rmse_beta0": float(np.sqrt((err[:, 1] ** 2).mean())),
        "relative_mse": validation_error(pred, Y),
        "rmse_x_at_0.42m": float(np.sqrt((miss**2).mean())),
    }
