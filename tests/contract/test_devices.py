"""Every device passes the shared contract."""

from __future__ import annotations

import numpy as np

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
