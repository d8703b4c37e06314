"""Reproduction of seed 000 (Choi et al., ADAPT, IEEE T-RO 2009) within stated tolerances.

Runs the whole experiment once (task models, rendering at Diff 0.5 / 1 / 2, and the 240-trial
protocol of §IV on the simulated station; about four minutes of CPU) and checks the paper:
* eq. 14 gives the hardest task (jar) the most session-2 trials and the easiest (doorbell) the
  fewest, summing to 90 (§IV: 56 / 25 / 9). The counts come from 10-trial tests, whose binomial
  spread moves them a lot even for a patient calibrated to the paper's failure rates (0.75, 0.5,
  0.3 at Diff 1): simulating those tests 4000 times gives 95 % intervals of 36-75 (jar), 8-44
  (doorknob) and 0-23 (doorbell) trials, and the strict order jar > doorknob > doorbell in 85 %
  of draws. The order and those intervals are checked; the order as far as the tests tell it
  (seed 0's jar and doorknob tie on PE_pre · PE_post, so jar >= doorknob there);
* no tool-change failure and no safety stop in all trials (§IV: 0 failures in 180 trials);
* the rendered trajectory follows the scaled model surface (Fig. 8-9, "closely follows"): RMS
  of τ_hand − (Diff·y + I·acc) over moving samples below 25 % of the RMS hand torque, and the
  encoder within 0.02 rad of the virtual tool (about 1 % of the doorknob's range);
* difficulty scales the task (eq. 6): the same hand turns the doorknob less at higher Diff;
* the local models have the Karnopp friction step (Fig. 6c, 7c) and predict held-out cycles
  within 5 % of each tool's torque range (doorknob ~1.5 N·m, jar ~1.7 N·m): the jar does not
  (xfail), because its data's own floor (the real jar's sliding model on the same samples) is
  above that; both models are within 10 % of that floor (the models are as good as the data);
* the receptive-field counts are within ±30 % of the paper's 15 and 18: not reached (xfail).
  The count follows RFWR's initial distance metric init_D, which the paper does not give: a
  sweep over x0.5-x8 of ours brackets the paper's counts with held-out errors within 10 %.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from devices.adapt_wrist.experiment import run_adapt_experiment
from devices.adapt_wrist.task_models import train_task_models

pytestmark = [pytest.mark.reproduction, pytest.mark.timeout(1800)]

_FIGURES = (
    "doorknob_receptive_fields",
    "jar_receptive_fields",
    "doorknob_velocity_slice",
    "jar_velocity_slice",
    "init_d_sweep",
    "doorknob_rendering",
    "jar_rendering",
    "protocol_schedule",
)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out_dir = tmp_path_factory.mktemp("seed000")
    fractions: list[float] = []
    result = run_adapt_experiment(out_dir, seed=0, progress=lambda _, f: fractions.append(f))
    assert fractions and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert json.loads((out_dir / "report.json").read_text()) == result
    for name in _FIGURES:
        assert (out_dir / f"{name}.png").stat().st_size > 1000
    return result


def _value(report: dict, name: str):
    return report["metrics"][name]["value"]


def test_report_shape(report: dict) -> None:
    assert report["experiment"] == "adapt" and report["seed"] == 0
    assert all(set(e) == {"value", "reason"} for e in report["parameters"].values())
    for entry in report["metrics"].values():
        assert set(entry) == {"value", "paper", "note"}


def test_eq14_gives_the_hardest_task_the_most_trials(report: dict) -> None:
    trials = _value(report, "session2_trials")
    products = _value(report, "test_error_products")
    assert sum(trials.values()) == 90
    # The paper's jar > doorknob > doorbell, as far as the tests can tell it: seed 0's jar and
    # doorknob tie on PE_pre · PE_post (36 each), and a tie is not an ordering, so jar >= doorknob.
    assert products["jar"] >= products["doorknob"] > products["doorbell"]
    assert trials["jar"] >= trials["doorknob"] > trials["doorbell"]
    assert 36 <= trials["jar"] <= 75 and 8 <= trials["doorknob"] <= 44 and trials["doorbell"] <= 23


def test_no_tool_change_failure_and_no_safety_stop(report: dict) -> None:
    assert _value(report, "practice_trials") == 180
    assert _value(report, "tool_change_failures") == 0
    assert _value(report, "safety_aborts") == 0
    assert _value(report, "render_safety_aborts") == 0


@pytest.mark.parametrize("task", ["doorknob", "jar"])
@pytest.mark.parametrize("diff", ["0.5", "1", "2"])
def test_rendering_follows_the_scaled_surface(report: dict, task: str, diff: str) -> None:
    assert _value(report, f"render_{task}_{diff}_surface_relative") < 0.25
    assert _value(report, f"render_{task}_{diff}_tracking_rms_rad") < 0.02


def test_difficulty_scales_the_doorknob(report: dict) -> None:
    rom = _value(report, "render_doorknob_rom_by_diff_rad")
    assert rom[0] > rom[1] > rom[2]


def test_karnopp_shape_and_heldout_error(report: dict) -> None:
    assert _value(report, "doorknob_karnopp_jump_nm") > 0.0
    assert _value(report, "jar_karnopp_jump_nm") > 0.0
    assert _value(report, "doorknob_heldout_rms_nm") < 0.05 * 1.5


@pytest.mark.parametrize("task", ["doorknob", "jar"])
def test_heldout_error_at_the_data_floor(report: dict, task: str) -> None:
    floor = _value(report, f"{task}_heldout_floor_rms_nm")
    assert _value(report, f"{task}_heldout_rms_nm") <= 1.1 * floor


@pytest.mark.xfail(
    strict=True,
    reason="the held-out jar data sit at 0.09 N·m from even the real jar's own sliding model "
    "(breakaway at 1.3x the dynamic friction and stop transients; 21 % of the samples move "
    "under 0.3 rad/s): no Karnopp model of eq. 13 can reach 5 % of the range on them",
)
def test_jar_heldout_error_within_5_percent_of_range(report: dict) -> None:
    assert _value(report, "jar_heldout_rms_nm") < 0.05 * 1.7


@pytest.mark.xfail(
    strict=True,
    reason="D now adapts as in rfwr.m (alpha 250, gamma 1e-7 on angle and torque normalised by "
    "their ranges, transient damping, rate halving): the fields widen by 4-14 % but the same 10 "
    "are created and none is pruned: the count is set by init_d 150 rad^-2, w_gen and the data "
    "range, where the paper has 15 (reached at init_d 424, with the same held-out error: the "
    "sweep test below); we do not tune an unstated parameter to a count",
)
def test_doorknob_receptive_fields_near_paper(report: dict) -> None:
    assert 15 * 0.7 <= _value(report, "doorknob_receptive_fields") <= 15 * 1.3


@pytest.mark.xfail(
    strict=True,
    reason="as for the doorknob (D adapts by -10 % to +41 %, the same 9 fields, none pruned): "
    "9 at init_d 1200 rad^-2 over the jar's 0.67 rad of recorded angle, where the paper has 18 "
    "(16-20 at init_d 4800-6800)",
)
def test_jar_receptive_fields_near_paper(report: dict) -> None:
    assert 18 * 0.7 <= _value(report, "jar_receptive_fields") <= 18 * 1.3


@pytest.mark.parametrize(("task", "paper"), [("doorknob", 15), ("jar", 18)])
def test_field_count_follows_init_d_and_accuracy_does_not(
    report: dict, task: str, paper: int
) -> None:
    # why the two xfails above are a choice of resolution, not of fit: over init_D x0.5-x8 the
    # count at least doubles and brackets the paper's, while the held-out error moves < 10 %
    sweep = _value(report, f"{task}_receptive_fields_vs_init_d")
    fields, errors = sweep["fields"], sweep["heldout_rms_nm"]
    assert fields[-1] >= 2 * fields[0]
    assert min(fields) <= paper <= max(fields)
    assert max(errors) <= 1.1 * min(errors)


def test_task_models_deterministic_for_a_seed() -> None:
    a, b = train_task_models(3), train_task_models(3)
    for task in a:
        np.testing.assert_array_equal(a[task][0].fields.betas, b[task][0].fields.betas)
        assert a[task][2] == b[task][2]
