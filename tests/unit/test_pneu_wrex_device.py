"""PneuWrexSim, the controllers' step, the patient and the driver (closed forms, contract)."""

from __future__ import annotations

import numpy as np
import pytest

from devices.pneu_wrex.control import AdaptiveParams, initial_state, step
from devices.pneu_wrex.patient import PatientParams, initial_patient_state, patient_step
from devices.pneu_wrex.protocols import build_trajectory
from devices.pneu_wrex.sim import PneuWrexSim, PneuWrexSimParams
from devices.pneu_wrex.station import MODES, PneuWrexDriver
from scheduler.task_bank import tasks_named


def test_rate_ratio_must_be_whole():
    with pytest.raises(ValueError, match="whole number"):
        PneuWrexSim(PneuWrexSimParams(physics_timestep_s=0.0003))


def test_actuator_is_a_6_hz_first_order_lag_with_saturation():
    sim = PneuWrexSim()
    sim.set_human_force(np.array([0.0, 0.0, 40.0]))  # hold the arm's weight
    sim.apply(np.array([10.0, 0.0, 100.0]))
    lag_s = 1 / (2 * np.pi * 6.0)
    n = round(lag_s / sim.control_period_s)
    for _ in range(n):
        sim.advance()
    # after one time constant the force is 1 - 1/e of the step (±3 %: 1 ms hold of the arm force)
    assert sim.measure()[6] == pytest.approx(10.0 * (1 - np.exp(-1)), rel=0.03)
    for _ in range(300):
        sim.advance()
    assert sim.measure()[8] == pytest.approx(60.0, abs=0.01)  # saturation (e^-11 left)


def test_safe_state_zeroes_assistance():
    sim = PneuWrexSim()
    sim.apply(np.array([20.0, 0.0, 0.0]))
    sim.advance()
    sim.enter_safe_state()
    sim.apply(np.array([20.0, 0.0, 0.0]))
    sim.advance()
    assert np.all(sim.measure()[6:9] == 0.0)


def test_aan_step_gives_pd_force_with_zero_amplitudes():
    params = AdaptiveParams()
    state = initial_state(params)
    m = np.zeros(14)
    m[:3] = (-0.1, 0.3, -0.2)
    m[3:6] = (0.0, 0.0, -0.1)
    m[6:9] = (-0.1, 0.3, -0.19)
    force, state = step(state, m, params)
    np.testing.assert_allclose(force, [0.0, 0.0, 70 * 0.01 + 7 * 0.1])
    assert state.amplitudes[0, 2].max() > 0.0  # learns upward support


def test_patient_without_error_slacks_with_its_own_forgetting():
    params = PatientParams(fugl_meyer=66, noise_n=0.0)
    state = initial_patient_state(0)
    state.effort_n[2] = 20.0
    m = np.zeros(12)
    for _ in range(5000):
        _, state = patient_step(state, m, params, active=True)
    assert state.effort_n[2] == pytest.approx(20.0 * np.exp(-5.0 / 5.0), rel=1e-6)


def test_patient_force_is_capped_by_ability():
    params = PatientParams(fugl_meyer=33, noise_n=0.0)
    m = np.zeros(12)
    m[2] = -1.0  # a metre below the target
    force, _ = patient_step(initial_patient_state(0), m, params, active=True)
    assert np.linalg.norm(force) == pytest.approx(1.5 * 40.0 * 0.5)


def test_trajectory_peak_speed_and_targets():
    traj = build_trajectory("side_to_side")
    speed = np.linalg.norm(traj.vel_m_s, axis=1)
    assert speed.max() == pytest.approx(0.12, rel=1e-3)
    assert np.ptp(traj.pos_m[:, 0]) == pytest.approx(0.30)
    spatial = build_trajectory("spatial_tracking")
    assert np.ptp(spatial.targets_m[:, 0]) == pytest.approx(0.55)
    assert np.ptp(spatial.targets_m[:, 2]) == pytest.approx(0.13)


def _run(driver, *, mode="aan_forgetting", seconds=3.0, learned=None, seed=3, fm=30.0, d=1.0):
    program = driver.start_trial(
        task="side_to_side", mode=mode, difficulty=d, duration_s=seconds, seed=seed,
        patient={"fugl_meyer": fm}, learned_state=learned,
    )  # fmt: skip
    rows = [program.tick().copy() for _ in range(round(seconds * 1000))]
    assert program.done
    return program.outcome(), np.array(rows)


def test_same_seed_same_trajectory_and_learned_state_round_trips():
    driver = PneuWrexDriver()
    out1, rows1 = _run(driver)
    _out2, rows2 = _run(driver)
    np.testing.assert_array_equal(rows1, rows2)
    assert {"rms_error_m", "max_error_m", "mean_assist_pct_arm_weight"} <= set(out1.metrics)
    restored, _ = _run(driver, seconds=0.001, learned=out1.learned_state)
    before = np.array(out1.learned_state["spatial_single"])
    after = np.array(restored.learned_state["spatial_single"])
    fresh, _ = _run(driver, seconds=0.001)
    prior = np.array(fresh.learned_state["spatial_single"])
    assert np.abs(before - prior).max() > 0.05  # 3 s of learning moved the model
    assert np.abs(after - before).max() < 5e-3  # restored: one more tick, not a reset


