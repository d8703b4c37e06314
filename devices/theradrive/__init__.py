"""Haptic Theradrive (seed 004): MuJoCo model, controllers, simulated patient, station driver."""

from devices.theradrive.driver import TheradriveDriver
from devices.theradrive.sim import TheradriveSim, TheradriveSimParams

__all__ = ["TheradriveDriver", "TheradriveSim", "TheradriveSimParams"]
