"""Whole ADAPT trials on the simulated station: the success rules and performance measures of
§IV of seed 000, the brakes on the three unused DOFs (§II), and the hardware watchdog (§II-C).

Each trial runs with the tool already mounted (no tool change) and a hand whose effort is its
capacity (no effort noise, full skill), so that weak and strong hands sit clearly either side
of each rule.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest

from devices.adapt_wrist.admittance import AdmittanceParams
from devices.adapt_wrist.driver import TOOL_RANGES_RAD, AdaptWristDriver
from devices.adapt_wrist.patient import Hand, PatientParams
from devices.adapt_wrist.program import (
    BELL_N,
    JAR_CLOSED_RAD,
    JAR_OPEN_RAD,
    PHASES,
    SUCCESS_ANGLE_RAD,
    TELEMETRY_CHANNELS,
    AdaptTrialProgram,
)
from devices.adapt_wrist.safety import SafetyParams
from devices.adapt_wrist.sim import AdaptWristSim, AdaptWristSimParams
from devices.base import TrialOutcome, TrialProgram
from gym_core.errors import SafetyError
from tests.factories import adapt_trial

_LIFT, _YAW, _PITCH, _ROLL, _PUSH = (
    TELEMETRY_CHANNELS.index(name)
    for name in ("lift_m", "yaw_rad", "pitch_rad", "roll_rad", "push_force_n")
)
_PHASE = TELEMETRY_CHANNELS.index("phase")
_STEADY_HAND = {"effort_noise": 0.0, "initial_deficit": 0.0}
#: Brakes on lift, yaw and pitch, the roll drive (the task DOF) free.
_ROLL_FREE = (True, True, True, False)
#: Less than any joint moves under a hand, more than a braked joint creeps in a trial.
_STILL = 1e-4


class _Trial(NamedTuple):
    outcome: TrialOutcome
    rows: np.ndarray  # telemetry rows of the "go" and "back" phases
    brakes: frozenset[tuple[bool, ...]]  # every brake state seen during "go" and "back"


def _driver(**sim_params) -> AdaptWristDriver:
    device = AdaptWristSim(AdaptWristSimParams(**sim_params))
    # The simulated clock: a loaded machine must not trip the loop watchdog (driver docstring).
    return AdaptWristDriver(device, wall_clock=lambda: device.time_s)


def _finish(program: TrialProgram, device: AdaptWristSim) -> _Trial:
    rows, brakes = [], set()
    while not program.done:
        row = program.tick()
        if PHASES[int(row[_PHASE])] in ("go", "back"):
            rows.append(row.copy())
            brakes.add(device.brakes_engaged)
    return _Trial(program.outcome(), np.array(rows), frozenset(brakes))


def _runner(driver: AdaptWristDriver) -> Callable[..., _Trial]:
    @functools.cache
    def run(task: str, capacity: float, difficulty: float = 1.0, seed: int = 0) -> _Trial:
        unit = "n" if task == "doorbell" else "nm"
        driver.device.mounted = task  # no tool change: a shorter trial
        program = driver.start_trial(
            task=task,
            mode="practice",
            difficulty=difficulty,
            duration_s=30.0,
            seed=seed,
            patient={f"{task}_capacity_{unit}": capacity, **_STEADY_HAND},
            learned_state=None,
        )
        return _finish(program, driver.device)

    return run


@pytest.fixture(scope="module")
def trial() -> Callable[..., _Trial]:
    """Runs (and caches) one trial on the default station."""
    return _runner(_driver())


@pytest.fixture(scope="module")
def quiet_trial() -> Callable[..., _Trial]:
    """Runs (and caches) one trial on a station whose F/T sensor has no noise."""
    return _runner(_driver(force_noise_n=0.0))


def _range_of_motion_rad(rows: np.ndarray) -> float:
    return float(np.ptp(rows[:, _ROLL]))


@pytest.mark.parametrize(("capacity_nm", "succeeds"), [(0.3, False), (1.0, True)])
def test_doorknob_succeeds_iff_turned_past_its_target(trial, capacity_nm, succeeds) -> None:
    done = trial("doorknob", capacity_nm)
    metrics, rom = done.outcome.metrics, _range_of_motion_rad(done.rows)
    assert metrics["range_of_motion_rad"] == pytest.approx(rom, abs=1e-12)
    assert metrics["performance"] == metrics["range_of_motion_rad"]  # §IV: performance is ROM
    assert (rom >= SUCCESS_ANGLE_RAD["doorknob"]) is succeeds
    assert done.outcome.success is succeeds and metrics["success"] == float(succeeds)


@pytest.mark.parametrize(("capacity_nm", "succeeds"), [(0.7, False), (1.5, True)])
def test_jar_succeeds_iff_closed_past_its_target_and_opened_again(
    trial, capacity_nm, succeeds
) -> None:
    done = trial("jar", capacity_nm)
    angle_rad, metrics = done.rows[:, _ROLL], done.outcome.metrics
    closing = np.flatnonzero(angle_rad >= JAR_CLOSED_RAD)
    closed = closing.size > 0
    opened = closed and bool(np.any(angle_rad[closing[0] :] <= JAR_OPEN_RAD))
    assert (closed and opened) is succeeds
    assert done.outcome.success is succeeds
    assert metrics["performance"] == pytest.approx(_range_of_motion_rad(done.rows), abs=1e-12)
    # The weak hand turns the lid through more than the closing target (it closes a little,
    # then opens it wide) and still fails: the rule is not the range of motion.
    assert metrics["range_of_motion_rad"] > JAR_CLOSED_RAD


class _LetsGoOnBack:
    """A real hand that closes the jar during "go", then lets go of it during "back"."""

    def __init__(self, hand: Hand) -> None:
        self._hand = hand

    def wrench(self, phase, angle_rad, velocity_rad_s, period_s, *, rang):
        torque_push = self._hand.wrench(phase, angle_rad, velocity_rad_s, period_s, rang=rang)
        return (0.0, 0.0) if phase == "back" else torque_push


def test_a_jar_closed_but_not_opened_again_fails() -> None:
    device = AdaptWristSim()
    device.mounted = "jar"
    device.reset(rng=np.random.default_rng(0))
    driver = AdaptWristDriver(device)
    params = PatientParams(jar_capacity_nm=1.5, **_STEADY_HAND)
    program = AdaptTrialProgram(  # wired as `AdaptWristDriver.start_trial` wires a jar trial
        device,
        task="jar",
        difficulty=1.0,
        hand=_LetsGoOnBack(Hand(params, "jar", 0, rng=np.random.default_rng(0))),
        task_model=driver.display_model("jar"),
        currents=driver.models.currents,
        change=None,
        admittance=AdmittanceParams(
            period_s=device.control_period_s, angle_range_rad=TOOL_RANGES_RAD["jar"]
        ),
        safety=SafetyParams(),
        learned_state={},
        wall_clock=lambda: device.time_s,
    )
    done = _finish(program, device)
    angle_rad = done.rows[:, _ROLL]
    closed_at = int(np.argmax(angle_rad >= JAR_CLOSED_RAD))
    assert angle_rad[closed_at] >= JAR_CLOSED_RAD  # the lid was closed past the target
    assert np.all(angle_rad[closed_at:] > JAR_OPEN_RAD)  # and never opened again
    assert done.outcome.metrics["range_of_motion_rad"] >= JAR_CLOSED_RAD
    assert done.outcome.success is False


@pytest.mark.parametrize(("difficulty", "succeeds"), [(0.5, True), (1.5, False)])
def test_doorbell_succeeds_iff_the_push_reaches_15_n_times_diff(
    quiet_trial, difficulty, succeeds
) -> None:
    # One hand (17.5 N at most) against a bell at 7.5 N and at 22.5 N. The F/T noise is off, so
    # the peak the rule reads is the hand's own push.
    done = quiet_trial("doorbell", 17.5, difficulty)
    metrics, peak_n = done.outcome.metrics, float(done.rows[:, _PUSH].max())
    assert metrics["peak_force_n"] == pytest.approx(peak_n, abs=1e-12)
    assert metrics["performance"] == metrics["peak_force_n"]  # §IV: performance is the force
    assert (peak_n >= BELL_N * difficulty) is succeeds
    assert done.outcome.success is succeeds and metrics["difficulty"] == difficulty


def test_a_hand_that_can_push_past_the_bell_always_succeeds(trial) -> None:
    # A hand able to push four times the 7.5 N threshold, on four seeds. The subject stops on
    # hearing the bell, which rings on the measured force: when the hand judged the threshold
    # by its own push, the noisy F/T peak fell just short in about 1 trial in 6 (seeds 1, 3).
    outcomes = [trial("doorbell", 30.0, 0.5, seed).outcome for seed in range(4)]
    assert [o.metrics["peak_force_n"] >= BELL_N * 0.5 for o in outcomes] == [True] * 4
    assert [o.success for o in outcomes] == [True] * 4


@pytest.mark.parametrize(("task", "capacity_nm"), [("doorknob", 1.0), ("jar", 1.5)])
def test_a_rotary_task_turns_the_roll_drive_against_three_brakes(trial, task, capacity_nm) -> None:
    done = trial(task, capacity_nm)
    assert done.brakes == {_ROLL_FREE}
    for joint in (_LIFT, _YAW, _PITCH):  # the braked DOFs hold under the hand's torque
        assert np.ptp(done.rows[:, joint]) < _STILL
    assert _range_of_motion_rad(done.rows) > 0.5  # while the free roll drive turns


def test_the_doorbell_is_pushed_against_three_brakes_with_the_roll_drive_held(
    quiet_trial,
) -> None:
    # The push is along the tool (roll) axis: the roll drive, unbraked, holds the bell still by
    # position control (the force model's infinite stiffness), the other three DOFs are braked.
    done = quiet_trial("doorbell", 17.5, 0.5)
    assert done.brakes == {_ROLL_FREE}
    assert done.rows[:, _PUSH].max() >= BELL_N * 0.5
    for joint in (_LIFT, _YAW, _PITCH):
        assert np.ptp(done.rows[:, joint]) < _STILL
    assert _range_of_motion_rad(done.rows) < 0.01


def test_a_hardware_watchdog_freeze_aborts_the_trial() -> None:
    driver = _driver()
    device, periods = driver.device, driver.device.params.watchdog_periods
    device.mounted = "doorknob"
    program = adapt_trial(driver, "doorknob")
    while PHASES[int(program.tick()[_PHASE])] != "go":
        pass
    for _ in range(periods - 1):  # the computer misses commands, but not for long enough
        device.advance()
    assert not device.frozen
    program.tick()  # a short stall does not abort the trial
    for _ in range(periods + 1):  # the computer stops commanding: the hardware freezes
        device.advance()
    assert device.frozen
    with pytest.raises(SafetyError) as info:
        program.tick()
    assert info.value.reason == "hardware_watchdog"
    assert program.done and program.outcome().success is False
    assert device.brakes_engaged == (True,) * 4
