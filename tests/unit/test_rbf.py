"""Closed-form checks of the RBF networks (devices.learners.rbf) and eq. 15 / eq. 7-8 / eq. 10."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.learners.rbf import (
    SpatialGrid,
    TimeGrid,
    adaptive_update,
    block_regressor,
    feedforward,
    min_norm_correction,
)
from devices.pneu_wrex.control import (
    AdaptiveParams,
    SpatialBasis,
    effective_gains,
    initial_state,
    step,
)


def test_value_at_a_centre_is_one_and_neighbours_follow_eq_8():
    grid = AdaptiveParams().grid
    centre = grid.centres_m[37]
    g = grid.values(centre)
    assert g[37] == pytest.approx(1.0)
    distances = np.linalg.norm(grid.centres_m - centre, axis=1)
    np.testing.assert_allclose(g, np.exp(-(distances**2) / (2 * 0.0762**2)), rtol=1e-12)


def test_regressor_is_3_by_360_and_y_a_equals_a_g():
    grid = AdaptiveParams().grid
    g = grid.values(np.array([-0.1, 0.3, -0.2]))
    y = block_regressor(g, 3)
    assert y.shape == (3, 360)
    amplitudes = np.random.default_rng(0).normal(size=(3, 120))
    np.testing.assert_allclose(y @ amplitudes.ravel(), feedforward(amplitudes, g))
    np.testing.assert_allclose(y @ y.T, (g @ g) * np.eye(3))


def test_eq_15_update_on_a_known_input():
    g = np.array([1.0, 0.5])
    a = np.array([[2.0, 0.0]])
    ff = feedforward(a, g)  # 2 N
    sliding = np.array([0.1])
    adaptive_update(a, g, ff, sliding, decay=0.25, gamma_dt=3.0)
    # a -= (0.25 * 2 / 1.25 + 3 * 0.1) g = 0.7 g
    np.testing.assert_allclose(a, [[2.0 - 0.7, -0.35]])


def test_forgetting_decays_the_force_at_rate_one_over_tau():
    params = AdaptiveParams(tau_s=10.0)
    g = params.grid.values(np.array([-0.1, 0.3, -0.2]))
    a = np.random.default_rng(1).normal(size=(3, 120))
    f0 = feedforward(a, g)
    for _ in range(1000):
        adaptive_update(a, g, feedforward(a, g), np.zeros(3), decay=params.decay, gamma_dt=0.0)
    np.testing.assert_allclose(feedforward(a, g), f0 * math.exp(-1.0 / 10.0), rtol=1e-9)


def test_effective_gains_of_eq_19_match_the_paper_on_a_grid_with_upsilon_5_45():
    # spacing = sigma at a node of the middle of three z layers gives upsilon = 5.45 (eq. 19);
    # tolerance 0.5 %: the paper rounds upsilon, g_P and g_I to three significant figures.
    params = AdaptiveParams(
        delta_per_s=1 / 6, basis=SpatialBasis(spacing_m=0.0762, lower_m=(-0.3, 0.15, -0.28))
    )
    node = params.grid.centres_m[(3 * 5 + 2) * 3 + 1]
    gains = effective_gains(params, params.grid.values(node))
    assert gains.upsilon == pytest.approx(5.45, rel=5e-3)
    assert gains.gp_n_per_m == pytest.approx(109.0, rel=5e-3)
    assert gains.gi_n_per_m_s == pytest.approx(13.4, rel=5e-3)
    assert gains.gd_n_s_per_m == 7.0


def test_upsilon_of_the_10_cm_grid_is_the_product_of_axis_sums():
    params = AdaptiveParams()
    node = params.grid.centres_m[(3 * 5 + 2) * 3 + 1]
    r = (0.10 / 0.0762) ** 2
    axis = 1 + 2 * math.exp(-r) + 2 * math.exp(-4 * r) + 2 * math.exp(-9 * r)
    z_axis = 1 + 2 * math.exp(-r)
    expected = axis * (1 + 2 * math.exp(-r) + 2 * math.exp(-4 * r)) * z_axis
    g = params.grid.values(node)
    assert float(g @ g) == pytest.approx(expected, rel=1e-3)
    assert axis**2 * z_axis == pytest.approx(expected, rel=5e-3)


def test_switching_correction_of_eq_7_8_makes_the_force_continuous():
    grid = SpatialGrid.even((0.0, 0.0), (7, 7), 0.04, 0.04)
    rng = np.random.default_rng(2)
    old, new = rng.normal(size=(2, 49)), rng.normal(size=(2, 49))
    g = grid.values(np.array([0.11, 0.13]))
    corrected = new + min_norm_correction(old, new, g)
    np.testing.assert_allclose(feedforward(corrected, g), feedforward(old, g))
    # minimum norm: the correction lies in the row space of Y (proportional to g per axis)
    corr = corrected - new
    np.testing.assert_allclose(corr / g, np.repeat((corr / g)[:, :1], 49, axis=1))


def test_far_outside_the_grid_nothing_is_learnt_and_nothing_becomes_nan():
    # a mass that fell far below the grid: every Gaussian underflows to 0, so Y Y^T = 0 and
    # the forgetting term and the eq. 8 correction would be 0 / 0
    grid = SpatialGrid.even((0.0, 0.0), (7, 7), 0.04, 0.03)
    g = grid.values(np.array([[0.1, -5.0], [0.1, 0.1]]))  # batch: outside, inside
    assert not g[0].any() and g[1].any()
    a = np.ones((2, 2, 49))
    adaptive_update(a, g, feedforward(a, g), np.ones((2, 2)), decay=0.01, gamma_dt=0.1)
    np.testing.assert_array_equal(a[0], 1.0)
    assert np.isfinite(a).all() and (a[1] != 1.0).any()
    single = np.ones((2, 49))
    adaptive_update(single, g[0], feedforward(single, g[0]), np.ones(2), decay=0.01, gamma_dt=0.1)
    np.testing.assert_array_equal(single, 1.0)
    np.testing.assert_array_equal(min_norm_correction(single, 2 * single, g[0]), 0.0)


def test_cyclic_overlap_of_eq_10():
    grid = TimeGrid(period_s=5.0, count=49, sigma_s=0.1, overlap=0.1)
    plain = TimeGrid(period_s=5.0, count=49, sigma_s=0.1, overlap=0.0)
    start, end = grid.values(0.0), grid.values(5.0 - 1e-9)
    # at t = 0 the last Gaussian (centre T) adds its copy one period back: g_48(0) = g_48(T)
    assert start[-1] == pytest.approx(1.0)
    assert plain.values(0.0)[-1] == pytest.approx(math.exp(-(5.0**2) / 0.02))
    np.testing.assert_allclose(start, end, atol=1e-6)
    mid = grid.values(2.5)
    np.testing.assert_allclose(mid, plain.values(2.5))


def test_bad_grids_are_value_errors():
    with pytest.raises(ValueError, match="overlap"):
        TimeGrid(period_s=1.0, count=3, sigma_s=0.1, overlap=0.7)
    with pytest.raises(ValueError, match="n_axes"):
        AdaptiveParams(n_axes=2)


def test_evaluators_equal_the_batched_values():
    rng = np.random.default_rng(3)
    grid = AdaptiveParams().grid
    g_of = grid.evaluator()
    for point in rng.uniform([-0.6, 0.0, -0.5], [0.4, 0.6, 0.0], size=(50, 3)):
        np.testing.assert_allclose(g_of(point), grid.values(point), rtol=1e-12, atol=0.0)
    plane = SpatialGrid.even((0.0, 0.0), (7, 7), 0.04, 0.03)
    point = np.array([0.11, 0.13])
    np.testing.assert_allclose(plane.evaluator()(point), plane.values(point), rtol=1e-12)
    times = TimeGrid(period_s=5.0, count=49, sigma_s=0.1, overlap=0.1)
    t_of = times.evaluator()
    for t in [0.0, 0.3, 0.5, 2.5, 4.5, 4.7, 5.0 - 1e-9, 7.3]:
        np.testing.assert_allclose(t_of(t), times.values(t), rtol=1e-12, atol=1e-300)


def test_controller_step_matches_eq_1_and_the_reference_update():
    params = AdaptiveParams()
    state = initial_state(params, np.random.default_rng(4).normal(size=(1, 3, 120)))
    reference = state.amplitudes[0].copy()
    m = np.array([-0.1, 0.31, -0.2, 0.05, 0.0, -0.02, -0.12, 0.3, -0.19, 0.1, 0.0, 0.0, 0, 0])
    force, state = step(state, m, params)
    g = params.grid.values(m[:3])
    ff = feedforward(reference, g)
    err, err_rate = m[:3] - m[6:9], m[3:6] - m[9:12]
    np.testing.assert_allclose(force, ff - 70.0 * err - 7.0 * err_rate, rtol=1e-12)
    adaptive_update(
        reference, g, ff, err_rate + 6.0 * err, decay=params.decay, gamma_dt=params.gamma_dt
    )
    np.testing.assert_allclose(state.amplitudes[0], reference, rtol=1e-12, atol=1e-15)