def test_a_trial_cut_short_averages_its_last_two_finished_movements():
    # Side to side at 0.12 m/s: movements end at 7.19 s, 12.38 s, ..., so 13 s finish two of 20.
    outcome, rows = _run(PneuWrexDriver(), seconds=13.0)
    trajectory = build_trajectory("side_to_side", peak_speed_m_s=0.12, period_s=0.001)
    ends, lead_in_s = trajectory.movement_end_s, trajectory.lead_in_s
    window = (rows[:, 0] >= lead_in_s - 1e-9) & (rows[:, 0] < ends[1] - 1e-9)  # not the lead-in
    assert outcome.metrics["final_assist_pct_arm_weight"] == pytest.approx(
        100.0 * rows[window, 12].mean() / 40.0, rel=1e-6
    )
    assert outcome.metrics["completed_fraction"] == pytest.approx(13.0 / 105.76, rel=1e-3)
    short, _ = _run(PneuWrexDriver(), seconds=10.0)  # one movement: no "last two" to report
    assert "final_assist_pct_arm_weight" not in short.metrics
    assert "final_vertical_error_m" not in short.metrics


def test_every_mode_runs_and_bad_arguments_are_value_errors():
    driver = PneuWrexDriver()
    for mode in MODES:
        # FM 66: in backdrive a weaker patient cannot hold the 40 N arm and it falls to the stop
        _outcome, rows = _run(driver, mode=mode, seconds=0.2, fm=66.0)
        assert np.isfinite(rows).all(), mode
    with pytest.raises(ValueError, match="mode"):
        _run(driver, mode="nope")
    with pytest.raises(ValueError, match="fugl_meyer"):
        driver.start_trial(task="side_to_side", mode="backdrive", difficulty=1.0, duration_s=1,
                           seed=0, patient={"fugl_meyer": 99}, learned_state=None)  # fmt: skip


def test_difficulty_is_the_forgetting_rate_less_help_more_error():
    # tau = 10 s / D: over 30 s of side-to-side an FM 25 patient gets less assistance and
    # tracks worse as D rises (measured 86 / 74 / 59 % and 1.2 / 1.8 / 2.8 cm at D = 0.5, 1, 2)
    runs = [_run(PneuWrexDriver(), seconds=30.0, fm=25.0, d=d)[0].metrics for d in (0.5, 1.0, 2.0)]
    assist = [m["mean_assist_pct_arm_weight"] for m in runs]
    error = [m["rms_error_m"] for m in runs]
    assert assist[0] > assist[1] + 5.0 > assist[2] + 10.0, assist
    assert error[0] < error[1] < error[2], error
    with pytest.raises(ValueError, match="difficulty"):
        _run(PneuWrexDriver(), d=0.0)


def test_corrupt_learned_amplitudes_are_refused_before_the_trial_starts():
    kw = dict(task="side_to_side", mode="aan_forgetting", difficulty=1.0, duration_s=0.01,
              seed=0, patient={})  # fmt: skip
    program = PneuWrexDriver().start_trial(learned_state=None, **kw)
    program.tick()
    stored = program.outcome().learned_state
    nan = np.full_like(np.array(stored["spatial_single"]), np.nan).tolist()
    for bad, match in ((nan, "finite"), ("junk", "numbers"), ([[1.0, 2.0]], "shape")):
        with pytest.raises(ValueError, match=match):
            PneuWrexDriver().start_trial(learned_state={**stored, "spatial_single": bad}, **kw)


def _telemetry(seed: int, ticks: int = 1500) -> np.ndarray:
    driver = PneuWrexDriver()
    program = driver.start_trial(
        task="side_to_side", mode="aan_forgetting", difficulty=1.0, duration_s=ticks / 1000,
        seed=seed, patient={"fugl_meyer": 30}, learned_state=None,
    )  # fmt: skip
    return np.array([program.tick().copy() for _ in range(ticks)])


def test_fresh_drivers_reproduce_a_seed_and_other_seeds_differ():
    first, again, other = _telemetry(5), _telemetry(5), _telemetry(6)
    np.testing.assert_array_equal(first, again)  # no state leaks between driver instances
    assert not np.array_equal(first, other)  # the patient's motor noise follows the seed


def test_the_schedulers_trial_is_one_whole_protocol():
    for task in ("spatial_tracking", "side_to_side"):  # "relaxed to active" is an experiment
        protocol_s = build_trajectory(task, peak_speed_m_s=0.12, period_s=0.001).ticks / 1000
        (spec,) = tasks_named((f"pneu_wrex/{task}",))
        assert protocol_s <= spec.trial_duration_s < protocol_s + 0.5, task
