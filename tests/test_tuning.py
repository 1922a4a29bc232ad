"""optuna tuning of the predictors: finite space, seeded, resumable, the objective."""

import numpy as np
import pytest
from test_models import _states, _truth

from pipeline.models import MLPPredictor
from pipeline.models.tuning import SPACES, estimator_params, tune, validation_error


def _data():
    Z, Zv = _states(80, 0), _states(60, 1)
    return Z, _truth(Z), Zv, _truth(Zv)


def test_svr_study_finds_a_good_kernel_and_compares_all(tmp_path):
    s = tune("svr", *_data(), n_trials=24, storage=tmp_path / "j.log", seed=0)
    assert s["trials"] == 24 and s["failed"] == 0
    assert s["best_value"] == min(s["history"])
    assert s["best_params"]["kernel"] in ("poly", "rbf")  # the map is curved: not linear
    assert s["best_value"] < 0.05
    for k, v in s["best_params"].items():
        assert v in SPACES["svr"][k]


def test_same_seed_same_trials_and_resume_adds_only_missing(tmp_path):
    a = tune("polynomial", *_data(), n_trials=4, storage=tmp_path / "a.log", seed=3)
    b = tune("polynomial", *_data(), n_trials=4, storage=tmp_path / "b.log", seed=3)
    assert a["history"] == b["history"] and a["best_params"] == b["best_params"]
    # resuming the finished study runs nothing; asking for more continues it
    again = tune("polynomial", *_data(), n_trials=4, storage=tmp_path / "a.log", seed=3)
    assert again["history"] == a["history"]
    more = tune("polynomial", *_data(), n_trials=6, storage=tmp_path / "a.log", seed=3)
    assert more["history"][:4] == a["history"] and more["trials"] == 6
    # other data: another study in the same file, not a resumed one
    Z, Y, Zv, Yv = _data()
    other = tune("polynomial", Z, Y + 0.01, Zv, Yv, n_trials=2, storage=tmp_path / "a.log")
    assert other["study"] != a["study"] and other["trials"] == 2


def test_parallel_trials_are_as_reproducible_as_serial_ones(tmp_path):
    # 14 trials: past TPE's 10 random start-up trials, so the model-based picks are compared
    runs = [
        tune("svr", *_data(), n_trials=14, n_jobs=jobs, storage=tmp_path / f"{tag}.log", seed=5)
        for tag, jobs in (("a", 2), ("b", 2), ("c", 3))
    ]
    assert runs[0]["history"] == runs[1]["history"]
    assert runs[0]["best_params"] == runs[1]["best_params"]
    assert runs[2]["trials"] == 14


def test_mlp_study_in_parallel_gives_constructor_params(tmp_path):
    fixed = {"epochs": 30, "seed": 0}
    s = tune("mlp", *_data(), n_trials=4, n_jobs=2, storage=tmp_path / "m.log", fixed=fixed)
    assert s["trials"] == 4
    params = s["best_params"]
    assert params["epochs"] == 30 and len(params["hidden"]) == 2
    Z, Y, Zv, Yv = _data()
    err = validation_error(MLPPredictor(**params).fit(Z, Y).predict(Zv), Yv)
    assert err == pytest.approx(s["best_value"], rel=1e-9)


def test_objective_is_relative_mse():
    Y = np.column_stack([np.arange(10.0), 100 * np.arange(10.0)])
    assert validation_error(np.tile(Y.mean(0), (10, 1)), Y) == pytest.approx(1.0)
    assert validation_error(Y, Y) == 0.0


def test_estimator_params_of_an_mlp_point():
    point = {
        "hidden1": 16,
        "hidden2": 128,
        "activation1": "tanh",
        "activation2": "relu",
        "dropout_beta1": 0.2,
        "dropout_beta0": 0.0,
        "weight_decay": 0.01,
    }
    assert estimator_params("mlp", point) == {
        "hidden": (16, 128),
        "activations": ("tanh", "relu"),
        "dropout": (0.2, 0.0),
        "weight_decay": 0.01,
    }


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="unknown predictor"):
        tune("forest", *_data(), n_trials=1, storage=tmp_path / "x.log")
    with pytest.raises(ValueError, match="n_trials"):
        tune("svr", *_data(), n_trials=0, storage=tmp_path / "x.log")
    with pytest.raises(ValueError, match="empty"):
        tune("svr", *_data(), n_trials=1, storage=tmp_path / "x.log", space={"C": []})
