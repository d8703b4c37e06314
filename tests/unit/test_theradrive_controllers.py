"""Closed-form checks of the Theradrive limiter, PID, field, RMS window and adaptive step."""

from __future__ import annotations

import math

import pytest

from devices.theradrive.adaptive import AdaptiveParams, RmsWindow, adapt_step
from devices.theradrive.field import (
    NODE_COUNT,
    FieldParams,
    field_torque_nm,
    node_angle_rad,
    stiffness_at,
)
from devices.theradrive.impedance import PidMeasurement, PidParams, pid_initial_state, pid_step
from devices.theradrive.limiter import LimiterParams, derived_limits_nm, limiter_torque_nm

A, ZMAX, K, FMAX = 0.148, 0.0106, 14400.0, 609.0


def test_limiter_max_deflection_is_eq_4() -> None:
    assert LimiterParams().max_deflection_rad == pytest.approx(math.sqrt(ZMAX / A))
    assert LimiterParams().max_deflection_rad == pytest.approx(0.26762, abs=1e-5)


def test_derived_limits_are_virtual_work_eq_6_and_7() -> None:
    low, high = derived_limits_nm(LimiterParams())
    slope = 2.0 * math.sqrt(A * ZMAX)
    assert low == pytest.approx(slope * K * ZMAX)
    assert high == pytest.approx(slope * FMAX)
    assert low == pytest.approx(12.09, abs=0.01)
    assert high == pytest.approx(48.24, abs=0.01)


def test_limiter_torque_matches_eq_3_and_disengages_at_setting() -> None:
    params = LimiterParams(torque_limit_nm=30.0)
    f0, theta_max = params.preload_n, params.max_deflection_rad
    theta = 0.1
    expected = 2.0 * A * theta * f0 + 2.0 * K * A**2 * theta**3
    kwargs = {"preload_n": f0, "a_m_per_rad2": A, "k_n_per_m": K, "max_rad": theta_max}
    assert limiter_torque_nm(theta, **kwargs) == pytest.approx(expected)
    assert limiter_torque_nm(theta_max, **kwargs) == pytest.approx(30.0)
    assert limiter_torque_nm(theta_max * 1.001, **kwargs) == 0.0


@pytest.mark.parametrize("setting", [5.0, 60.0])
def test_limiter_setting_outside_cam_range_is_rejected(setting: float) -> None:
    with pytest.raises(ValueError, match="torque_limit_nm"):
        LimiterParams(torque_limit_nm=setting)


def test_pid_first_tick_is_proportional_plus_integral_plus_feedforward() -> None:
    params = PidParams()
    current, state = pid_step(pid_initial_state(), PidMeasurement(10.0, 0.0, 1.0), params)
    assert current == pytest.approx(0.076 * 10.0 + 0.645 * 10.0 * 0.001 + 0.616)
    assert state.integral_n_s == pytest.approx(0.01)


def test_pid_second_tick_adds_the_derivative_term() -> None:
    params = PidParams()
    _, state = pid_step(pid_initial_state(), PidMeasurement(10.0, 0.0, 0.0), params)
    current, _ = pid_step(state, PidMeasurement(12.0, 0.0, -1.0), params)
    derivative = (12.0 - 10.0) / 0.001
    expected = 0.076 * 12.0 + 0.645 * 0.022 + 0.000897 * derivative - 0.616
    assert current == pytest.approx(expected)


def test_pid_saturates_and_does_not_wind_up() -> None:
    params = PidParams(current_limit_a=2.0)
    state = pid_initial_state()
    for _ in range(1000):
        current, state = pid_step(state, PidMeasurement(100.0, 0.0, 0.0), params)
    assert current == 2.0
    assert state.integral_n_s == pytest.approx(0.0)


def test_field_interpolation_at_nodes_and_midway() -> None:
    nodes = tuple(float(i * i) for i in range(NODE_COUNT))
    for i in range(NODE_COUNT):
        assert stiffness_at(nodes, node_angle_rad(i)) == pytest.approx(nodes[i])
    midway = 0.5 * (node_angle_rad(8) + node_angle_rad(9))
    assert stiffness_at(nodes, midway) == pytest.approx(0.5 * (64.0 + 81.0))
    assert node_angle_rad(8) == pytest.approx(0.0)
    assert node_angle_rad(9) - node_angle_rad(8) == pytest.approx(math.pi / 8.0)


def test_assistive_field_pulls_to_target_and_resistive_repels() -> None:
    params = FieldParams()
    assert field_torque_nm(-10.0, 0.1, 0.0, params) == pytest.approx(-1.0)
    assert field_torque_nm(-10.0, 0.0, 1.0, params) == pytest.approx(-1.0)  # damper c = 1
    assert field_torque_nm(10.0, 0.1, 5.0, params) == pytest.approx(1.0)
    assert field_torque_nm(10.0, 2.0, 0.0, params) == pytest.approx(2.5)  # saturated at 0.25


def test_rms_window_covers_exactly_the_last_three_seconds() -> None:
    window = RmsWindow(window_s=3.0, period_s=0.001)
    for _ in range(3000):
        window.push(1.0)
    assert window.value == pytest.approx(1.0)
    for _ in range(1500):
        window.push(0.0)
    assert window.value == pytest.approx(math.sqrt(0.5))
    for _ in range(1500):
        rms = window.push(2.0)
    assert rms == pytest.approx(math.sqrt(2.0))
    for _ in range(1500):
        rms = window.push(2.0)
    assert rms == pytest.approx(2.0)


def test_adapt_step_moves_the_quadrant_towards_resistance_when_error_is_small() -> None:
    params = AdaptiveParams(gain_nm_per_rad2_s=1.0, period_s=0.001)
    nodes = adapt_step((0.0,) * NODE_COUNT, 0.0, 0.05, params)
    step = 1.0 * (0.25 - 0.05) * 0.001
    assert nodes[8] == pytest.approx(step)
    assert nodes[7] == pytest.approx(0.5 * step) and nodes[9] == pytest.approx(0.5 * step)
    assert nodes[6] == 0.0 and nodes[10] == 0.0
    assert math.fsum(nodes) == pytest.approx(2.0 * step)


def test_plain_adaptive_mode_moves_every_node_and_assist_only_clamps() -> None:
    params = AdaptiveParams(
        gain_nm_per_rad2_s=1.0, position_dependent=False, polarity="assist_only"
    )
    assert adapt_step((0.0,) * NODE_COUNT, 1.0, 0.05, params) == (0.0,) * NODE_COUNT
    nodes = adapt_step((0.0,) * NODE_COUNT, 1.0, 0.45, params)
    assert nodes == (pytest.approx(-0.0002),) * NODE_COUNT
