"""Karnopp features (eq. 5, 13) and eq. 6-7 of seed 000 on a known one-field model."""

import numpy as np
import pytest

from devices.adapt_wrist.karnopp import TaskModel, karnopp_features
from devices.learners.rfwr import RfwrSnapshot

# One field: C_p = 0.2, b_p = 0.1, C_n = 0.3 (times sgn = -1), b_n = 0.1, K_p = K_n = 1.
_BETA = np.array([[0.2, 0.1, 0.3, 0.1, 1.0, 1.0, 0.0]])
_MODEL = TaskModel(
    RfwrSnapshot(np.zeros((1, 1)), np.ones((1, 1)), _BETA),
    inertia_kg_m2=0.01,
    band_rad_s=0.05,
    stiffness=True,
    viscous=True,
)


def test_features_by_velocity_sign() -> None:
    assert karnopp_features(0.5, 1.0, 0.05).tolist() == [1, 1.0, 0, 0, 0.5, 0, 1]
    assert karnopp_features(0.5, -1.0, 0.05).tolist() == [0, 0, -1, -1.0, 0, 0.5, 1]
    assert karnopp_features(0.5, 0.01, 0.05).tolist() == [0, 0, 0, 0, 0, 0, 1]
    assert karnopp_features(0.5, 1.0, 0.05, stiffness=False, viscous=False)[[1, 4]].tolist() == [
        0,
        0,
    ]


def test_model_torque_and_difficulty_scaling() -> None:
    assert _MODEL.torque_nm(0.5, 1.0) == pytest.approx(0.2 + 0.1 + 0.5)
    assert _MODEL.torque_nm(0.5, -1.0) == pytest.approx(-0.3 - 0.1 + 0.5)
    assert _MODEL.torque_nm(0.5, 1.0, 2.0) == pytest.approx(2 * 0.8)
    diff = np.array([1, 1, 1, 1, 3, 3, 1.0])  # eq. 6 element-wise: only the stiffness tripled
    assert _MODEL.torque_nm(0.5, 1.0, diff) == pytest.approx(0.3 + 1.5)


def test_eq7_integration_moving_and_sticking() -> None:
    dt = 0.001
    angle, velocity, acc = _MODEL.desired_step(0.0, 1.0, 1.0, dt)
    expected_acc = (1.0 - 0.3) / 0.01
    assert acc == pytest.approx(expected_acc)
    assert velocity == pytest.approx(1.0 + expected_acc * dt)
    assert angle == pytest.approx(velocity * dt)
    # At rest at 0.5 rad, any torque between the pull (0.5 - 0.305) and push (0.5 + 0.205) sticks.
    assert _MODEL.desired_step(0.5, 0.0, 0.6, dt) == (0.5, 0.0, 0.0)
    _, v_push, _ = _MODEL.desired_step(0.5, 0.0, 0.8, dt)
    assert v_push > 0.0
