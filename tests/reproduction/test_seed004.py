"""Reproduction of §4.1 of seed 004 (Haptic Theradrive) within stated tolerances.

Runs the whole experiment once (about two minutes of CPU) and checks it against the paper:
* healthy zero-impedance RMS within ±0.02 rad of 0.058: the arm model and gains are the paper's,
  so only the robot's residual impedance (our drivetrain choices) separates us from it;
* healthy adapted RMS within ±0.03 rad of the 0.25 rad target: the adaptive loop's purpose (the
  paper got 0.230, which is within it as well);
* the healthy stiffness settles resistive (> 0) and the stroke stiffness assistive (< 0), the
  paper's §3.2 hypotheses;
* time constants within a factor of 2 of 90 s: γ was chosen for the healthy case, so this checks
  that the response is first order at all; for the stroke case it does not transfer (xfail);
* stroke final RMS below stroke initial RMS (paper 0.307 → 0.265);
* assistive peaks within ±0.4 rad of the paper's +1 and −1.3 rad (one node spacing is 0.39 rad);
* the limiter's derived limits are the virtual-work values 12.1 / 48.2 N·m (not the paper's
  9 / 45, a documented discrepancy).
"""

from __future__ import annotations

import json

import pytest

from devices.theradrive.experiment import run_theradrive_experiment

pytestmark = [pytest.mark.reproduction, pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out_dir = tmp_path_factory.mktemp("seed004")
    fractions: list[float] = []
    result = run_theradrive_experiment(out_dir, seed=0, progress=lambda _, f: fractions.append(f))
    assert fractions and fractions[-1] == 1.0
    assert fractions == sorted(fractions)
    on_disk = json.loads((out_dir / "report.json").read_text())
    assert on_disk == json.loads(json.dumps(result))
    for name in (
        "fig8a_tracking",
        "fig8b_healthy_stiffness",
        "fig8d_stroke_stiffness",
        "fig9_gain_vs_position",
    ):
        assert (out_dir / f"{name}.png").stat().st_size > 1000
    return result


def _value(report: dict, name: str):
    return report["metrics"][name]["value"]


def test_report_shape(report: dict) -> None:
    assert report["experiment"] == "theradrive" and report["seed"] == 0
    for entry in report["metrics"].values():
        assert set(entry) == {"value", "paper", "note"}


def test_healthy_baseline(report: dict) -> None:
    assert _value(report, "healthy_baseline_rms_rad") == pytest.approx(0.058, abs=0.02)


def test_healthy_adapts_to_the_target_with_resistance(report: dict) -> None:
    assert _value(report, "healthy_adapted_rms_rad") == pytest.approx(0.25, abs=0.03)
    assert _value(report, "healthy_final_mean_stiffness_nm_per_rad") > 0.0


def test_healthy_time_constant_is_near_90_s(report: dict) -> None:
    assert 45.0 <= _value(report, "healthy_time_constant_s") <= 180.0


@pytest.mark.xfail(
    strict=True,
    reason="not reproduced: the stroke map's workspace mean drifts slowly (fit τ ≈ 700 s), "
    "because the assistive nodes grow only where the error peaks (see report.json)",
)
def test_stroke_time_constant_is_near_90_s(report: dict) -> None:
    assert 45.0 <= _value(report, "stroke_time_constant_s") <= 180.0


def test_stroke_improves_with_assistance(report: dict) -> None:
    assert _value(report, "stroke_final_rms_rad") < _value(report, "stroke_initial_rms_rad")
    nodes = _value(report, "stroke_final_stiffness_nodes_nm_per_rad")
    assert sum(nodes[2:15]) / 13 < 0.0


def test_stroke_gain_peaks_where_the_perturbation_peaks(report: dict) -> None:
    positive, negative = _value(report, "stroke_gain_peak_positions_rad")
    assert positive == pytest.approx(1.0, abs=0.4)
    assert negative == pytest.approx(-1.3, abs=0.4)


def test_limiter_limits(report: dict) -> None:
    assert _value(report, "limiter_min_torque_nm") == pytest.approx(12.09, abs=0.01)
    assert _value(report, "limiter_max_torque_nm") == pytest.approx(48.24, abs=0.01)
