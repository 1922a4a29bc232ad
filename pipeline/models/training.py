"""Fitting the three predictors on labelled shots, and scoring them (thesis 5.3-5.4).

Only usable shots (``flags == ""``) are fitted or scored; the train split fits, the
validation split scores and gives the MLP's validation curve. ``train_all`` is what the
``train`` stage runs and what the evaluation calls for its hit rate versus training-set
size (30, 60, 120 shots).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.models import PREDICTORS, Predictor
from pipeline.models.tuning import validation_error
from pipeline.shots.labels import arrays, labelled


def subsample(shots: pd.DataFrame, n: int | None, seed: int) -> pd.DataFrame:
    """``n`` shots drawn without replacement, as evenly over the start conditions as the
    data allow (seeded); all of them when ``n`` is None or not smaller."""
    if n is None or n >= len(shots):
        return shots
    if n < 3:
        raise ValueError(f"n_train = {n}: a predictor needs at least 3 shots")
    rng = np.random.default_rng(seed)
    pools = [
        rng.permutation(idx).tolist() for _, idx in sorted(shots.groupby("start").indices.items())
    ]
    picked: list[int] = []
    while len(picked) < n:  # round robin over the starts
        for pool in pools:
            if pool and len(picked) < n:
                picked.append(pool.pop())
    return shots.iloc[sorted(picked)]


def train_all(
    shots: pd.DataFrame,
    best_params: Mapping[str, Mapping],
    n_train: int | None = None,
    seed: int = 0,
    names: Sequence[str] = tuple(PREDICTORS),
) -> dict[str, Predictor]:
    """Fit each predictor in ``names`` with its ``best_params`` (missing: defaults) on the
    train split (``n_train`` of its shots when given), seeded by ``seed``.

    The MLP also gets the validation split, for its validation loss curve.
    """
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
