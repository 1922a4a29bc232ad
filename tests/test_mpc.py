"""The MPC of thesis 5.2: eqs 5.9-5.13, the solvers, SAC / A-SAC timing, and closed-loop
aiming in a synthetic world whose launch mapping is known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.control.engine import TrajectoryPredictionEngine, aim_error, future_states
from pipeline.control.mpc import TICK_S, MPCController, in_polygon
from pipeline.control.oracle import FixedTimeController, OracleController, search_flip_time
from pipeline.control.solvers import sampling, secant
from pipeline.estimation.kalman import BallKalman, KalmanParams
from pipeline.playfield import load_playfield

PF = load_playfield("default")
PERIOD = 0.02  # 50 Hz camera
# The synthetic world: a ball rolling down the left flipper at constant acceleration.
P0, V0, A0 = np.array([-0.01, 0.03]), np.array([0.45, -0.30]), np.array([0.10, -0.30])


def true_m(t: float) -> np.ndarray:
    """The world's exact Kalman-ordered state at time t."""
    p = P0 + V0 * t + 0.5 * A0 * t * t
    v = V0 + A0 * t
    return np.array([p[0], v[0], A0[0], p[1], v[1], A0[1]])


class WorldPredictor:
    """The world's exact launch mapping z -> (beta1, beta0): the steeper, the earlier."""

    def __init__(self):
        self.calls = 0

    def predict(self, Z):
        self.calls += 1
        Z = np.asarray(Z, float)
        x, xdot = Z[:, 0], Z[:, 2]
        return np.column_stack([1.2 - 15.0 * x + 0.2 * xdot, 0.5 * x])


def launch_error(t_flip: float, target) -> float:
    """The true e_d of a flip at t_flip in the world."""
    m = true_m(t_flip)
    z = np.array([[m[0], m[3], m[1], m[4]]])
    return float(aim_error(target, WorldPredictor().predict(z))[0])


def shoot(ctrl, phase: float, noise: float = 0.0, seed: int = 0):
    """Run the world's frames through a Kalman filter and ``ctrl``; the shot's true error
    (m) and its decision, or (None, None) when it never fired."""
    rng = np.random.default_rng(seed)
    kf = BallKalman(KalmanParams(sigma_b=max(noise, 1e-4)))
    ctrl.reset()
    for k in range(40):
        t = phase + k * PERIOD
        t_ns = round(t * 1e9)
        pos = true_m(t)[[0, 3]] + noise * rng.standard_normal(2)
        m = kf.update(t_ns, tuple(pos))
        d = ctrl.decide(t_ns, k, m, PERIOD)
        if d is not None and d.fire:
            fire_t = t + ctrl.lead_frames * PERIOD + d.delay_s  # rig.loop's fire instant
            return launch_error(fire_t, ctrl.engine.target), d
    return None, None


TARGET = PF.targets["A"].center


class FakeClock:
    """A clock that advances ``step_ns`` per look: decisions take no wall time here, so a
    loaded machine cannot make one late (the deadline has its own test)."""

    def __init__(self, step_ns: int = 1_000):
        self.t, self.step = 0, step_ns

    def __call__(self) -> int:
        self.t += self.step
        return self.t


def mpc(**kw) -> MPCController:
    """An MPC on the world's exact predictor aiming at A, with a fake clock."""
    kw.setdefault("clock", FakeClock())
    return MPCController(WorldPredictor(), "A", PF, **kw)


