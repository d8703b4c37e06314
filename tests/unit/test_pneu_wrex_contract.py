"""PneuWrexSim passes the shared device contract."""

from __future__ import annotations

from devices.pneu_wrex.sim import PneuWrexSim
from tests.contract.check_device import check_device


def test_pneu_wrex_sim_passes_the_device_contract():
    check_device(PneuWrexSim())
