"""The coordinator's trial table: one row per trial, the test rule's verdict beside the status."""

from __future__ import annotations

from rich.console import Console

from gym_core.tables import trial_table
from tests.factories import trial_result


def _cells(table) -> list[list[str]]:
    """The body rows of a rendered table, as stripped cells."""
    console = Console(width=200, record=True)
    console.print(table)
    lines = [line for line in console.export_text().splitlines() if line.startswith("│ t")]
    return [[cell.strip() for cell in line.strip("│").split("│")] for line in lines]


def test_each_trial_shows_its_status_success_and_headline_measure():
    trials = [
        trial_result("t1", metrics={"rms_error_rad": 0.123}),
        trial_result("t2", success=False, metrics={"rms_error_rad": 0.9}),
        trial_result("t3", status="aborted", success=False, abort_reason="estop", metrics={}),
    ]
    rows = _cells(trial_table(trials, title="history of p1"))
    assert [row[6:] for row in rows] == [
        ["completed", "yes", "rms error 0.123 rad"],
        ["completed", "no", "rms error 0.900 rad"],
        ["aborted: estop", "no", "-"],
    ]
