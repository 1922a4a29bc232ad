"""The three predictors z -> (beta1, beta0): accuracy on known functions, files, sklearn."""

import numpy as np
import pytest
from sklearn.base import clone

from pipeline.models import (
    PREDICTORS,
    MLPPredictor,
    PolynomialPredictor,
    SVRPredictor,
    load_predictor,
)
from pipeline.models.polynomial import player_state


def _states(n, seed):
    """States like the rolling shots': on the left bat, rolling towards its tip."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 0.06, n)
    y = 0.02 - 0.6 * x + rng.normal(0, 0.003, n)
    xd = rng.normal(0.42, 0.04, n)
    yd = rng.normal(-0.33, 0.03, n)
    return np.column_stack([x, y, xd, yd])


def _truth(Z):
    """A smooth map like the labels': beta1 rises steeply along the bat, beta0 with x."""
    s, v = player_state(Z, -31.0).T
    beta1 = -0.1 + 25.0 * s**2 + 2.0 * s * v + 0.3 * v
    beta0 = 0.01 + 1.2 * s + 0.02 * v
    return np.column_stack([beta1, beta0])


def _rel_rmse(pred, Y):
    return np.sqrt(((pred - Y) ** 2).mean(0)) / Y.std(0)


FAST = {
    "polynomial": dict(degree=3),
    "svr": dict(kernel="poly", C=30.0, epsilon=0.01, degree=3),
    "mlp": dict(epochs=400, dropout=(0.0, 0.0)),
}


@pytest.mark.parametrize("name", list(PREDICTORS))
def test_fits_a_known_smooth_function(name):
    Z, Zv = _states(150, 0), _states(200, 1)
    model = PREDICTORS[name](**FAST[name]).fit(Z, _truth(Z))
    assert model.fit(Z, _truth(Z)) is model
    err = _rel_rmse(model.predict(Zv), _truth(Zv))
    assert (err < 0.1).all(), err


@pytest.mark.parametrize("kernel", ["linear", "poly", "rbf", "sigmoid"])
def test_svr_kernels_all_run_and_poly_beats_linear_on_a_curved_map(kernel):
    Z, Zv = _states(150, 0), _states(200, 1)
    err = _rel_rmse(
        SVRPredictor(kernel=kernel, C=30, epsilon=0.01).fit(Z, _truth(Z)).predict(Zv), _truth(Zv)
    )
    assert np.isfinite(err).all()
    for gamma in ("scale", "auto", 0.1):  # the numpy decision function equals libsvm's
        model = SVRPredictor(kernel=kernel, C=30, epsilon=0.01, gamma=gamma).fit(Z, _truth(Z))
        np.testing.assert_allclose(
            model.predict(Zv), model.predict_sklearn(Zv), rtol=1e-9, atol=1e-12
        )
    if kernel == "poly":
        lin = SVRPredictor(kernel="linear", C=30, epsilon=0.01).fit(Z, _truth(Z))
        assert err[0] < _rel_rmse(lin.predict(Zv), _truth(Zv))[0]


def test_svr_iteration_cap_is_reported_not_raised():
    Z = _states(150, 0)
    full = SVRPredictor(kernel="poly", C=30, epsilon=0.01).fit(Z, _truth(Z))
    capped = SVRPredictor(kernel="poly", C=30, epsilon=0.01, max_iter=5).fit(Z, _truth(Z))
    assert full.converged_ and not capped.converged_
    assert np.isfinite(capped.predict(Z)).all()
    assert not np.allclose(capped.predict(Z), full.predict(Z))


@pytest.mark.parametrize("name", list(PREDICTORS))
def test_save_load_round_trip_and_clone(name, tmp_path):
    Z = _states(60, 2)
    params = {**FAST[name], **({"epochs": 60} if name == "mlp" else {})}
    model = PREDICTORS[name](**params).fit(Z, _truth(Z))
    path = tmp_path / f"{name}.pkl"
    model.save(path)
    back = load_predictor(path)
    assert type(back) is type(model)
    np.testing.assert_array_equal(back.predict(Z), model.predict(Z))
    twin = clone(model)
    assert twin.get_params() == model.get_params()
    assert not hasattr(twin, next(iter(model._state_names)))
    with pytest.raises(RuntimeError, match="not fitted"):
        twin.predict(Z)
    assert model.predict(Z[0]).shape == (1, 2)


