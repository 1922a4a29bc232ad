"""Hyper-parameter tuning of the predictors with optuna (thesis 5.3.1).

The thesis tuned its nets by Bayesian optimisation over a *finite* space: each
hyper-parameter takes one of a few discrete values. Here each predictor has such a space
(:data:`SPACES`, every entry categorical), searched by a seeded TPE sampler (optuna's
Bayesian optimiser) with ``n_jobs`` trials in parallel. The objective is the validation
error: the mean over beta1 and beta0 of the validation MSE divided by the variance of that
output, so both outputs weigh the same and 1.0 is as good as predicting the mean.

Studies live in a journal file (``storage``): a run that stops can be run again and adds
only the trials that are missing. The study name carries a digest of the space, the data
and the fixed arguments, so a study is never resumed with other data or another space.

Reproducibility: the same seed gives the same trials for any ``n_jobs``: parallel trials run
in synchronous batches (asked together from the same history, told in order), so the order
in which they finish never reaches TPE.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import optuna
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend

from pipeline.models import PREDICTORS

# Finite search spaces: name -> allowed values (thesis 5.3.1 for the MLP; 5.4 for the SVR).
SPACES: dict[str, dict[str, list]] = {
    "mlp": {
        "hidden1": [8, 16, 32, 64, 128],
        "hidden2": [16, 32, 64, 128],
        "activation1": ["tanh", "relu", "sigmoid"],
        "activation2": ["tanh", "relu", "sigmoid"],
        "dropout_beta1": [0.0, 0.1, 0.2, 0.3],
        "dropout_beta0": [0.0, 0.1, 0.2, 0.3],
        # L2 weight: ~100 noisy shots let a 4-input net overfit (measured: validation error
        # 0.13 at 1e-5, 0.07 at 1e-2 on 48 simulated training shots)
        "weight_decay": [1e-5, 1e-3, 1e-2, 3e-2],
    },
    "svr": {
        "kernel": ["linear", "poly", "rbf", "sigmoid"],
        "C": [0.1, 1.0, 10.0, 100.0],
        "epsilon": [0.01, 0.03, 0.1, 0.3],
        "degree": [2, 3, 4],
        "gamma": ["scale", 0.03, 0.1, 0.3, 1.0],
    },
    # Low orders only: degrees 4 and 5 fit the validation split a little better but swing
    # between the shots in closed loop (measured at the defaults: degree 5 hit 0% of cradled
    # shots, degree 4 13% of cradled C).
    "polynomial": {"degree": [1, 2, 3]},
}


def estimator_params(name: str, trial_params: Mapping) -> dict:
    """Constructor arguments of predictor ``name`` from a point of its space."""
    p = dict(trial_params)
    if name == "mlp":
        return {
            "hidden": (int(p.pop("hidden1")), int(p.pop("hidden2"))),
            "activations": (p.pop("activation1"), p.pop("activation2")),
            "dropout": (float(p.pop("dropout_beta1")), float(p.pop("dropout_beta0"))),
            **p,
        }
    return p


def validation_error(pred: np.ndarray, Y_val: np.ndarray) -> float:
    """Mean over the two outputs of MSE / var (the tuning objective; 1 = predicting the mean)."""
    var = np.where(Y_val.var(0) > 0, Y_val.var(0), 1.0)
    return float((((pred - Y_val) ** 2).mean(0) / var).mean())


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(np.ascontiguousarray(part, dtype=float).tobytes())
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]


def _key(point: Mapping) -> str:
    return json.dumps(point, sort_keys=True, default=str)


def tune(
    name: str,
    Z,
    Y,
    Z_val,
    Y_val,
    *,
    n_trials: int,
    storage: str | Path,
    seed: int = 0,
    n_jobs: int = 1,
    fixed: Mapping | None = None,
    space: Mapping[str, list] | None = None,
) -> dict:
    """Run (or resume) the study of predictor ``name`` until it has ``n_trials`` finished
    trials; returns its summary with ``best_params`` (constructor arguments, ``fixed``
    included) and ``best_value``.

    ``fixed`` holds arguments that are not searched (e.g. the MLP's epochs and seed).
    """
    if name not in PREDICTORS:
        raise ValueError(f"unknown predictor {name!r}; tunable: {sorted(SPACES)}")
    space = dict(space or SPACES[name])
    fixed = dict(fixed or {})
    if n_trials < 1 or n_jobs < 1:
        raise ValueError(f"n_trials and n_jobs must be >= 1, got {n_trials}, {n_jobs}")
    for key, values in space.items():
        if not values:
            raise ValueError(f"tune space {name}.{key} is empty: give at least one value")
    Z, Y, Z_val, Y_val = (np.asarray(a, float) for a in (Z, Y, Z_val, Y_val))
    cls = PREDICTORS[name]
    study_name = f"{name}-{_digest(space, fixed, seed, Z, Y, Z_val, Y_val)}"
    storage = Path(storage)
    storage.parent.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(logging.WARNING)
    study = optuna.create_study(
        storage=JournalStorage(JournalFileBackend(str(storage))),
        sampler=optuna.samplers.TPESampler(seed=seed, multivariate=True),
        study_name=study_name,
        direction="minimize",
        load_if_exists=True,
    )

    def score(point: dict) -> float:
        model = cls(**estimator_params(name, point), **fixed).fit(Z, Y)
        err = validation_error(model.predict(Z_val), Y_val)
        return err if math.isfinite(err) else float("inf")

    complete = (optuna.trial.TrialState.COMPLETE,)
    # A run killed mid-batch leaves trials asked but never told: close them as failed so
    # that they neither count nor stay "running" in the history TPE reads.
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    dists = {k: optuna.distributions.CategoricalDistribution(v) for k, v in space.items()}
    # Parallel trials in synchronous batches: n_jobs points are asked from the same history,
    # scored at once, and told in order. optimize(n_jobs=...) would instead let the order in
    # which trials finish steer TPE, so the same seed could pick different params.
    with ThreadPoolExecutor(max_workers=n_jobs) as pool:
        while (done := len(study.get_trials(deepcopy=False, states=complete))) < n_trials:
            batch = [study.ask(dists) for _ in range(min(n_jobs, n_trials - done))]
            # TPE on a small finite space proposes points it has tried (13 of the SVR's 60
            # trials, 3 of the MLP's 20 at the defaults): every fit is deterministic, so a
            # repeat scores as it did the first time, without refitting.
            known = {_key(t.params): t.value for t in study.get_trials(states=complete)}
            todo = {}
            for t in batch:
                if _key(t.params) not in known:
                    todo.setdefault(_key(t.params), t.params)
            known.update(zip(todo, pool.map(score, todo.values()), strict=True))
            for t in batch:
                study.tell(t, known[_key(t.params)])
    return summarise(name, study, fixed)


def summarise(name: str, study: optuna.Study, fixed: Mapping) -> dict:
    """Best params and value, trial counts, the five best trials, and (for the SVR) the best
    validation error of each kernel (the thesis' kernel comparison)."""
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise RuntimeError(f"study {study.study_name}: no trial finished")
    best = min(complete, key=lambda t: t.value)
    top = sorted(complete, key=lambda t: t.value)[:5]
    out = {
        "study": study.study_name,
        "trials": len(complete),
        "failed": len(study.trials) - len(complete),
        "best_value": best.value,
        "best_trial": best.number,
        "best_params": {**estimator_params(name, best.params), **fixed},
        "top": [{"number": t.number, "value": t.value, "params": t.params} for t in top],
        "history": [t.value for t in sorted(complete, key=lambda t: t.number)],
    }
    if name == "svr":
        per_kernel = {}
        for t in complete:
            k = t.params["kernel"]
            per_kernel[k] = min(per_kernel.get(k, math.inf), t.value)
        out["best_value_per_kernel"] = dict(sorted(per_kernel.items()))
    return out
