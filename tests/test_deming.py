"""Deming regression (eq 5.5 labels): known answers and a brute-force orthogonal fit."""

import math

import numpy as np
import pytest

from pipeline.shots.deming import deming, launch_line


def _orthogonal_brute_force(q, r, steps=200_001):
    """Slope of the line through the centroid minimising perpendicular squared distances."""
    dq, dr = q - q.mean(), r - r.mean()
    ang = np.linspace(-math.pi / 2, math.pi / 2, steps)[1:-1]
    # distance of (dq, dr) to the line with direction (cos a, sin a): -sin a dq + cos a dr
    cost = ((-np.sin(ang)[:, None] * dq + np.cos(ang)[:, None] * dr) ** 2).sum(axis=1)
    return math.tan(ang[np.argmin(cost)])


@pytest.mark.parametrize("seed", range(5))
def test_matches_brute_force_orthogonal_fit(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0, 0.3, 12)
    r = rng.uniform(-3, 3) * q + rng.normal(0, 0.02, q.size) + 0.05
    q = q + rng.normal(0, 0.02, q.size)
    b, a = deming(q, r, 1.0)
    b_ref = _orthogonal_brute_force(q, r)
    assert math.atan(b) == pytest.approx(math.atan(b_ref), abs=2e-5)
    assert a == pytest.approx(r.mean() - b * q.mean())


def test_exact_lines_recovered():
    q = np.linspace(0.0, 0.4, 9)
    for slope, icpt in ((0.0, 0.1), (0.37, -0.02), (-2.5, 0.3), (40.0, 1.0)):
        for delta in (0.1, 1.0, 10.0):
            b, a = deming(q, slope * q + icpt, delta)
            assert b == pytest.approx(slope, rel=1e-9, abs=1e-12)
            assert a == pytest.approx(icpt, rel=1e-9, abs=1e-12)


def test_vertical_ish_lines_where_least_squares_fails():
    # points nearly along r (q almost constant): OLS of r on q is badly biased by the q
    # noise, the orthogonal fit is not.
    rng = np.random.default_rng(3)
    r = np.linspace(0, 0.5, 15)
    q_true = 0.01 * r + 0.02  # slope of r on q is 100
    q = q_true + rng.normal(0, 0.0005, r.size)
    rn = r + rng.normal(0, 0.0005, r.size)
    b, _ = deming(q, rn)
    assert math.atan(1 / b) == pytest.approx(math.atan(0.01), abs=3e-3)
    ols = np.polyfit(q, rn, 1)[0]
    assert abs(math.atan(1 / ols) - math.atan(0.01)) > abs(math.atan(1 / b) - math.atan(0.01))
    # exactly constant q: no finite slope
    b, a = deming(np.full(4, 0.1), np.arange(4.0))
    assert b == math.inf and math.isnan(a)


def test_delta_limits_are_the_two_least_squares():
    rng = np.random.default_rng(1)
    q = rng.normal(0, 1, 50)
    r = 0.7 * q + rng.normal(0, 0.5, 50)
    b_ols = np.polyfit(q, r, 1)[0]  # errors in r only: delta -> infinity
    b_inv = 1.0 / np.polyfit(r, q, 1)[0]  # errors in q only: delta -> 0
    assert deming(q, r, 1e9)[0] == pytest.approx(b_ols, rel=1e-6)
    assert deming(q, r, 1e-9)[0] == pytest.approx(b_inv, rel=1e-6)
    assert b_ols < deming(q, r, 1.0)[0] < b_inv


def test_delta_is_invariant_under_rescaling_of_q():
    # With delta = var(r err)/var(q err), scaling q by s and delta by 1/s^2 is the same fit.
    rng = np.random.default_rng(2)
    q = rng.normal(0, 1, 30)
    r = 1.3 * q + rng.normal(0, 0.4, 30)
    b, _ = deming(q, r, 2.0)
    b2, _ = deming(3.0 * q, r, 2.0 / 9.0)
    assert b2 * 3.0 == pytest.approx(b, rel=1e-10)


def test_launch_line_is_x_on_y():
    y = np.linspace(0.05, 0.3, 6)
    x = 0.4 * y + 0.02
    assert launch_line(x, y) == pytest.approx((0.4, 0.02))


@pytest.mark.parametrize(
    "args, match",
    [
        (([1.0], [1.0]), "at least 2"),
        (([1.0, 2.0], [1.0]), "same length"),
        (([1.0, np.nan], [1.0, 2.0]), "finite"),
        (([1.0, 1.0], [2.0, 2.0]), "coincide"),
    ],
)
def test_bad_input_is_refused(args, match):
    with pytest.raises(ValueError, match=match):
        deming(*args)
    with pytest.raises(ValueError, match="delta"):
        deming([0.0, 1.0], [0.0, 1.0], 0.0)