def test_mlp_is_seeded_records_curves_and_fast_path_agrees():
    Z, Zv = _states(80, 3), _states(40, 4)
    kw = dict(epochs=80, seed=5)
    a = MLPPredictor(**kw).fit(Z, _truth(Z), Zv, _truth(Zv))
    b = MLPPredictor(**kw).fit(Z, _truth(Z), Zv, _truth(Zv))
    np.testing.assert_array_equal(a.predict(Zv), b.predict(Zv))
    c = MLPPredictor(**{**kw, "seed": 6}).fit(Z, _truth(Z))
    assert not np.array_equal(a.predict(Zv), c.predict(Zv))
    for out in ("beta1", "beta0"):
        curve = a.curves_[out]
        assert len(curve["train"]) == len(curve["validation"]) == 80
        assert curve["train"][-1] < curve["train"][0]
    assert a.predict_one(Zv[0]) == pytest.approx(tuple(a.predict(Zv[:1])[0]), rel=1e-12)


def test_mlp_fast_path_matches_torch_with_dropout_off():
    import torch

    from pipeline.models.mlp import _fold, _net

    net = _net((16, 128), ("tanh", "relu"), 0.2, torch.Generator().manual_seed(0)).eval()
    Z = _states(10, 5)
    mean, sd = Z.mean(0), Z.std(0)
    with torch.no_grad():
        ref = net(torch.from_numpy((Z - mean) / sd)).numpy()[:, 0] * 0.3 + 0.1
    m = MLPPredictor()
    folded = _fold(net, mean, sd, 0.1, 0.3)
    from pipeline.models.mlp import _block_diagonal

    m.layers_, m.curves_ = _block_diagonal(folded, folded), {}
    np.testing.assert_allclose(m.predict(Z)[:, 0], ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "model, match",
    [
        (MLPPredictor(hidden=(16,)), "hidden"),
        (MLPPredictor(activations=("tanh", "swish")), "activations"),
        (MLPPredictor(dropout=(0.2, 1.0)), "dropout"),
        (SVRPredictor(kernel="cubic"), "kernel"),
        (PolynomialPredictor(degree=0), "degree"),
    ],
)
def test_bad_params_are_named(model, match):
    Z = _states(20, 0)
    with pytest.raises(ValueError, match=match):
        model.fit(Z, _truth(Z))


def test_bad_data_is_named(tmp_path):
    Z = _states(20, 0)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        SVRPredictor().fit(Z[:, :3], _truth(Z))
    Y = _truth(Z)
    Y[3, 0] = np.nan
    with pytest.raises(ValueError, match="flagged"):
        PolynomialPredictor().fit(Z, Y)
    with pytest.raises(FileNotFoundError, match="train stage"):
        load_predictor(tmp_path / "none.pkl")
    # A pickle (what predictors used to be saved as) is refused, never unpickled.
    (tmp_path / "junk.pkl").write_bytes(b"\x80\x04K\x01.")
    with pytest.raises(ValueError, match="pickled predictor is refused"):
        load_predictor(tmp_path / "junk.pkl")
    # One of our data files that holds no predictor names the format it is not.
    from pipeline import datafile

    datafile.save(tmp_path / "other.npz", {"format": "something/else"})
    with pytest.raises(ValueError, match="format"):
        load_predictor(tmp_path / "other.npz")


def test_mlp_keeps_the_weights_of_its_best_validation_epoch():
    Z, Zv = _states(60, 7), _states(30, 8)
    rng = np.random.default_rng(9)
    Y = _truth(Z) + rng.normal(0, [0.05, 0.002], (60, 2))  # noisy labels: it overfits late
    Yv = _truth(Zv)
    kw = dict(hidden=(64, 64), epochs=400, lr=0.02, seed=1)
    best = MLPPredictor(**kw).fit(Z, Y, Zv, Yv)
    last = MLPPredictor(**kw, restore_best=False).fit(Z, Y, Zv, Yv)
    for j, out in enumerate(("beta1", "beta0")):
        curve = np.asarray(best.curves_[out]["validation"])
        e = int(np.argmin(curve))
        assert best.best_epochs_[out] == e and last.best_epochs_[out] is None
        # The curve is the loss before each epoch's step, i.e. of the weights kept at e.
        mse = float(((best.predict(Zv)[:, j] - Yv[:, j]) ** 2).mean())
        assert mse == pytest.approx(curve[e], rel=1e-6)
        mse_last = float(((last.predict(Zv)[:, j] - Yv[:, j]) ** 2).mean())
        assert mse <= mse_last + 1e-15
