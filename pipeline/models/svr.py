"""Support vector regression of (beta1, beta0) from z (thesis 5.4): one SVR per output.

Inputs are standardised (the SVR kernels are not scale-free, and x, y in m and speeds in
m/s differ by an order of magnitude); each output is standardised too, so that one
``epsilon`` (the width of the loss-free tube) means the same for beta1 and beta0.

libsvm stops after ``max_iter`` iterations: a poly kernel with a large gamma and C needs
~7e7 of them on 467 shots (over a minute a fit, measured), which made such trials most of
the tuning's time; at 1e6 (~6 s) they are scored as they are, a little worse (validation
RMSE 0.34 against 0.29 of the standardised beta1), and ``converged_`` says so.
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.svm import SVR

from pipeline.models.base import Predictor, check_targets, check_z

KERNELS = ("linear", "poly", "rbf", "sigmoid")


class SVRPredictor(Predictor):
    """Two scikit-learn SVRs on standardised z; kernel linear, poly, rbf or sigmoid."""

    # converged_ (whether libsvm stopped before max_iter) is a fit-time fact, not saved
    _state_names = ("z_mean_", "z_scale_", "y_mean_", "y_scale_", "gamma_", "svrs_")

    def __init__(
        self,
        kernel: str = "poly",
        C: float = 10.0,
        epsilon: float = 0.05,
        degree: int = 3,
        gamma: str | float = "scale",
        coef0: float = 1.0,
        max_iter: int = 1_000_000,
    ):
        self.kernel = kernel
        self.C = C
        self.epsilon = epsilon
        self.degree = degree
        self.gamma = gamma
        self.coef0 = coef0
        self.max_iter = max_iter

    def fit(self, Z, Y):
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        Z = check_z(Z)
        Y = check_targets(Y, len(Z))
        self.z_mean_, self.z_scale_ = _moments(Z)
        self.y_mean_, self.y_scale_ = _moments(Y)
        Zs = (Z - self.z_mean_) / self.z_scale_
        Ys = (Y - self.y_mean_) / self.y_scale_
        # the kernel coefficient as libsvm uses it ("scale": 1 / (n_features var(Z))), kept for
        # the numpy decision function
        if self.gamma == "scale":
            var = Zs.var()
            self.gamma_ = 1.0 / (Zs.shape[1] * var) if var > 0 else 1.0
        elif self.gamma == "auto":
            self.gamma_ = 1.0 / Zs.shape[1]
        else:
            self.gamma_ = float(self.gamma)
        self.svrs_ = []
        for j in range(2):
            m = SVR(
                kernel=self.kernel,
                C=self.C,
                epsilon=self.epsilon,
                degree=self.degree,
                gamma=self.gamma,
                coef0=self.coef0,
                max_iter=self.max_iter,
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)  # kept in converged_
                self.svrs_.append(m.fit(Zs, Ys[:, j]))
        cap = self.max_iter if self.max_iter > 0 else np.inf  # sklearn: -1 = no cap
        self.converged_ = all(int(np.max(m.n_iter_)) < cap for m in self.svrs_)
        return self

    def predict(self, Z) -> np.ndarray:
        self._check_fitted()
        Zs = (check_z(Z) - self.z_mean_) / self.z_scale_
        return np.column_stack([self._decision(m, Zs) for m in self.svrs_]) * self.y_scale_ + (
            self.y_mean_
        )

    def predict_sklearn(self, Z) -> np.ndarray:
        """The same prediction through scikit-learn's own ``SVR.predict`` (the reference;
        a fitted predictor only: a loaded one keeps just the arrays ``predict`` needs)."""
        self._check_fitted()
        if any(isinstance(m, _Fitted) for m in self.svrs_):
            raise RuntimeError("predict_sklearn needs the fitted SVRs; this one was loaded")
        Zs = (check_z(Z) - self.z_mean_) / self.z_scale_
        return np.column_stack([m.predict(Zs) for m in self.svrs_]) * self.y_scale_ + self.y_mean_

    def _get_state(self) -> dict:
        # An SVR object would need a pickle: its three arrays are all _decision reads.
        state = super()._get_state()
        state["svrs_"] = [
            {"support_vectors": m.support_vectors_, "dual_coef": m.dual_coef_,
             "intercept": m.intercept_}
            for m in self.svrs_
        ]  # fmt: skip
        return state

    def _set_state(self, state: dict) -> None:
        super()._set_state(state)
        self.svrs_ = [_Fitted(**s) for s in state["svrs_"]]

    def _decision(self, m: SVR, Zs: np.ndarray) -> np.ndarray:
        """sum_i dual_i K(sv_i, z) + b in numpy: scikit-learn's predict checks its input and
        calls libsvm row by row, ~0.25 ms a call; this is a few microseconds for N = 20."""
        sv, g = m.support_vectors_, self.gamma_
        if self.kernel == "rbf":
            d2 = (Zs * Zs).sum(1)[:, None] - 2.0 * Zs @ sv.T + (sv * sv).sum(1)[None, :]
            k = np.exp(-g * d2)
        else:
            dot = Zs @ sv.T
            if self.kernel == "linear":
                k = dot
            elif self.kernel == "poly":
                k = (g * dot + self.coef0) ** self.degree
            else:
                k = np.tanh(g * dot + self.coef0)
        return k @ m.dual_coef_[0] + m.intercept_[0]


class _Fitted:
    """The learned arrays of one loaded SVR: what :meth:`SVRPredictor._decision` reads."""

    def __init__(self, support_vectors, dual_coef, intercept):
        self.support_vectors_ = np.asarray(support_vectors, float)
        self.dual_coef_ = np.asarray(dual_coef, float)
        self.intercept_ = np.asarray(intercept, float)


def _moments(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sd = A.std(axis=0)
    return A.mean(axis=0), np.where(sd > 0, sd, 1.0)