def test_future_states_are_eqs_5_10_to_5_13_as_the_kalman_predicts():
    kf = BallKalman()
    for k in range(8):
        t = 0.013 + k * PERIOD
        kf.update(round(t * 1e9), tuple(true_m(t)[[0, 3]]))
    m = kf.state_at(kf.t_ns)
    delays = np.array([0.0, 0.001, 0.0073, 0.02])
    z = future_states(m, delays)
    for d, row in zip(delays, z, strict=True):
        want = BallKalman.z(kf.state_at(kf.t_ns + round(d * 1e9)))
        np.testing.assert_allclose(row, want, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        future_states(m[:4], 0.0)


def test_e_d_sign_and_magnitude_on_known_lines():
    # x = 0 (the y axis): a target at +x is on the positive side.
    lines = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.05]])
    assert aim_error((0.1, 0.5), lines[:1])[0] == pytest.approx(0.1)
    assert aim_error((-0.1, 0.5), lines[1:2])[0] == pytest.approx(-0.1)
    # x = y: (1, 0) is 1/sqrt(2) from it; points on a line have e_d = 0.
    assert aim_error((1.0, 0.0), lines[2:3])[0] == pytest.approx(1 / math.sqrt(2))
    assert aim_error((0.3, 0.3), lines[2:3])[0] == pytest.approx(0.0)
    assert aim_error((0.05, 7.0), lines[3:4])[0] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="beta1, beta0"):
        aim_error((0, 0), np.zeros(2))


def test_sampling_and_secant_agree_and_sampling_makes_one_call():
    target = TARGET
    for t in (0.02, 0.03, 0.035, 0.045):
        m = true_m(t)
        pred = WorldPredictor()
        eng = TrajectoryPredictionEngine(pred, target)
        a = sampling(eng, m, 0.0, PERIOD, 20)
        assert pred.calls == 1
        b = secant(TrajectoryPredictionEngine(WorldPredictor(), target), m, 0.0, PERIOD)
        assert (a.delay is None) == (b.delay is None)
        if a.delay is not None:
            assert abs(a.delay - b.delay) < 2e-6
            assert abs(launch_error(t + b.delay, target)) < 1e-7  # the secant is exact
    # Somewhere in these windows the shot is found.
    roots = [sampling(TrajectoryPredictionEngine(WorldPredictor(), target), true_m(t), 0, PERIOD)
             for t in np.arange(0.0, 0.2, PERIOD)]  # fmt: skip
    assert sum(r.delay is not None for r in roots) == 1


def test_solvers_say_none_without_a_crossing_and_refuse_bad_windows():
    eng = TrajectoryPredictionEngine(WorldPredictor(), TARGET)
    assert sampling(eng, true_m(0.0), 0.0, PERIOD).delay is None
    assert secant(eng, true_m(0.0), 0.0, PERIOD).delay is None
    assert sampling(eng, true_m(0.0), 0.0, PERIOD).e_lo < 0
    with pytest.raises(ValueError, match="lo < hi"):
        sampling(eng, true_m(0.0), 0.02, 0.01)
    with pytest.raises(ValueError, match="n >= 2"):
        sampling(eng, true_m(0.0), 0.0, 0.02, n=1)


def test_asac_delays_lie_on_the_half_microsecond_tick():
    fired = 0
    for phase in np.linspace(0.0, PERIOD, 13, endpoint=False):
        ctrl = mpc(mode="asac")
        _, d = shoot(ctrl, phase)
        assert d is not None
        fired += 1
        ticks = d.delay_s / TICK_S
        assert abs(ticks - round(ticks)) < 1e-6
        assert 0 <= d.delay_s < PERIOD
        assert d.latency_us > 0
    assert fired == 13


def test_sac_fires_only_at_frame_instants_and_asac_is_tighter():
    sac_err, asac_err = [], []
    for phase in np.linspace(0.0, PERIOD, 17, endpoint=False):
        e, d = shoot(mpc(mode="sac"), phase)
        assert d.fire and d.delay_s == 0.0
        sac_err.append(abs(e))
        e, d = shoot(mpc(mode="asac"), phase)
        asac_err.append(abs(e))
    # SAC's error is set by the frame grid: up to half a period of ball travel.
    assert max(asac_err) < 2e-4
    assert np.mean(sac_err) > 10 * np.mean(asac_err)


@pytest.mark.parametrize("solver,lead", [("sampling", 1), ("secant", 1), ("sampling", 0)])
def test_the_controller_hits_with_the_exact_predictor_through_a_noisy_kalman(solver, lead):
    errs = []
    for seed, phase in enumerate(np.linspace(0.0, PERIOD, 10, endpoint=False)):
        ctrl = mpc(solver=solver, lead_frames=lead)
        e, d = shoot(ctrl, phase, noise=2e-4, seed=seed)
        assert d is not None, "the controller never fired"
        errs.append(abs(e))
        assert sum(entry.fire for entry in ctrl.log) == 1  # once per shot
    # 0.95 in tolerance of targets A and B is 24 mm; the exact model aims within a few.
    assert max(errs) < 0.005


