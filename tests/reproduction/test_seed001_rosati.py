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
    reason="time-based learning has a slowly decaying period-two mode (m_y alternates in sign "
    "between repetitions, ~1 cm after 15) with Lambda = 20 s^-1; a Lambda small enough to damp "
    "it lets the mass fall out of the spatial grid (see the report note)",
)
def test_time_based_controller_learns_gravity(report):
    vertical = report[1]["metrics"]["rosati_max_vertical_error_cm"]["value"]
    assert vertical["time_based"] < _PAPER_VERTICAL_CM
