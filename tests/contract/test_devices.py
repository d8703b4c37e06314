"""Every device passes the shared contract."""

from __future__ import annotations

import numpy as np
import pytest

from devices.registry import DRIVERS, make_driver
from devices.theradrive.sim import TheradriveSim
from tests.contract.check_device import check_device


def test_theradrive_sim_passes_the_device_contract() -> None:
    check_device(TheradriveSim())


def test_theradrive_safe_state_zeroes_the_current() -> None:
    device = TheradriveSim()
    device.apply(np.array([3.0]))
    device.advance()
    assert device.measure()[3] == 3.0
    device.enter_safe_state()
    device.apply(np.array([3.0]))
    device.advance()
    assert device.measure()[3] == 0.0


def test_rates_are_checked_at_construction():
    from devices.base import whole_substeps

    assert whole_substeps(0.001, 0.0005) == 2
    assert whole_substeps(0.001, 0.001) == 1
    for period, step in ((0.001, 0.0003), (0.0005, 0.001)):
        with pytest.raises(ValueError, match="whole number"):
            whole_substeps(period, step)


@pytest.mark.parametrize("kind", sorted(DRIVERS))
def test_a_driver_runs_exactly_the_modes_it_names(kind) -> None:
    # The runtime refuses a command whose task or mode the driver does not name, so what a
    # driver names and what its start_trial accepts must be the same set.
    driver = make_driver(kind)
    assert driver.tasks() and driver.modes()
    task = driver.tasks()[0]
    trial = {"task": task, "difficulty": 1.0, "duration_s": 30.0, "seed": 0, "patient": {}}
    for mode in driver.modes():
        driver.start_trial(mode=mode, learned_state=None, **trial)
    with pytest.raises(ValueError, match="mode"):
        driver.start_trial(mode="warp", learned_state=None, **trial)
