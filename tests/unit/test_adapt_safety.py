"""Each safety trigger of §II-C of seed 000 freezes the robot with all brakes on."""

import itertools
import math

import numpy as np
import pytest

from devices.adapt_wrist import admittance
from devices.adapt_wrist import program as adapt_program
from devices.adapt_wrist.admittance import AdmittanceParams
from devices.adapt_wrist.driver import AdaptWristDriver, ToolChangeFaults
from devices.adapt_wrist.program import AdaptTrialProgram
from devices.adapt_wrist.safety import SafetyParams, Surveillance
from devices.adapt_wrist.sim import TOOL_IDS, AdaptWristSim
from gym_core.errors import SafetyError
from tests.factories import adapt_trial


@pytest.fixture(scope="module")
def driver() -> AdaptWristDriver:
    return AdaptWristDriver()


def _trial(driver: AdaptWristDriver, task: str = "doorknob"):
    return adapt_trial(driver, task, seed=3)


def _start(driver: AdaptWristDriver, task: str = "doorknob"):
    program = _trial(driver, task)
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


def test_a_nan_from_the_admittance_controller_never_reaches_the_drive(monkeypatch) -> None:
    program = _start(AdaptWristDriver())
    faulty = admittance.admittance_step  # fault injection: the real controller cannot give NaN

    def nan_current(*args, **kwargs):
        _current, state, extra = faulty(*args, **kwargs)
        return math.nan, state, extra

    monkeypatch.setattr(adapt_program, "admittance_step", nan_current)
    _expect(program, "controller_fault")


@pytest.mark.parametrize("which", ["therapist", "patient"])
def test_estops(driver, which) -> None:
    program = _start(driver)
    driver.device.press_estop(which)
    assert driver.device.brakes_engaged == (True,) * 4  # hardwired, before the program looks
    _expect(program, f"{which}_estop")
    driver.device.release_estop(which)


@pytest.mark.parametrize("which", ["therapist", "patient"])
def test_estop_stays_latched_until_released(which) -> None:
    driver = AdaptWristDriver()
    device = driver.device
    device.press_estop(which)
    device.reset(rng=np.random.default_rng(1))  # what start_trial did, clearing the button
    assert device.frozen and device.brakes_engaged == (True,) * 4
    assert device.measure()[13 if which == "therapist" else 14] == 1.0
    with pytest.raises(SafetyError, match="release it") as info:
        _trial(driver)
    assert info.value.reason == f"{which}_estop" and device.frozen
    device.release_estop(which)
    assert device.frozen  # released; the freeze holds until the next reset
    program = _trial(driver)
    assert not device.frozen
    program.tick()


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
    program = _trial(driver)
    program._clock = lambda: next(clock)
    _expect(program, "loop_watchdog")


def test_velocity_cap() -> None:
    # The hand turns the doorknob at up to ~3 rad/s; a 1 rad/s cap on the roll drive stops it.
    driver = AdaptWristDriver(safety=SafetyParams(velocity_cap=(0.5, 6.0, 6.0, 1.0)))
    _expect(_start(driver), "velocity_limit")


class _Overpowering:
    """A hand twisting the doorbell with 10 N·m during "go": more than the roll drive's 8.5 N·m
    at its 5 A cap and its 0.8 N·m of friction hold, less than it needs to spin up to the cap."""

    def wrench(self, phase, angle_rad, velocity_rad_s, period_s, *, rang):
        return (10.0 if phase == "go" else 0.0), 0.0


def test_a_drive_pinned_at_its_current_cap_trips_the_torque_limit() -> None:
    device = AdaptWristSim()
    device.mounted = "doorbell"  # no tool change: the trial starts at "ready"
    device.reset(rng=np.random.default_rng(0))
    params = SafetyParams()
    program = AdaptTrialProgram(
        device,
        task="doorbell",
        difficulty=1.0,
        hand=_Overpowering(),
        task_model=None,
        currents=AdaptWristDriver(device).models.currents,
        change=None,
        admittance=AdmittanceParams(),
        safety=params,
        learned_state={},
        wall_clock=lambda: device.time_s,
    )
    pinned = 0
    with pytest.raises(SafetyError) as info:
        while not program.done:
            row = program.tick()
            pinned = pinned + 1 if abs(row[11]) >= params.current_cap_a[3] else 0
            assert pinned <= params.saturation_periods
    assert info.value.reason == "torque_limit"
    # The check reads the previous period's command: it trips after a full run, no sooner.
    assert pinned == params.saturation_periods
    assert device.frozen and device.brakes_engaged == (True,) * 4


def _reading(rng: np.random.Generator) -> np.ndarray:
    m = np.zeros(16)
    m[4:10] = rng.normal(0.0, 0.01, 6)  # live F/T noise, so the stuck-sensor check stays quiet
    return m


@pytest.mark.parametrize(
    ("where", "reason"),
    [
        ("encoder", "encoder_failure"),
        ("velocity", "velocity_limit"),
        ("current", "torque_limit"),
        ("wall", "loop_watchdog"),
    ],
)
def test_nan_breaches_every_cap(where, reason) -> None:
    rng = np.random.default_rng(0)
    monitor = Surveillance(SafetyParams(), _reading(rng))
    m, velocity, current, wall = _reading(rng), np.zeros(4), np.zeros(4), 0.001
    if where == "encoder":
        m[3] = np.nan
    elif where == "velocity":
        velocity[3] = np.nan
    elif where == "current":
        current[3] = np.nan
    else:
        wall = np.nan
    assert monitor.check(m, velocity, current, wall) == reason


def test_current_beyond_the_cap_trips_at_once() -> None:
    rng = np.random.default_rng(0)
    monitor = Surveillance(SafetyParams(), _reading(rng))
    current = np.array([0.0, 0.0, 0.0, 5.001])
    assert monitor.check(_reading(rng), np.zeros(4), current, 0.001) == "torque_limit"


def test_brief_saturation_is_allowed_a_long_one_is_not() -> None:
    rng = np.random.default_rng(0)
    params = SafetyParams()
    monitor = Surveillance(params, _reading(rng))
    velocity, at_cap, below = np.zeros(4), np.array([0.0, -6.0, 0.0, 0.0]), np.zeros(4)

    def check(current: np.ndarray) -> str:
        return monitor.check(_reading(rng), velocity, current, 0.001)

    for _ in range(3):  # a PID saturating on and off never trips
        assert all(check(at_cap) == "" for _ in range(params.saturation_periods - 1))
        assert check(below) == ""
    assert all(check(at_cap) == "" for _ in range(params.saturation_periods - 1))
    assert check(at_cap) == "torque_limit"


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
        program = adapt_trial(driver, task, seed=seed * 10 + trial)
        try:
            while not program.done:
                program.tick()
                if program._phase in ("ready", "go"):
                    assert driver.device.mounted == task and round(driver.device.measure()[11]) > 0
        except SafetyError as error:
            assert error.reason == "tool_change_failed"  # a failed change aborts the trial
        device, m = driver.device, driver.device.measure()
        failed = program.outcome().metrics["tool_change_failed"]
        assert failed or device.mounted == task
        if failed:
            assert device.frozen and program.outcome().success is False
        if device.mounted is not None:  # a tool on the plate is always locked
            assert m[10] == 1.0 and round(m[11]) == TOOL_IDS[device.mounted]
        assert sorted(t for t in (*device.rack, device.mounted) if t) == sorted(TOOL_IDS)
