"""Same inputs, same results, whatever the order a BLAS kernel sums in (README "Same params,
same outputs"). The labels are made in exactly rounded plain floats, so their values do not
depend on the order of the frames' sums at all; the BLAS/LAPACK stages (pca, train) may
differ in the last bits and must agree within the README's tolerance, 1e-9 relative. A
BLAS kernel is chosen per CPU (tests must not switch it), so another order is made here
the way a kernel makes one: the same numbers summed in another order."""

from __future__ import annotations

import numpy as np
import pytest
from shotdata import synthetic_states

from pipeline.models import PREDICTORS
from pipeline.models.pca import fit_pca, project
from pipeline.playfield import load_playfield
from pipeline.shots.deming import launch_line
from pipeline.shots.launch import LaunchParams, launch_segment

RTOL = 1e-9  # README: the BLAS stages agree to about 1e-13; the test allows far more


def test_the_deming_fit_does_not_depend_on_the_order_of_its_points():
    rng = np.random.default_rng(1)
    y = np.linspace(0.02, 0.2, 9)
    x = 0.3 * y + 0.01 + rng.normal(0, 1e-3, y.size)
    order = rng.permutation(y.size)
    assert launch_line(x, y) == launch_line(x[order], y[order])  # exact: fsum


def test_the_launch_segment_is_found_alike_on_reversed_accumulation():
    pf = load_playfield("default")
    t = np.arange(30) * 0.02
    x = np.where(t < 0.3, 0.02, 0.02 + 1.5 * (t - 0.3))
    y = np.where(t < 0.3, 0.01, 0.01 + 2.0 * (t - 0.3))
    a = launch_segment(t, x, y, 0.3, pf.flippers["left"], pf.ball.radius, LaunchParams())
    b = launch_segment(t, x.copy(order="F"), y[::-1][::-1], 0.3, pf.flippers["left"],
                       pf.ball.radius, LaunchParams())  # fmt: skip
    assert a == b


def test_pca_agrees_within_the_tolerance_on_a_differently_laid_out_copy():
    Z, _ = synthetic_states()
    a, b = fit_pca(Z, 2, True), fit_pca(np.asfortranarray(Z[::-1])[::-1], 2, True)
    np.testing.assert_allclose(project(a, Z), project(b, Z), rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_each_predictor_agrees_within_the_tolerance_on_a_differently_laid_out_copy(name):
    Z, Y = synthetic_states()
    kw = {"epochs": 60} if name == "mlp" else {}
    a = PREDICTORS[name](**kw).fit(Z, Y)
    b = PREDICTORS[name](**kw).fit(np.asfortranarray(Z), np.asfortranarray(Y))
    np.testing.assert_allclose(a.predict(Z), b.predict(Z), rtol=RTOL, atol=1e-12)