def test_a_late_decision_is_not_fired_and_says_why():
    ctrl = mpc(clock=FakeClock(25_000_000))  # every look at the clock: 25 ms later
    e, d = shoot(ctrl, 0.004)
    assert d is None and e is None
    late = [x for x in ctrl.log if x.reason.startswith("late")]
    assert late and not any(x.fire for x in ctrl.log)
    assert all(x.latency_us == pytest.approx(25_000) for x in ctrl.log)
    # With a deadline it meets, the same controller fires.
    ctrl = mpc(clock=FakeClock(25_000_000), deadline_s=0.03)
    assert shoot(ctrl, 0.004)[1] is not None
    # The lockstep simulator records the latency but does not enforce the deadline.
    ctrl = mpc(clock=FakeClock(25_000_000), enforce_deadline=False)
    d = shoot(ctrl, 0.004)[1]
    assert d.fire and d.latency_us == pytest.approx(25_000)


def test_only_in_the_control_region_and_approaching():
    ctrl = mpc()
    m = true_m(0.04)
    assert ctrl.active(m)
    up = m.copy()
    up[4] = +0.3  # moving up the playfield: a launched ball, not one to shoot
    assert not ctrl.active(up)
    far = m.copy()
    far[3] = 0.3
    assert not ctrl.active(far)
    assert ctrl.decide(0, 0, far, PERIOD) is None
    assert ctrl.decide(0, 0, None, PERIOD) is None
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert in_polygon(0.5, 0.5, square) and not in_polygon(1.5, 0.5, square)


def test_bad_arguments_are_refused_clearly():
    with pytest.raises(ValueError, match="mode 'fast' unknown"):
        MPCController(WorldPredictor(), "A", PF, mode="fast")
    with pytest.raises(ValueError, match="solver 'newton' unknown"):
        MPCController(WorldPredictor(), "A", PF, solver="newton")
    with pytest.raises(ValueError, match="target 'Z' is not on playfield"):
        MPCController(WorldPredictor(), "Z", PF)
    with pytest.raises(TypeError, match="predict"):
        MPCController(object(), "A", PF)


def test_oracle_search_finds_the_true_flip_time_and_fires_on_it():
    forks = []

    def outcome(t):
        forks.append(t)
        return launch_error(t, TARGET)

    grid = np.arange(0.0, 0.2, 0.004)
    t_star = search_flip_time(outcome, grid, tol_m=1e-9)
    assert abs(launch_error(t_star, TARGET)) < 1e-8
    assert len(forks) < 60  # a coarse scan to the bracket, then a few Illinois steps
    assert search_flip_time(lambda t: 1.0, grid) is None
    # NaN (a flip with no launch line) breaks a bracket instead of faking a crossing.
    assert search_flip_time(lambda t: math.nan if t < 0.1 else -1.0, grid) is None
    with pytest.raises(ValueError, match="increasing"):
        search_flip_time(outcome, grid[::-1])
    oracle = OracleController()
    t_plan = oracle.plan(lambda t: launch_error(t, TARGET), grid)
    assert abs(launch_error(t_plan, TARGET)) < 1e-5 and oracle.forks > 0
    # Frames at -33 ms + k * 20 ms: the frame two periods before t_star's period fires it
    # (lead 1: on the next edge plus the delay), on the tick grid.
    decisions = []
    for k in range(14):
        t = -0.033 + k * PERIOD
        d = oracle.decide(round(t * 1e9), k, None, PERIOD)
        if d is not None:
            decisions.append((t, d))
    assert len(decisions) == 1
    t, d = decisions[0]
    assert abs(t + PERIOD + d.delay_s - t_plan) <= TICK_S / 2 + 1e-12
    # A frame that comes too late for the time fires at its earliest instant.
    late = FixedTimeController(0.05)
    d = late.decide(round(0.041 * 1e9), 0, None, PERIOD)
    assert d.fire and d.delay_s == 0.0 and "late" in d.reason
