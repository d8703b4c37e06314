"""The Theradrive station driver and trial program: validation, safety, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from devices.theradrive.driver import TheradriveDriver
from devices.theradrive.limiter import LimiterParams
from devices.theradrive.program import TELEMETRY_CHANNELS
from devices.theradrive.sim import TheradriveSim, TheradriveSimParams
from gym_core.errors import ConfigError, SafetyError

HEALTHY = {"impairment_a": 0.0, "impairment_b": 1.0}


def _start(driver: TheradriveDriver, **overrides: object):
    arguments = {
        "task": "tracking",
        "mode": "position_adaptive",
        "difficulty": 1.0,
        "duration_s": 0.5,
        "seed": 3,
        "patient": HEALTHY,
        "learned_state": None,
    }
    arguments.update(overrides)
    return driver.start_trial(**arguments)


def _run(program) -> np.ndarray:
    rows = []
    while not program.done:
        rows.append(program.tick().copy())
    return np.array(rows)


def test_driver_identity_and_modes() -> None:
    driver = TheradriveDriver()
    assert driver.device_kind == "theradrive"
    assert driver.tasks() == ("tracking",)
    assert driver.modes() == (
        "zero_impedance",
        "constant_spring",
        "adaptive_spring",
        "position_adaptive",
    )


@pytest.mark.parametrize(
    ("override", "name"),
    [({"task": "reach"}, "task"), ({"mode": "turbo"}, "mode"), ({"difficulty": 0.0}, "difficulty")],
)
def test_bad_arguments_name_the_argument(override: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        _start(TheradriveDriver(), **override)


def test_bad_patient_and_learned_state_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="patient"):
        _start(TheradriveDriver(), patient={"impairment_a": -1.0, "impairment_b": 1.0})
    with pytest.raises(ConfigError, match="stiffness_nodes"):
        _start(TheradriveDriver(), learned_state={"stiffness_nodes_nm_per_rad": [0.0] * 3})


def test_same_seed_same_trajectory_and_other_seed_differs() -> None:
    driver = TheradriveDriver()
    first = _run(_start(driver, duration_s=3.0))
    second = _run(_start(driver, duration_s=3.0))
    other = _run(_start(driver, duration_s=3.0, seed=4))
    assert first.shape == (3000, len(TELEMETRY_CHANNELS))
    assert np.array_equal(first, second)
    assert not np.array_equal(first, other)


def test_trial_resumes_from_learned_state_and_reports_metrics() -> None:
    driver = TheradriveDriver()
    nodes = [float(-i) / 4.0 for i in range(17)]
    program = _start(driver, learned_state={"stiffness_nodes_nm_per_rad": nodes})
    rows = _run(program)
    outcome = program.outcome()
    assert outcome.success
    assert outcome.metrics["duration_s"] == pytest.approx(0.5)
    assert outcome.metrics["rms_error_rad"] == pytest.approx(np.sqrt(np.mean(rows[:, 3] ** 2)))
    learned = outcome.learned_state["stiffness_nodes_nm_per_rad"]
    assert len(learned) == 17 and learned != nodes  # adapted, starting from the given map
    largest_step = 0.6 * 0.5 * 0.25  # γ · duration · (target − 0): the fastest possible drift
    assert max(abs(a - b) for a, b in zip(learned, nodes, strict=True)) <= largest_step + 1e-9


def test_zero_impedance_keeps_the_learned_map_and_renders_no_field() -> None:
    nodes = [1.0] * 17
    program = _start(
        TheradriveDriver(),
        mode="zero_impedance",
        learned_state={"stiffness_nodes_nm_per_rad": nodes},
    )
    rows = _run(program)
    assert np.all(rows[:, TELEMETRY_CHANNELS.index("commanded_force_n")] == 0.0)
    assert program.outcome().learned_state["stiffness_nodes_nm_per_rad"] == nodes


def test_constant_spring_stiffness_follows_difficulty() -> None:
    program = _start(TheradriveDriver(), mode="constant_spring", difficulty=0.5)
    rows = _run(program)
    column = rows[:, TELEMETRY_CHANNELS.index("stiffness_at_ee_nm_per_rad")]
    assert np.all(column == pytest.approx(-2.0))


def test_torque_above_the_limiter_setting_disengages_and_raises_safety_error() -> None:
    # A stiff assistive spring (−40 N·m/rad) against a severely impaired arm that aims 90 % past
    # the target: the torque needed exceeds the minimum 12.1 N·m setting, the follower leaves
    # the cam, and the program must stop with the device in its safe state.
    device = TheradriveSim(TheradriveSimParams(limiter=LimiterParams(torque_limit_nm=12.1)))
    driver = TheradriveDriver(device, constant_spring_nm_per_rad=40.0)
    program = _start(
        driver,
        mode="constant_spring",
        difficulty=1e-6,
        duration_s=20.0,
        patient={"impairment_a": 0.9, "impairment_b": 2.0, "phase_rad": 1.0},
    )
    with pytest.raises(SafetyError) as caught:
        _run(program)
    assert caught.value.reason == "torque_limiter_disengaged"
    assert device.limiter_disengaged and device.safe_state
    assert device.measure()[3] == 0.0
    assert abs(device.limiter_deflection_rad) > device.params.limiter.max_deflection_rad
    assert not program.outcome().success
