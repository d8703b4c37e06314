"""Seed 002 reproduction: slacking without forgetting, assistance-as-needed with it.

Tolerances: seed 002 reports its cohort results as plots and a regression (11 subjects), not as
numbers with error bars, so each check states the paper's claim and the margin we allow for a
5-patient simulated cohort with motor noise; a claim the model cannot meet is an xfail with
the reason, never a wider margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from devices.pneu_wrex.experiments import run_pneu_wrex_experiment

# The module fixture runs the whole experiment (about 6.5 min of CPU, up to twice that of
# wall clock on a loaded 2-core machine); the repository default of 300 s per test is
# for ordinary tests.
pytestmark = [pytest.mark.reproduction, pytest.mark.timeout(1200)]


@pytest.fixture(scope="module")
def metrics(tmp_path_factory):
    return run_pneu_wrex_experiment(tmp_path_factory.mktemp("pneu"))["metrics"]


def test_effective_gains_of_eq_19_with_the_papers_upsilon(metrics):
    # eq. 19 is arithmetic: 1 % covers the paper's rounding to three figures
    gp = metrics["effective_gain_gp_n_per_m"]["value"]["grid_h_eq_sigma"]
    gi = metrics["effective_gain_gi_n_per_m_s"]["value"]["grid_h_eq_sigma_delta_1_6"]
    assert metrics["effective_gain_upsilon_h_eq_sigma"]["value"] == pytest.approx(5.45, rel=0.01)
    assert gp == pytest.approx(109.0, rel=0.01)
    assert gi == pytest.approx(13.4, rel=0.01)
    assert metrics["effective_gain_gd_n_s_per_m"]["value"] == 7.0


@pytest.mark.xfail(
    strict=True,
    reason="the stated grid (10 cm apart, sigma 7.62 cm) gives upsilon = g^T g = 2.51 at a node, "
    "not the printed 5.45, which needs spacing = sigma (see the report note)",
)
def test_the_stated_grid_gives_the_papers_upsilon(metrics):
    assert metrics["effective_gain_upsilon"]["value"] == pytest.approx(5.45, rel=0.01)


def test_without_forgetting_the_robot_carries_the_arm(metrics):
    # paper: "nearly 100 %" whatever the impairment; +-10 % of arm weight covers the motor noise
    # and the averaging window (the last two movements) of a single simulated trial. This run
    # starts from the station's 40 N support model, so it holds from t = 0 with or without
    # slacking; the take-over itself is the next test
    for value in metrics["assist_no_forgetting_pct_arm_weight"]["value"]:
        assert 90.0 <= value <= 110.0


def test_without_forgetting_from_zero_the_robot_takes_over_as_the_patient_slacks(metrics):
    """From zero amplitudes the robot's share rises while the patient's effort decays to ~0.

    Two consecutive trials per cohort patient (FM 10-60), the first handing the weight over in
    20 s (movements 1-4). Tolerances, from the default-seed run (per-movement means):

    * the rise: 5-movement block means of the robot's force never fall by more than 1 % of arm
      weight (measured: at worst -0.2 %, FM 10's plateau; elsewhere they rise 1-45 % a block);
    * the slacking: the patient's force in the last movement is under 10 % of its peak
      (measured 0.1-0.6 N against peaks of 9-26 N, at most 2.2 %);
    * the take-over is a hand-off of one load: from movement 5 (the weight in full) robot plus
      patient stays within 3 % of its mean (measured within 0.6 %) while the patient's part
      falls from over 10 % of it (measured 17-62 %, the weakest least) to under 3 % (measured
      at most 1.5 %);
    * the end: the paper's "nearly 100 %" (Fig. 6 window, last two movements of the last trial)
      as 95-110 %: the robot carries the weight plus the arm's tone (0.7-6 % of the weight, FM
      60 to 10, see the report note), less the patient's residual effort (at most 1.6 %);
      measured 99.1-106.5 %, and 88-106 % after one trial, hence the second.
    """
    runs = metrics["no_forgetting_zero_start_takeover"]["value"]
    finals = metrics["assist_no_forgetting_zero_start_pct_arm_weight"]["value"]
    assert len(runs) == 5
    for name, run in runs.items():
        assert run["safety_stop"] is None, name
        assist = np.array(run["assist_pct_per_movement"])
        patient = np.array(run["patient_vertical_n_per_movement"])
        assert len(assist) == len(patient) == 40, name
        blocks = assist.reshape(-1, 5).mean(axis=1)
        assert np.diff(blocks).min() > -1.0, name
        assert patient[-1] < 0.1 * patient.max(), name
        load = assist[4:] * run["arm_weight_n"] / 100.0 + patient[4:]
        assert np.abs(load / load.mean() - 1.0).max() < 0.03, name
        share = patient[4:] / load
        assert share[0] > 0.1 and share[-1] < 0.03, name
        assert 95.0 <= finals[name] <= 110.0, name


def test_with_forgetting_assistance_falls_linearly_with_ability(metrics):
    assert metrics["assist_forgetting_vs_fm_slope"]["value"] < 0.0
    # the paper's R^2 = 0.6 as the floor: our trend must be at least as linear as theirs
    assert metrics["assist_forgetting_vs_fm_r2"]["value"] >= 0.6


@pytest.mark.xfail(
    strict=True,
    reason="with upsilon = 2.51 (the stated grid) tau g_I is half the paper's, so a severely "
    "impaired arm under forgetting sags about twice as far: above 2 cm at FM 10",
)
def test_tracking_error_with_forgetting_stays_under_2_cm(metrics):
    assert metrics["tracking_error_forgetting_max_cm"]["value"] < 2.0


def test_tracking_error_with_forgetting_under_2_cm_at_the_papers_upsilon(metrics):
    # the same claim on a grid whose upsilon is the printed 5.45 (sigma = spacing = 10 cm):
    # separates eq. 18-19 from the gain the stated grid loses
    assert metrics["tracking_error_forgetting_max_cm_paper_upsilon"]["value"] < 2.0


def test_relaxed_to_active_drop_only_with_forgetting(metrics):
    # Fig. 5: a clear drop with forgetting, none without; 10 % of arm weight (4 N) separates a
    # drop from the noise of the windowed means
    drops = metrics["relaxed_to_active_assist_drop_pct"]["value"]
    for key, drop in drops.items():
        if key.endswith("_aan_forgetting"):
            assert drop > 10.0, key
        else:
            assert abs(drop) < 10.0, key


def test_relaxed_arm_error_is_larger_with_forgetting(metrics):
    errors = metrics["relaxed_phase_vertical_error_cm"]["value"]
    for fm in ("fm_16", "fm_53"):
        assert errors[f"{fm}_aan_no_forgetting"] < errors[f"{fm}_aan_forgetting"], fm


@pytest.mark.xfail(
    strict=True,
    reason="a relaxed 40 N arm under forgetting sags W / (tau g_I) = 3.6 cm with the stated "
    "grid's upsilon = 2.51 (1.7 cm with the paper's 5.45): eq. 18 at rest",
)
def test_relaxed_arm_error_with_forgetting_under_2_cm(metrics):
    errors = metrics["relaxed_phase_vertical_error_cm"]["value"]
    assert max(v for k, v in errors.items() if k.endswith("_aan_forgetting")) < 2.0


def test_from_zero_amplitudes_only_the_papers_upsilon_catches_a_severe_arm(metrics):
    # why first sessions start from a support model (the paper starts from zero): at FM 10
    # the stated grid's slow learning mostly lets the arm reach the workspace floor, while
    # the paper's upsilon holds it within the paper's 2 cm on every seed
    zero = metrics["zero_start_fm10_vertical_error_cm"]["value"]
    stated, paper = zero["stated_grid"], zero["paper_upsilon_grid"]
    assert stated["safety_stops"] > len(stated["final_error_cm_of_the_others"])
    assert stated["stop_reasons"] == ["workspace"]
    assert paper["safety_stops"] == 0 and max(paper["final_error_cm_of_the_others"]) < 2.0
