"""Which driver serves which device kind, and the station process entry point."""

from __future__ import annotations

import importlib
import logging
import threading

from gym_core.bus import open_session
from gym_core.config import ClinicConfig
from gym_core.processes import stop_on_signals
from gym_core.runtime import StationRuntime

from .base import StationDriver

__all__ = ["DRIVERS", "make_driver", "run_station"]

#: Device kind -> "module:class" of its driver (imported on demand: MuJoCo loads slowly).
DRIVERS = {
    "theradrive": "devices.theradrive.driver:TheradriveDriver",
    "pneu_wrex": "devices.pneu_wrex.station:PneuWrexDriver",
    "adapt_wrist": "devices.adapt_wrist.driver:AdaptWristDriver",
}


def make_driver(device_kind: str) -> StationDriver:
    """A fresh driver for `device_kind`; `ValueError` listing the kinds there are."""
    try:
        module_name, class_name = DRIVERS[device_kind].split(":")
    except KeyError:
        raise ValueError(f"device kind {device_kind!r} unknown; known: {sorted(DRIVERS)}") from None
    return getattr(importlib.import_module(module_name), class_name)()


def run_station(clinic: ClinicConfig, station_id: str) -> None:
    """Be one station until signalled; a running trial is aborted into the safe state."""
    station = clinic.station(station_id)
    driver = make_driver(station.device)
    stop = stop_on_signals()
    with open_session(clinic.bus, wait_s=30.0) as session:
        runtime = StationRuntime(clinic, station, driver, session)
        logging.getLogger(__name__).info("station %s (%s) ready", station.id, station.device)
        threading.Thread(target=lambda: (stop.wait(), runtime.stop()), daemon=True).start()
        runtime.run()
