"""Every device passes the shared contract."""

from __future__ import annotations

import numpy as np
import pytest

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
