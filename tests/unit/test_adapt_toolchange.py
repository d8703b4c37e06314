"""Tool changes of seed 000 §II-B that fail: the trial aborts, no tool is dropped or shown."""

import numpy as np
import pytest

from devices.adapt_wrist.driver import AdaptWristDriver, ToolChangeFaults
from devices.adapt_wrist.sim import RACK, TOOL_IDS, AdaptWristSim, AdaptWristSimParams
from gym_core.errors import SafetyError
from tests.factories import adapt_trial


def _trial(driver: AdaptWristDriver, task: str):
    return adapt_trial(driver, task, seed=4)


def _run_failing_change(program) -> SafetyError:
    """Tick until the change fails; the robot never gets to present a tool."""
    with pytest.raises(SafetyError) as info:
        while not program.done:
            program.tick()
            assert program._phase == "tool_change"
    assert info.value.reason == "tool_change_failed"
    outcome = program.outcome()
    assert outcome.success is False and outcome.metrics["tool_change_failed"] == 1.0
    return info.value


def test_unlocking_away_from_the_rack_drops_the_tool() -> None:
    sim = AdaptWristSim()
    sim.mounted, sim.rack[RACK.index("jar")] = "jar", None
    sim.reset(rng=np.random.default_rng(0))
    command = np.zeros(9)
    command[4:8] = 1.0  # brakes on, valve commanded open, at the presentation pose
    for _ in range(round(2 * sim.params.valve_time_s / sim.control_period_s)):
        sim.apply(command)
        sim.advance()
    m = sim.measure()
    assert sim.mounted is None and m[10] == 0.0 and m[11] == 0.0
    assert "jar" not in sim.rack


def _change_to(driver: AdaptWristDriver, task: str) -> None:
    program = _trial(driver, task)
    while program._phase == "tool_change":
        program.tick()
    assert driver.device.mounted == task


def test_a_displaced_home_slot_keeps_the_mounted_tool_locked() -> None:
    driver = AdaptWristDriver()
    device = driver.device
    _change_to(driver, "jar")
    program = _trial(driver, "doorknob")
    home = RACK.index("jar")
    device.displace_slot(home, np.array([0.006, 0.0, 0.0]))  # the return leg cannot dock
    error = _run_failing_change(program)
    assert f"not docked at slot {home}" in str(error)
    m = device.measure()
    assert device.mounted == "jar" and m[10] == 1.0 and round(m[11]) == TOOL_IDS["jar"]
    assert device.rack[home] is None and device.frozen
    lift_above_dock = device.joint_positions[0] - device.slot_pose(home)[0]
    assert lift_above_dock > 0.05  # risen clear of the rack
    # The next trial (rack restored) puts the jar back and fetches the doorknob.
    _change_to(driver, "doorknob")
    assert device.rack[home] == "jar"


def test_a_failed_lock_leaves_the_valve_open() -> None:
    driver = AdaptWristDriver(faults=ToolChangeFaults(lock_failure=1.0))
    device = driver.device
    error = _run_failing_change(_trial(driver, "jar"))
    assert "lock sensor still open" in str(error)
    for _ in range(1000):  # a second later the valve has not latched on its own
        device.advance()
    assert device.measure()[10] == 0.0 and device.mounted is None
    assert device.rack[RACK.index("jar")] == "jar"


def test_a_wrongly_racked_tool_goes_back_into_its_slot() -> None:
    driver = AdaptWristDriver(faults=ToolChangeFaults(misracked_tool=1.0))
    device = driver.device
    error = _run_failing_change(_trial(driver, "jar"))
    assert f"reads id {TOOL_IDS['doorknob']}" in str(error)
    assert device.mounted is None and device.measure()[10] == 0.0
    assert device.rack[RACK.index("jar")] == "doorknob"


def test_the_change_waits_for_the_lock_sensor() -> None:
    # A valve slower than the nominal 0.25 s: the change follows its sensor, not a fixed wait.
    slow = AdaptWristSim(AdaptWristSimParams(valve_time_s=0.4))
    driver = AdaptWristDriver(slow)
    assert driver.min_duration_s("jar") > AdaptWristDriver().min_duration_s("jar")
    _change_to(driver, "jar")
    assert round(slow.measure()[11]) == TOOL_IDS["jar"]
