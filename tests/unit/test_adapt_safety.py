"""Each safety trigger of §II-C of seed 000 freezes the robot with all brakes on."""

import itertools

import numpy as np
import pytest

from devices.adapt_wrist.driver import AdaptWristDriver, ToolChangeFaults
from devices.adapt_wrist.sim import AdaptWristSim
from gym_core.errors import SafetyError


@pytest.fixture(scope="module")
def driver() -> AdaptWristDriver:
    return AdaptWristDriver()


def _start(driver: AdaptWristDriver, task: str = "doorknob", **kw):
    program = driver.start_trial(
        task=task,
        mode="practice",
        difficulty=1.0,
        duration_s=30.0,
        seed=3,
        patient={},
        learned_state=None,
        **kw,
    )
    while program._phase != "go":
        program.tick()
    return program


def _expect(program, reason: str) -> None:
    with pytest.raises(SafetyError) as info:
        for _ in range(500):
            program.tick()
    assert info.value.reason == reason
    device = program._device
    assert device.frozen and device.brakes_engaged == (True,) * 4
    assert np.all(device._data.ctrl == 0.0)


@pytest.mark.parametrize("which", ["therapist", "patient"])
def test_estops(driver, which) -> None:
    program = _start(driver)
    driver.device.press_estop(which)
    assert driver.device.brakes_engaged == (True,) * 4  # hardwired, before the program looks
    _expect(program, f"{which}_estop")


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        ("ft_nan", "ft_sensor_failure"),
        ("ft_frozen", "ft_sensor_failure"),
        ("encoder_jump", "encoder_failure"),
    ],
)
def test_sensor_failures(driver, fault, reason) -> None:
    program = _start(driver)
    driver.device.inject_sensor_fault(fault)
    _expect(program, reason)


def test_loop_watchdog(driver) -> None:
    clock = itertools.count(0.0, 2.0)  # every period takes two wall-clock seconds
    program = driver.start_trial(
        task="doorknob",
        mode="practice",
        difficulty=1.0,
        duration_s=30.0,
        seed=3,
        patient={},
        learned_state=None,
    )
    program._clock = lambda: next(clock)
    _expect(program, "loop_watchdog")


def test_velocity_and_torque_caps(driver) -> None:
    program = _start(driver)
    program._safety._caps_v = (0.5, 6.0, 6.0, 1e-6)
    _expect(program, "velocity_limit")
    program = _start(driver)
    program._safety._caps_i = (6.0, 6.0, 6.0, 1e-6)
    _expect(program, "torque_limit")


def test_hardware_watchdog_freezes_without_commands() -> None:
    sim = AdaptWristSim()
    for _ in range(sim.params.watchdog_periods + 2):
        sim.advance()
    assert sim.frozen and sim.brakes_engaged == (True,) * 4


@pytest.mark.parametrize("seed", range(6))
def test_tool_change_never_presents_wrong_tool(seed) -> None:
    faults = ToolChangeFaults(lock_failure=0.3, displaced_slot=0.3, misracked_tool=0.3)
    driver = AdaptWristDriver(faults=faults)
    rng = np.random.default_rng(seed)
    for trial in range(4):
        task = ["doorknob", "jar", "doorbell", "faucet"][int(rng.integers(4))]
        program = driver.start_trial(
            task=task,
            mode="practice",
            difficulty=1.0,
            duration_s=30.0,
            seed=seed * 10 + trial,
            patient={},
            learned_state=None,
        )
        while not program.done:
            program.tick()
            if program._phase in ("ready", "go"):
                assert driver.device.mounted == task and round(driver.device.measure()[11]) > 0
        failed = program.outcome().metrics["tool_change_failed"]
        assert failed or driver.device.mounted == task
        if failed:
            assert driver.device.frozen and program.outcome().success is False
