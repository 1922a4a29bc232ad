"""The ball's constant-acceleration Kalman filter, exactly as thesis eqs 4.8-4.13.

State m = [x, xdot, xddot, y, ydot, yddot] (eq 4.10's order), measurement b = [x, y]. F is
eq 4.10 with dt taken from the frame timestamps (int64 ns), H eq 4.11, Q = F Qa F^T with
Qa = sigma_a^2 diag(0, 0, 1, 0, 0, 1) (eq 4.12), R = sigma_b^2 I (eq 4.13); no control input.

The model only holds between collisions (section 4.2.3), so the filter gates each
measurement on its innovation's Mahalanobis distance: a measurement far outside what the
model predicts either is an outlier (dropped) or means the motion model broke (a bounce off
a flipper or a post): after ``max_rejects`` rejections in a row the filter restarts from
the new measurements. It also restarts after a gap longer than ``max_gap_s`` (ball lost).

The algebra is filterpy's ``KalmanFilter`` predict/update (Joseph-form covariance update)
written out for this model (:class:`_Filter`): filterpy's generic version costs ~60 us a
step, mostly call overhead, and the rig runs a step per camera frame; tests check the two
agree to float rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


class _Filter:
    """The linear Kalman filter's predict and update as filterpy's ``KalmanFilter``
    computes them (predict: x = F x, P = F P F^T + Q; update: y = z - H x,
    S = H P H^T + R, K = P H^T S^-1, x = x + K y, P = (I - K H) P (I - K H)^T + K R K^T),
    written out for this model.

    F, Q (eqs 4.10, 4.12) and R (eq 4.13, diagonal) act on x and y separately and the
    start covariance is diagonal, so P never couples the axes: each axis is a 3-state
    filter with a scalar measurement, done in plain floats (numpy's per-call overhead is
    most of a 6x6 step's cost). ``x`` (6,) and ``P`` (6, 6) read and set the full state in
    eq 4.10's order, as filterpy's attributes do.
    """

    def __init__(self, r: np.ndarray):
        r = np.asarray(r, np.float64)
        if r.shape != (2, 2) or r[0, 1] or r[1, 0]:
            raise ValueError(f"R must be a diagonal 2x2 matrix (eq 4.13), got {r.tolist()}")
        self.R = r
        self.H = H.copy()
        self._r = (float(r[0, 0]), float(r[1, 1]))
        self._x = [[0.0] * 3, [0.0] * 3]  # per axis: position, velocity, acceleration
        self._p = [[[float(i == j) for j in range(3)] for i in range(3)] for _ in range(2)]

    @property
    def x(self) -> np.ndarray:
        return np.array(self._x[0] + self._x[1])

    @x.setter
    def x(self, value) -> None:
        v = [float(a) for a in np.asarray(value, np.float64).reshape(6)]
        self._x = [v[:3], v[3:]]

    @property
    def P(self) -> np.ndarray:  # noqa: N802 (filterpy's and the thesis' name)
        out = np.zeros((6, 6))
        out[:3, :3], out[3:, 3:] = self._p[0], self._p[1]
        return out

    @P.setter
    def P(self, value) -> None:  # noqa: N802
        m = np.asarray(value, np.float64).reshape(6, 6)
        if m[:3, 3:].any() or m[3:, :3].any():
            raise ValueError("P must not couple x and y: the model keeps them independent")
        self._p = [m[:3, :3].tolist(), m[3:, 3:].tolist()]

    def predict(self, dt: float, sigma_a: float) -> None:
        h = 0.5 * dt * dt
        q = sigma_a * sigma_a
        qhh, qhd, qh, qdd, qd = q * h * h, q * h * dt, q * h, q * dt * dt, q * dt
        for axis in (0, 1):
            x0, x1, x2 = self._x[axis]
            self._x[axis] = [x0 + dt * x1 + h * x2, x1 + dt * x2, x2]
            (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._p[axis]
            # B = F P (row by row), then B F^T + Q with Q = q g g^T, g = (h, dt, 1).
            b00 = p00 + dt * p10 + h * p20
            b01 = p01 + dt * p11 + h * p21
            b02 = p02 + dt * p12 + h * p22
            b10, b11, b12 = p10 + dt * p20, p11 + dt * p21, p12 + dt * p22
            self._p[axis] = [
                [b00 + dt * b01 + h * b02 + qhh, b01 + dt * b02 + qhd, b02 + qh],
                [b10 + dt * b11 + h * b12 + qhd, b11 + dt * b12 + qdd, b12 + qd],
                [p20 + dt * p21 + h * p22 + qh, p21 + dt * p22 + qd, p22 + q],
            ]  # fmt: skip

    def innovation(self, z: tuple[float, float]) -> tuple[tuple[float, float], float]:
        """The innovation y = z - H x and its squared Mahalanobis distance y^T S^-1 y."""
        y = (z[0] - self._x[0][0], z[1] - self._x[1][0])
        s0 = self._p[0][0][0] + self._r[0]
        s1 = self._p[1][0][0] + self._r[1]
        return y, y[0] * y[0] / s0 + y[1] * y[1] / s1

    def update(self, y: tuple[float, float]) -> None:
        for axis in (0, 1):
            (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._p[axis]
            r, e = self._r[axis], y[axis]
            s = p00 + r
            k0, k1, k2 = p00 / s, p10 / s, p20 / s  # K = P H^T S^-1
            x0, x1, x2 = self._x[axis]
            self._x[axis] = [x0 + k0 * e, x1 + k1 * e, x2 + k2 * e]
            # Joseph form: A = (I - K H) P, then A (I - K H)^T + K R K^T.
            a00, a01, a02 = p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02
            a10, a11, a12 = p10 - k1 * p00, p11 - k1 * p01, p12 - k1 * p02
            a20, a21, a22 = p20 - k2 * p00, p21 - k2 * p01, p22 - k2 * p02
            rk0, rk1, rk2 = r * k0, r * k1, r * k2
            self._p[axis] = [
                [a00 - a00 * k0 + rk0 * k0, a01 - a00 * k1 + rk0 * k1, a02 - a00 * k2 + rk0 * k2],
                [a10 - a10 * k0 + rk1 * k0, a11 - a10 * k1 + rk1 * k1, a12 - a10 * k2 + rk1 * k2],
                [a20 - a20 * k0 + rk2 * k0, a21 - a20 * k1 + rk2 * k1, a22 - a20 * k2 + rk2 * k2],
            ]  # fmt: skip


class BallKalman:
    """Filters ball positions (m, playfield frame) stamped in int64 ns.

    ``update(t_ns, xy)`` takes a measurement (or ``None`` for a frame without the ball) and
    returns the filtered state, or None while there is no track. ``state_at(t_ns)`` predicts
    the state at another time without changing the filter (the MPC's eqs 5.10-5.13).
    """

    def __init__(self, params: KalmanParams | None = None):
        self.p = params or KalmanParams()
        self.kf = _Filter(np.eye(2) * self.p.sigma_b**2)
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
        kf.predict(dt, self.p.sigma_a)
        self.t_ns = t_ns
        y, d2 = kf.innovation((float(xy[0]), float(xy[1])))
        d = math.sqrt(max(d2, 0.0))
        if d > self.p.gate:
            self.rejected += 1
            self.rejects += 1
            if self.rejects >= self.p.max_rejects:  # not an outlier: the motion changed
                self.restarts += 1
                self._start(t_ns, xy)
            return kf.x.copy()
        self.rejects = 0
        kf.update(y)
        return kf.x.copy()

    def state_at(self, t_ns: int) -> np.ndarray:
        """The state predicted to ``t_ns`` by eqs 4.4-4.7 (the filter is left unchanged)."""
        if self.t_ns is None:
            raise RuntimeError("no track: update() the filter with a measurement first")
        dt = (t_ns - self.t_ns) * NS
        # F m of eq 4.10 per axis in plain floats: a BLAS matrix product's summation order
        # depends on the CPU's kernel, and z_F must be the same on every machine.
        out = []
        for p, v, a in (self.kf.x[0:3], self.kf.x[3:6]):
            p, v, a = float(p), float(v), float(a)
            out += [p + v * dt + 0.5 * a * dt * dt, v + a * dt, a]
        return np.array(out)

    @staticmethod
    def z(state: np.ndarray) -> tuple[float, float, float, float]:
        """The MPC's state z = (x, y, xdot, ydot) from m (section 5.1)."""
        return (float(state[0]), float(state[3]), float(state[1]), float(state[4]))
