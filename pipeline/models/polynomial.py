"""The polynomial baseline of thesis ref [22]: a polynomial fit on a two-variable state.

Ref [22] aimed with a polynomial of two variables instead of the full z. We use the two a
player reads off the table when the ball rolls over a flipper: *where* it is on the bat and
*how fast* it rolls along it. The first is the distance of the ball from the pivot
projected on the bat's direction, s = (x, y) . u; the second the speed along the bat,
v = (xdot, ydot) . u, with u the unit vector of the bat at rest (``bat_deg``, the left
flipper's rest angle of the default playfield). Where the bat meets the ball (s) sets the
launch angle; the rolling speed (v) adds to it and says how far the ball moves during the
flip. The components normal to the bat carry little: a rolling ball stays on the bat.
Everything else z holds is what the full-state models (SVR, MLP) can use beyond it.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.models.base import Predictor, check_targets, check_z


def player_state(Z, bat_deg: float) -> np.ndarray:
    """(s, v): position along the bat and speed along it (m, m/s) from z, shape (N, 2)."""
    a = math.radians(bat_deg)
    u = np.array([math.cos(a), math.sin(a)])
    return np.column_stack([Z[:, :2] @ u, Z[:, 2:] @ u])


def _monomials(S: np.ndarray, degree: int) -> np.ndarray:
    """All s^i v^j with i + j <= degree (1 first), columns in a fixed order."""
    cols = [S[:, 0] ** i * S[:, 1] ** (d - i) for d in range(degree + 1) for i in range(d, -1, -1)]
    return np.column_stack(cols)


class PolynomialPredictor(Predictor):
    """Least-squares polynomial of total ``degree`` in (s, v) for each of beta1, beta0.

    ``ridge`` is a small Tikhonov weight on the standardised monomials (not the constant)
    that keeps high degrees stable on ~100 shots.
    """

    _state_names = ("mean_", "scale_", "coef_")

    def __init__(self, degree: int = 3, bat_deg: float = -31.0, ridge: float = 1e-6):
        self.degree = degree
        self.bat_deg = bat_deg
        self.ridge = ridge

    def fit(self, Z, Y):
        if not (isinstance(self.degree, int | np.integer) and 1 <= self.degree <= 8):
            raise ValueError(f"degree must be an integer in 1..8, got {self.degree!r}")
        if not self.ridge >= 0:
            raise ValueError(f"ridge must be >= 0, got {self.ridge}")
        Z = check_z(Z)
        Y = check_targets(Y, len(Z))
        S = player_state(Z, self.bat_deg)
        self.mean_ = S.mean(axis=0)
        self.scale_ = np.where(S.std(axis=0) > 0, S.std(axis=0), 1.0)
        A = _monomials((S - self.mean_) / self.scale_, self.degree)
        reg = self.ridge * len(A) * np.eye(A.shape[1])
        reg[0, 0] = 0.0
        self.coef_ = np.linalg.solve(A.T @ A + reg, A.T @ Y)  # (monomials, 2)
        return self

    def predict(self, Z) -> np.ndarray:
        self._check_fitted()
        S = (player_state(check_z(Z), self.bat_deg) - self.mean_) / self.scale_
        return _monomials(S, self.degree) @ self.coef_
