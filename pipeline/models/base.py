"""What the trajectory predictors share: input checks, the z -> (beta1, beta0) contract, files.

A predictor maps the MPC state z = (x, y, xdot, ydot) (m, m/s, playfield frame), shape
(N, 4), to the launch line parameters (beta1, beta0) of eq 5.5, shape (N, 2). Predictors are
scikit-learn estimators: ``__init__`` stores its arguments unchanged, ``fit`` returns self,
learned attributes end in ``_`` (so ``sklearn.base.clone`` and the tuning work on them).

A saved predictor is ``{"format", "class", "params", "state"}`` in a
:mod:`pipeline.datafile` archive (arrays and JSON, never a pickle: loading one executes
nothing): the constructor arguments and the learned state as numpy arrays and numbers,
written atomically; :func:`load_predictor` rebuilds the estimator without refitting. A
trained controller (:mod:`pipeline.models.bundle`) holds the same document beside its loop
profile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from pipeline import datafile

FORMAT = "pinball-lab/predictor/1"
Z_DIM = 4
OUTPUTS = ("beta1", "beta0")


def check_z(Z, name: str = "Z") -> np.ndarray:
    """Z as a float64 (N, 4) array of finite states; a clear error otherwise."""
    Z = np.asarray(Z, dtype=float)
    if Z.ndim == 1 and Z.size == Z_DIM:
        Z = Z[None, :]
    if Z.ndim != 2 or Z.shape[1] != Z_DIM:
        raise ValueError(f"{name} must have shape (N, 4) = (x, y, xdot, ydot), got {Z.shape}")
    if not np.isfinite(Z).all():
        raise ValueError(f"{name} holds NaN or inf: drop flagged shots before fitting/predicting")
    return Z


def check_targets(Y, n: int) -> np.ndarray:
    """Y as a float64 (N, 2) array of (beta1, beta0) matching N states."""
    Y = np.asarray(Y, dtype=float)
    if Y.shape != (n, 2):
        raise ValueError(f"Y must have shape ({n}, 2) = (beta1, beta0), got {Y.shape}")
    if not np.isfinite(Y).all():
        raise ValueError("Y holds NaN or inf: drop flagged shots (flags != '') before fitting")
    if n < 3:
        raise ValueError(f"need at least 3 labelled shots to fit, got {n}")
    return Y


class Predictor(RegressorMixin, BaseEstimator):
    """Base of the z -> (beta1, beta0) predictors (see the module docstring)."""

    _state_names: tuple[str, ...] = ()  # learned attributes saved by :meth:`save`

    def predict(self, Z) -> np.ndarray:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def _check_fitted(self) -> None:
        if not all(hasattr(self, a) for a in self._state_names):
            raise RuntimeError(f"{type(self).__name__} is not fitted: call fit(Z, Y) first")

    def _get_state(self) -> dict:
        return {a: getattr(self, a) for a in self._state_names}

    def _set_state(self, state: dict) -> None:
        for a in self._state_names:
            setattr(self, a, state[a])

    def save(self, path: str | Path) -> None:
        """Write the fitted predictor to ``path`` (.npz) atomically."""
        datafile.save(path, {"format": FORMAT, "predictor": predictor_document(self)})


def predictor_document(model: Predictor) -> dict:
    """``model``'s class, constructor arguments and learned state (arrays stay arrays)."""
    model._check_fitted()
    return {
        "class": type(model).__name__,
        "params": model.get_params(),
        "state": model._get_state(),
    }


def predictor_from_document(doc: dict) -> Predictor:
    """The predictor :func:`predictor_document` described, ready to predict."""
    from pipeline.models import PREDICTORS  # the registry imports every predictor

    cls = {c.__name__: c for c in PREDICTORS.values()}.get(doc["class"])
    if cls is None:
        raise ValueError(f"unknown predictor class {doc['class']!r}; known: {sorted(PREDICTORS)}")
    model = cls(**doc["params"])
    model._set_state(doc["state"])
    return model


def load_predictor(path: str | Path) -> Predictor:
    """The predictor saved at ``path`` by :meth:`Predictor.save` (or inside a controller
    bundle), ready to predict; a ValueError names a file that is neither."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no saved predictor (run the train stage first)")
    doc = datafile.load(path)
    if not isinstance(doc, dict) or "predictor" not in doc:
        raise ValueError(f"{path}: not a saved predictor of format {FORMAT} or a controller bundle")
    try:
        return predictor_from_document(doc["predictor"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: damaged predictor ({type(e).__name__}: {e})") from None
