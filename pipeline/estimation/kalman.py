"""The ball's constant-acceleration Kalman filter, exactly as thesis eqs 4.8-4.13.

State m = [x, xdot, xddot, y, ydot, yddot] (eq 4.10's order), measurement b = [x, y]. F is
eq 4.10 with dt taken from the frame timestamps (int64 ns), H eq 4.11, Q = F Qa F^T with
Qa = sigma_a^2 diag(0, 0, 1, 0, 0, 1) (eq 4.12), R = sigma_b^2 I (eq 4.13); no control input.

The model only holds between collisions (section 4.2.3), so the filter gates each
measurement on its innovation's Mahalanobis distance: a measurement far outside what the
model predicts either is an outlier (dropped) or means the motion model broke (a bounce off
a flipper or a post): after ``max_rejects`` rejections in a row the filter restarts from
the new measurements. It also restarts after a gap longer than ``max_gap_s`` (ball lost).
filterpy does the algebra, behind this class so that it can be swapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

NS = 1e-9


@dataclass(frozen=True)
class KalmanParams:
    """Tuning of the filter (the thesis tuned sigma_a and sigma_b empirically)."""

    sigma_a: float = 0.5  # m/s^2: random variation of the acceleration (eq 4.12)
    sigma_b: float = 0.0015  # m: measurement noise of x and y (eq 4.13)
    gate: float = 5.0  # innovations beyond this Mahalanobis distance are rejected
    max_rejects: int = 2  # consecutive rejections that mean the model broke: restart
    max_gap_s: float = 0.1  # no measurement for longer than this: the ball is lost
    init_speed_sigma: float = 3.0  # m/s: prior spread of a fresh track's velocity
    init_accel_sigma: float = 5.0  # m/s^2: and of its acceleration

    def __post_init__(self):
        for name in ("sigma_a", "sigma_b", "gate", "max_gap_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"KalmanParams.{name} must be > 0, got {getattr(self, name)}")


def transition(dt: float) -> np.ndarray:
    """F of eq 4.10 for a step of ``dt`` seconds."""
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    out = np.zeros((6, 6))
    out[:3, :3] = f
    out[3:, 3:] = f
    return out


def process_noise(dt: float, sigma_a: float) -> np.ndarray:
    """Q = F Qa F^T of eq 4.12."""
    qa = np.zeros((6, 6))
    qa[2, 2] = qa[5, 5] = sigma_a**2
    f = transition(dt)
    return f @ qa @ f.T


H = np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, 0, 0]])  # eq 4.11


class BallKalman:
    """Filters ball positions (m, playfield frame) stamped in int64 ns.

    ``update(t_ns, xy)`` takes a measurement (or ``None`` for a frame without the ball) and
    returns the filtered state, or None while there is no track. ``state_at(t_ns)`` predicts
    the state at another time without changing the filter (the MPC's eqs 5.10-5.13).
    """

    def __init__(self, params: KalmanParams | None = None):
        self.p = params or KalmanParams()
        self.kf = KalmanFilter(dim_x=6, dim_z=2)
        self.kf.H = H.copy()
        self.kf.R = np.eye(2) * self.p.sigma_b**2
        self.t_ns: int | None = None  # time of the state
        self.rejects = 0
        self.restarts = 0
        self.rejected = 0

    @property
    def tracking(self) -> bool:
        return self.t_ns is not None

    def reset(self) -> None:
        """Forget the track (ball lost)."""
        self.t_ns = None
        self.rejects = 0

    def _start(self, t_ns: int, xy) -> None:
        p = self.p
        self.kf.x = np.array([xy[0], 0.0, 0.0, xy[1], 0.0, 0.0])
        self.kf.P = np.diag([p.sigma_b**2, p.init_speed_sigma**2, p.init_accel_sigma**2] * 2)
        self.t_ns = t_ns
        self.rejects = 0

    def update(self, t_ns: int, xy) -> np.ndarray | None:
        """Fold in the measurement ``xy`` = (x, y) taken at ``t_ns``; returns the state m."""
        if self.t_ns is not None and t_ns <= self.t_ns:
            raise ValueError(f"timestamps must increase: {t_ns} after {self.t_ns}")
        if self.t_ns is not None and (t_ns - self.t_ns) * NS > self.p.max_gap_s:
            self.reset()
        if xy is None or not all(map(math.isfinite, xy)):
            return None if self.t_ns is None else self.state_at(t_ns)
        if self.t_ns is None:
            self._start(t_ns, xy)
            return self.kf.x.copy()
        dt = (t_ns - self.t_ns) * NS
        kf = self.kf
        kf.predict(F=transition(dt), Q=process_noise(dt, self.p.sigma_a))
        self.t_ns = t_ns
        z = np.asarray(xy, float)
        y = z - H @ kf.x
        s = H @ kf.P @ H.T + kf.R
        d = math.sqrt(float(y @ np.linalg.solve(s, y)))
        if d > self.p.gate:
            self.rejected += 1
            self.rejects += 1
            if self.rejects >= self.p.max_rejects:  # not an outlier: the motion changed
                self.restarts += 1
                self._start(t_ns, xy)
            return kf.x.copy()
        self.rejects = 0
        kf.update(z)
        return kf.x.copy()

    def state_at(self, t_ns: int) -> np.ndarray:
        """The state predicted to ``t_ns`` by eqs 4.4-4.7 (the filter is left unchanged)."""
        if self.t_ns is None:
            raise RuntimeError("no track: update() the filter with a measurement first")
        return transition((t_ns - self.t_ns) * NS) @ self.kf.x

    @staticmethod
    def z(state: np.ndarray) -> tuple[float, float, float, float]:
        """The MPC's state z = (x, y, xdot, ydot) from m (section 5.1)."""
        return (float(state[0]), float(state[3]), float(state[1]), float(state[4]))
