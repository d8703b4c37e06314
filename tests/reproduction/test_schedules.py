"""Reproduction of the claim seed 000 cites from [28] (Choi et al. 2008) on simulated patients.

Claim: adaptive schedules (eq. 14 trial numbers, eq. 15 difficulty) outperform fixed random
scheduling at fixed difficulty. Criterion (stated before running): on the hardest task (the one
with the lowest post-test success after session 1 under the random schedule), the 95 % paired
bootstrap interval of the last post-test's success rate, adaptive − random, lies above 0; and
so does the mean over tasks. Not asserted, reported: on the easiest task (doorbell) the adaptive
schedule does worse in our model: eq. 14 moves trials away from it, and its eq. 15 rule (α < 0 on
force, P_ref = 18 N) settles the bell at Diff ≈ 1 for able patients, and drives it to its maximum
for those who cannot push 18 N, neither of which is a challenge point.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scheduler.experiment import run_schedules_experiment

pytestmark = pytest.mark.reproduction


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out_dir = tmp_path_factory.mktemp("schedules")
    fractions: list[float] = []
    result = run_schedules_experiment(out_dir, seed=0, progress=lambda _, f: fractions.append(f))
    assert fractions and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert json.loads((out_dir / "report.json").read_text()) == json.loads(json.dumps(result))
    for name in ("post_test_success", "allocation"):
        assert (out_dir / f"{name}.png").stat().st_size > 1000
    return result


def test_report_shape(report: dict) -> None:
    assert report["experiment"] == "schedules" and report["seed"] == 0
    for entry in report["metrics"].values():
        assert set(entry) == {"value", "paper", "note"}


def test_adaptive_beats_random_on_the_hardest_task(report: dict) -> None:
    hardest = report["metrics"]["hardest_task"]["value"]
    low, _ = report["metrics"][f"final_post_difference/{hardest}"]["value"]["ci95"]
    assert low > 0.0


def test_adaptive_beats_random_over_all_tasks(report: dict) -> None:
    low, _ = report["metrics"]["final_post_difference/all_tasks"]["value"]["ci95"]
    assert low > 0.0


def test_eq14_gives_the_hardest_task_the_most_trials(report: dict) -> None:
    hardest = report["metrics"]["hardest_task"]["value"]
    trials = report["metrics"]["adaptive_practice_trials"]["value"]
    assert all(trials[hardest][-1] >= other[-1] for other in trials.values())


def test_same_seed_same_report(tmp_path: Path) -> None:
    a = run_schedules_experiment(tmp_path / "a", seed=3, patients=4, sessions=2)
    b = run_schedules_experiment(tmp_path / "b", seed=3, patients=4, sessions=2)
    assert a == b
