"""What the trajectory predictors share: input checks, the z -> (beta1, beta0) contract, files.

A predictor maps the MPC state z = (x, y, xdot, ydot) (m, m/s, playfield frame), shape
(N, 4), to the launch line parameters (beta1, beta0) of eq 5.5, shape (N, 2). Predictors are
scikit-learn estimators: ``__init__`` stores its arguments unchanged, ``fit`` returns self,
learned attributes end in ``_`` (so ``sklearn.base.clone`` and the tuning work on them).

A saved predictor is a pickle of ``{"format", "class", "params", "state"}``: the
constructor arguments and the learned state as plain numpy arrays and numbers, written
atomically; :func:`load_predictor` rebuilds the estimator without refitting.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from pipeline.io import atomic_write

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
        """Write the fitted predictor to ``path`` atomically."""
        self._check_fitted()
        blob = {
            "format": FORMAT,
            "class": type(self).__name__,
            "params": self.get_params(),
            "state": self._get_state(),
        }

        def write(tmp: str) -> None:
            with open(tmp, "wb") as f:
                pickle.dump(blob, f, protocol=pickle.HIGHEST_PROTOCOL)

        atomic_write(Path(path), write)


def load_predictor(path: str | Path) -> Predictor:
    """The predictor saved at ``path`` by :meth:`Predictor.save`, ready to predict."""
    from pipeline.models import PREDICTORS  # the registry imports every predictor

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no saved predictor (run the train stage first)")
    with open(path, "rb") as f:
        blob = pickle.load(f)  # our own artefact, written by save()
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"{path}: not a saved predictor of format {FORMAT}")
    cls = {c.__name__: c for c in PREDICTORS.values()}.get(blob["class"])
    if cls is None:
        raise ValueError(f"{path}: unknown predictor class {blob['class']!r}")
    model = cls(**blob["params"])
    model._set_state(blob["state"])
    return model
