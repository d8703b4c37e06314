"""Closed-form checks of the simulated patient: eq. 12, eq. 11 and the arm kinematics."""

from __future__ import annotations

import math

import pytest

from devices.theradrive.patient import (
    ArmGains,
    ArmGeometry,
    arm_forward_m,
    arm_inverse_rad,
    arm_joint_rates,
    hand_on_crank_m,
    pd_torques_nm,
    perturb_angle_rad,
)
from devices.theradrive.tracking import TrackingParams, TrackingTrajectory

GEO = ArmGeometry(-0.30, -0.20, 0.25, 0.35, 0.2)


def test_eq_12_printed_form() -> None:
    assert perturb_angle_rad(0.3, 0.25, 1.0) == pytest.approx(0.3 + 0.25 * (0.3 - 0.5))
    assert perturb_angle_rad(-0.3, 0.25, 1.0) == pytest.approx(-0.3 + 0.25 * (0.7 - 0.5))
    assert perturb_angle_rad(1.7, 0.0, 1.0) == 1.7


def test_eq_12_with_phase_peaks_at_plus_minus_one_radian() -> None:
    a = 0.25
    assert perturb_angle_rad(0.0, a, 2.0, 1.0) == pytest.approx(0.0)
    assert perturb_angle_rad(0.999, a, 2.0, 1.0) - 0.999 == pytest.approx(a, abs=1e-3)
    assert perturb_angle_rad(1.001, a, 2.0, 1.0) - 1.001 == pytest.approx(-a, abs=1e-3)
    assert perturb_angle_rad(-0.999, a, 2.0, 1.0) + 0.999 == pytest.approx(-a, abs=1e-3)
    assert perturb_angle_rad(0.5, a, 2.0, 1.0) == pytest.approx(1.25 * 0.5)


@pytest.mark.parametrize("angle", [-2.3, -1.3, -1.0, 0.0, 1.0, 2.3])
def test_inverse_then_forward_kinematics_returns_the_handle(angle: float) -> None:
    x, y = hand_on_crank_m(angle, GEO.crank_radius_m)
    shoulder, elbow = arm_inverse_rad(x, y, GEO)
    assert elbow > 0.0
    assert arm_forward_m(shoulder, elbow, GEO) == pytest.approx((x, y), abs=1e-12)


def test_joint_rates_move_the_hand_along_the_crank_circle() -> None:
    angle, rate, dt = 0.4, 1.5, 1e-6
    x, y = hand_on_crank_m(angle, GEO.crank_radius_m)
    q = arm_inverse_rad(x, y, GEO)
    qd = arm_joint_rates(*q, rate, angle, GEO)
    moved = arm_forward_m(q[0] + qd[0] * dt, q[1] + qd[1] * dt, GEO)
    assert moved == pytest.approx(hand_on_crank_m(angle + rate * dt, GEO.crank_radius_m), abs=1e-11)


def test_out_of_reach_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="reach"):
        arm_inverse_rad(1.0, 1.0, GEO)


def test_eq_11_cross_coupled_pd() -> None:
    gains = ArmGains()
    shoulder, elbow = pd_torques_nm(0.1, 0.2, 1.0, 2.0, gains)
    assert elbow == pytest.approx(8.67 * 0.2 + 2.83 * 0.1 + 0.76 * 2.0 + 0.18 * 1.0)
    assert shoulder == pytest.approx(2.51 * 0.2 + 10.8 * 0.1 + 0.18 * 2.0 + 0.63 * 1.0)


def test_trajectory_starts_at_rest_and_repeats_every_4_pi_seconds() -> None:
    import numpy as np

    trajectory = TrackingTrajectory(TrackingParams(), rng=np.random.default_rng(3))
    assert trajectory.at(0.0) == (0.0, 0.0)
    later = trajectory.at(5.0)
    assert trajectory.at(5.0 + 4.0 * math.pi) == pytest.approx(later)
    value, rate = trajectory.at(10.0)
    expected = sum(
        0.5 * math.sin(w * 10.0 + p)
        for w, p in zip((0.5, 1, 1.5, 2), trajectory.phases_rad, strict=True)
    )
    assert value == pytest.approx(expected)
    step = 1e-6
    assert rate == pytest.approx((trajectory.at(10.0 + step)[0] - value) / step, rel=1e-4)
