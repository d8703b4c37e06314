"""Seed 001 reproduction: the movement-specific controllers at equal effective stiffness."""

from __future__ import annotations

import pytest

from devices.pneu_wrex.rosati import run_rosati_experiment

# The module fixture runs the whole experiment (about 1.5 min of CPU, several minutes of
# wall clock on a loaded 2-core machine); the repository default of 300 s per test is
# for ordinary tests.
pytestmark = [pytest.mark.reproduction, pytest.mark.timeout(600)]

#: Fig. 5 of seed 001: |m_y| < 0.02 cm for every simulation with tau = infinity.
_PAPER_VERTICAL_CM = 0.02


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rosati")
    return out, run_rosati_experiment(out)


def test_time_based_beats_multiple_a_beats_single_a(report):
    out, result = report
    metrics = result["metrics"]
    for key in ("rosati_sx_at_matched_gp", "rosati_sx_at_matched_gp_tau_2s"):
        sx = metrics[key]["value"]
        # strict ordering of Fig. 6-7 at G_P = 150 N/m; no tolerance: the paper claims an ordering
        assert sx["time_based"] < sx["multiple_a"] < sx["single_a"], key
    assert (out / "fig6_sx_tau_inf.png").exists()


@pytest.mark.parametrize("controller", ["single_a", "multiple_a"])
def test_spatial_controllers_learn_gravity(report, controller):
    # the paper's own bound, no tolerance added: a constant load learned over 15 repetitions
    vertical = report[1]["metrics"]["rosati_max_vertical_error_cm"]["value"]
    assert vertical[controller] < _PAPER_VERTICAL_CM


@pytest.mark.xfail(
    strict=True,
    reason="with Lambda = 20 s^-1 time-based learning over-corrects a constant load every "
    "cycle (m_y alternates in sign between repetitions, ~1 cm after 15); a Lambda small enough "
    "to damp it lets the mass fall out of the spatial grid (the two tests below)",
)
def test_time_based_controller_learns_gravity(report):
    vertical = report[1]["metrics"]["rosati_max_vertical_error_cm"]["value"]
    assert vertical["time_based"] < _PAPER_VERTICAL_CM


def test_time_based_vertical_error_alternates_at_the_predicted_ratio(report):
    # the analysis behind the xfail above: (1 - q) / (1 + q) of `period_two_ratio`; 3 % covers
    # the quasi-static approximation (the mass's own 3.5 s vertical mode is ignored)
    ratio = report[1]["metrics"]["rosati_time_based_period_two_ratio"]["value"]
    assert ratio["measured"] < -0.9
    assert ratio["measured"] == pytest.approx(ratio["predicted"], rel=0.03)
    # a first-order model: most of the sweep's alternating settings follow it within 10 %
    assert ratio["alternating_settings"] >= 20
    assert ratio["within_10_pct"] >= 0.75 * ratio["alternating_settings"]


def test_a_small_lambda_damps_the_time_based_mode_but_loses_the_spatial_grid(report):
    low = report[1]["metrics"]["rosati_low_lambda_max_vertical_error_cm"]
    assert low["value"]["time_based"] < _PAPER_VERTICAL_CM
    assert low["settings_under_paper_bound"]["time_based"] == low["settings"]
    for controller in ("single_a", "multiple_a"):
        assert low["settings_that_left_the_grid"][controller] > 0
