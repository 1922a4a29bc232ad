"""The trajectory prediction engine (TPE) of thesis 5.2.1 and the aiming error e_d of eq 5.9.

A predictor maps the state z = (x, y, xdot, ydot) (``BallKalman.z``) to the launch line
x = beta1 * y + beta0 (eq 5.5) of a flip made in that state; it is any object with the
scikit-learn style ``predict(Z (N, 4)) -> (N, 2)``, columns (beta1, beta0). The engine asks
it about the feasible future states of eqs 5.10-5.13, many candidate delays in ONE call,
because one batched call costs about as much as a single one (the thesis' sampling solver).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Predictor(Protocol):
    """What the engine needs of a trajectory predictor (pipeline.models)."""

    def predict(self, Z: np.ndarray) -> np.ndarray:  # (N, 4) -> (N, 2): beta1, beta0
        ...


def future_states(m: np.ndarray, delays: np.ndarray | float) -> np.ndarray:
    """z at ``delays`` (s) after the Kalman state ``m``, by eqs 5.10-5.13 (constant
    acceleration); one row (x, y, xdot, ydot) per delay, shape (len(delays), 4)."""
    m = np.asarray(m, dtype=float)
    if m.shape != (6,):
        raise ValueError(
            f"Kalman state must have shape (6,) [x, xdot, xddot, y, ydot, yddot], got {m.shape}"
        )
    x, xd, xdd, y, yd, ydd = m.tolist()
    d = np.asarray(delays, dtype=float).reshape(-1)
    # Rows (1, d, d^2 / 2) times the coefficients of eqs 5.10-5.13: one small matrix product
    # instead of a dozen 20-element operations (a third of the time on the hot path).
    basis = np.empty((d.size, 3))
    basis[:, 0] = 1.0
    basis[:, 1] = d
    basis[:, 2] = 0.5 * d * d
    coef = np.array(
        [
            [x, y, xd, yd],  # x_t, y_t, xdot_t, ydot_t
            [xd, yd, xdd, ydd],  # times dt
            [xdd, ydd, 0.0, 0.0],  # times dt^2 / 2
        ]
    )
    z = basis @ coef  # columns: eq 5.10, 5.11, 5.12, 5.13
    return z


def aim_error(target: tuple[float, float], lines: np.ndarray) -> np.ndarray:
    """e_d of eq 5.9: signed perpendicular distance (m) of each line from ``target``.

    ``lines`` is (N, 2) of (beta1, beta0) for x = beta1 * y + beta0. Positive when the target
    lies on the +x side of the line (the line passes to the target's left)."""
    b = np.asarray(lines, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2:
        raise ValueError(f"lines must have shape (N, 2) of (beta1, beta0), got {b.shape}")
    xt, yt = target
    return (xt - b[:, 0] * yt - b[:, 1]) / np.sqrt(b[:, 0] ** 2 + 1.0)


class TrajectoryPredictionEngine:
    """Predicted launch lines and aiming errors for future states of the ball.

    ``target`` is the aim point (x_T, y_T) in the playfield frame, m.
    """

    def __init__(self, predictor: Predictor, target: tuple[float, float]):
        if not hasattr(predictor, "predict"):
            raise TypeError(
                f"predictor {type(predictor).__name__} has no predict(Z) -> (N, 2) method"
            )
        self.predictor = predictor
        self.target = (float(target[0]), float(target[1]))
        self.calls = 0  # predictor calls, for the solvers' tests and the decision log

    def lines(self, Z: np.ndarray) -> np.ndarray:
        """(beta1, beta0) predicted for each row of ``Z`` (N, 4), in one predictor call."""
        self.calls += 1
        out = np.asarray(self.predictor.predict(np.asarray(Z, dtype=float)), dtype=float)
        if out.shape != (len(Z), 2):
            raise ValueError(
                f"{type(self.predictor).__name__}.predict returned shape {out.shape} for "
                f"{len(Z)} states; it must return (N, 2) columns (beta1, beta0)"
            )
        return out

    def errors(self, m: np.ndarray, delays: np.ndarray | float) -> np.ndarray:
        """e_d (m) of a flip ``delays`` after the state ``m`` (eq 5.15), one batched call."""
        return aim_error(self.target, self.lines(future_states(m, delays)))

    def error(self, m: np.ndarray, delay: float) -> float:
        """e_d of a flip at one delay (the secant solver's serial evaluation)."""
        return float(self.errors(m, delay)[0])
