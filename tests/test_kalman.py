"""The ball's Kalman filter: the matrices of eqs 4.10-4.13, and tracking a simulated ball."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.estimation.kalman import BallKalman, H, KalmanParams, process_noise, transition
from pipeline.sim.game import PinballGame

FRAME_NS = 20_000_000  # 50 Hz


def test_matrices_are_the_thesis_equations():
    dt, sa = 0.02, 3.0
    f = transition(dt)
    assert f[0].tolist() == [1, dt, 0.5 * dt * dt, 0, 0, 0]
    assert f[4].tolist() == [0, 0, 0, 0, 1, dt]
    q1 = sa**2 * np.array(
        [[dt**4 / 4, dt**3 / 2, dt**2 / 2], [dt**3 / 2, dt**2, dt], [dt**2 / 2, dt, 1]]
    )
    q = process_noise(dt, sa)
    np.testing.assert_allclose(q[:3, :3], q1, rtol=1e-12)  # eq 4.12 as printed
    np.testing.assert_allclose(q[3:, 3:], q1, rtol=1e-12)
    assert not q[:3, 3:].any()
    assert H.tolist() == [[1, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]]
    kf = BallKalman(KalmanParams(sigma_b=0.002))
    assert kf.kf.R.tolist() == [[4e-6, 0], [0, 4e-6]]


def _rolling_ball(seconds=0.6, seed=0):
    g = PinballGame("default", seed=seed)
    g.place_ball(g.pf.starts["open_incline"], (0.05, 0.35))  # up the slope and back
    truth = []
    for k in range(int(seconds / 0.02)):
        assert not [e for e in g.advance(0.02) if e.kind == "contact"]  # free rolling only
        truth.append(((k + 1) * FRAME_NS, g.ball_state()))
    return g, truth


def test_tracks_a_rolling_ball_from_noisy_positions():
    g, truth = _rolling_ball()
    rng = np.random.default_rng(1)
    kf = BallKalman(KalmanParams(sigma_b=0.0015))
    errors = []
    for i, (t, (x, y, vx, vy)) in enumerate(truth):
        m = kf.update(t, (x + rng.normal(0, 0.0015), y + rng.normal(0, 0.0015)))
        if i >= 10:  # after the track has settled
            errors.append((m[1] - vx, m[4] - vy))
    err = np.asarray(errors)
    assert np.sqrt((err**2).mean()) < 0.03  # m/s, from 1.5 mm position noise at 50 Hz
    # The acceleration it found is the rolling ball's, 5/7 g sin(theta), down the slope.
    assert m[5] == pytest.approx(-5 / 7 * g.pf.table.slope_gravity, abs=0.15)
    # Predicting ahead follows eqs 4.4-4.7.
    ahead = kf.state_at(truth[-1][0] + 10_000_000)
    assert ahead[3] == pytest.approx(m[3] + m[4] * 0.01 + 0.5 * m[5] * 1e-4)


def test_gates_an_outlier_and_restarts_when_the_motion_changes():
    _, truth = _rolling_ball()
    kf = BallKalman()
    for t, (x, y, *_rest) in truth[:15]:
        kf.update(t, (x, y))
    t, (x, y, *_rest) = truth[15]
    before = kf.restarts
    kf.update(t, (x + 0.05, y))  # a reflection 5 cm off: dropped
    assert kf.rejected == 1 and kf.restarts == before
    # A bounce: from now on the ball is somewhere else every frame; the filter restarts.
    for t, (x, y, *_rest) in truth[16:19]:
        kf.update(t, (x - 0.2, y + 0.1))
    assert kf.restarts == before + 1
    assert kf.kf.x[0] == pytest.approx(truth[18][1][0] - 0.2, abs=0.01)


def test_lost_ball_and_bad_timestamps():
    kf = BallKalman(KalmanParams(max_gap_s=0.05))
    assert kf.update(0, None) is None and not kf.tracking
    kf.update(FRAME_NS, (0.1, 0.2))
    assert kf.tracking
    kf.update(FRAME_NS * 5, (0.1, 0.2))  # 80 ms gap: a new track
    assert kf.kf.x[1] == 0.0
    with pytest.raises(ValueError, match="timestamps must increase"):
        kf.update(FRAME_NS * 5, (0.1, 0.2))
    with pytest.raises(ValueError, match="sigma_b"):
        KalmanParams(sigma_b=0)


def test_same_as_filterpy_to_float_rounding():
    """The written-out algebra is filterpy's KalmanFilter on the same matrices, step by step,
    through gating, restarts, a lost ball and an irregular frame period."""
    from filterpy.kalman import KalmanFilter

    p = KalmanParams()
    ours = BallKalman(p)
    ref = KalmanFilter(dim_x=6, dim_z=2)
    ref.H, ref.R = H.copy(), np.eye(2) * p.sigma_b**2
    rng = np.random.default_rng(3)
    t, t_ref, compared = 0, None, 0
    for k in range(300):
        t += FRAME_NS + int(rng.integers(-2_000_000, 2_000_000))
        xy = (0.3 + 0.4 * np.sin(k / 30), 0.5 + 0.3 * np.cos(k / 40))
        xy = (xy[0] + rng.normal(0, 0.001), xy[1] + rng.normal(0, 0.001))
        if k % 50 == 20:
            xy = (xy[0] + 0.1, xy[1])  # an outlier the gate drops
        restarts = ours.restarts
        was_tracking = ours.tracking
        m = ours.update(t, xy)
        if not was_tracking or ours.restarts != restarts:
            ref.x, ref.P = ours.kf.x.copy(), ours.kf.P.copy()  # (re)started: same state
        else:
            dt = (t - t_ref) * 1e-9
            ref.predict(F=transition(dt), Q=process_noise(dt, p.sigma_a))
            y = np.asarray(xy) - H @ ref.x
            d = np.sqrt(y @ np.linalg.solve(H @ ref.P @ H.T + ref.R, y))
            if d <= p.gate:
                ref.update(np.asarray(xy))
            np.testing.assert_allclose(m, ref.x, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.kf.P, ref.P, rtol=1e-9, atol=1e-15)
            compared += 1
        t_ref = t
    assert compared > 250 and ours.rejected >= 5
