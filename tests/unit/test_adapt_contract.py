"""The ADAPT driver honours `devices.base`: the driver's side is checked here, the device's by
the shared `tests/contract/check_device.py`."""

import numpy as np
import pytest

from devices.adapt_wrist.driver import AdaptWristDriver
from devices.base import Device, StationDriver, TrialOutcome
from tests.contract.check_device import check_device


@pytest.fixture(scope="module")
def driver() -> AdaptWristDriver:
    return AdaptWristDriver()


def _run(driver: AdaptWristDriver, seed: int) -> tuple[np.ndarray, TrialOutcome]:
    program = driver.start_trial(
        task="jar",
        mode="test",
        difficulty=1.0,
        duration_s=20.0,
        seed=seed,
        patient={},
        learned_state=None,
    )
    rows = []
    while not program.done:
        row = program.tick()
        assert row.dtype == np.float64 and row.shape == (len(program.telemetry_channels),)
        rows.append(row.copy())
    return np.array(rows), program.outcome()


def test_contract(driver) -> None:
    assert isinstance(driver, StationDriver) and isinstance(driver.device, Device)
    assert driver.device_kind == "adapt_wrist"
    assert {"doorknob", "jar", "doorbell", "faucet"} <= set(driver.tasks())
    for bad in ({"task": "nope"}, {"mode": "nope"}, {"difficulty": -1.0}, {"duration_s": 0.1}):
        kwargs = {"task": "jar", "mode": "test", "difficulty": 1.0, "duration_s": 20.0, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            driver.start_trial(seed=0, patient={}, learned_state=None, **kwargs)
    rows, outcome = _run(driver, 5)
    assert len(rows) * driver.device.control_period_s <= 20.0
    for key in (
        "success",
        "performance",
        "range_of_motion_rad",
        "tool_change_s",
        "tool_change_failed",
    ):
        assert key in outcome.metrics
    driver.device.enter_safe_state()
    driver.device.enter_safe_state()  # idempotent
    assert driver.device.frozen


def test_determinism(driver) -> None:
    driver.device.mounted = "jar"  # same start: the tool is already on the plate
    a, out_a = _run(driver, 7)
    b, out_b = _run(driver, 7)
    np.testing.assert_array_equal(a, b)
    assert out_a.metrics == out_b.metrics


def test_shared_contract(driver) -> None:
    check_device(driver.device)
