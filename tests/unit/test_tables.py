"""The coordinator's tables: one row per trial, the test rule's verdict beside the status; one
row per station, its clock beside its health when it is off."""

from __future__ import annotations

from datetime import timedelta

from rich.console import Console

from gym_core.clinic import write_clinic_file
from gym_core.clocks import wall_now
from gym_core.config import load_config
from gym_core.tables import clock_offsets, status_table, trial_table
from protocols import StationStatus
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


def test_a_station_whose_clock_is_off_says_so_in_the_status_table(tmp_path):
    clinic = load_config(
        write_clinic_file(
            tmp_path, name="c", stations=[("td1", "theradrive"), ("td2", "theradrive")]
        )
    )
    now = wall_now()

    def status(sid: str, sent_at: str) -> StationStatus:
        return StationStatus(
            station_id=sid, device_kind="theradrive", state="idle", tasks=("tracking",),
            sent_at=sent_at,
        )  # fmt: skip

    statuses = {
        "td1": status("td1", (now - timedelta(hours=1)).isoformat()),
        "td2": status("td2", now.isoformat()),
    }
    offsets = clock_offsets(statuses)
    assert -3601 < offsets["td1"] < -3599 and abs(offsets["td2"]) < 1
    assert clock_offsets({"old": status("old", "")}) == {"old": None}  # an older station
    console = Console(width=200, record=True)
    console.print(status_table(clinic, statuses, {"station/td1", "station/td2"}))
    rows = {
        cells[0]: cells
        for line in console.export_text().splitlines()
        if line.startswith("│ td")
        for cells in [[c.strip() for c in line.strip("│").split("│")]]
    }
    assert rows["td1"][-1] == "3600 s behind" and rows["td2"][-1] == ""
