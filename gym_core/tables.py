"""Tables the coordinator reads on the terminal."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from rich.table import Table

from protocols import PatientSchedule, StationStatus, TrialResult

from .config import ClinicConfig

__all__ = ["schedule_table", "status_table", "trial_table"]

#: The headline measure of a trial on each device, and its unit.
_HEADLINES = (
    ("rms_error_rad", "rad"),
    ("rms_error_m", "m"),
    ("range_of_motion_rad", "rad"),
    ("peak_force_n", "N"),
)


def _performance(trial: TrialResult) -> str:
    for name, unit in _HEADLINES:
        if name in trial.metrics:
            return f"{name.rsplit('_', 1)[0].replace('_', ' ')} {trial.metrics[name]:.3f} {unit}"
    return "-"


def trial_table(trials: Iterable[TrialResult], *, title: str) -> Table:
    """A table of trial results (one row each); `success` is the task's test rule's verdict."""
    table = Table(
        "trial", "patient", "station", "task", "phase", "difficulty", "status", "success",
        "performance", title=title,
    )  # fmt: skip
    for t in trials:
        status = t.status if not t.abort_reason else f"{t.status}: {t.abort_reason}"
        table.add_row(
            t.trial_id, t.patient_id, t.station_id, t.task, t.phase or "-",
            f"{t.difficulty:.2f}", status, "yes" if t.success else "no", _performance(t),
        )  # fmt: skip
    return table


def schedule_table(schedule: PatientSchedule) -> Table:
    """One row per planned trial: phase, task, station, difficulty, status."""
    paused = " (paused)" if schedule.paused else ""
    table = Table(
        "#", "phase", "task", "station", "difficulty", "status", "trial",
        title=f"{schedule.patient_id} in {schedule.session_id}{paused}",
    )  # fmt: skip
    for e in schedule.entries:
        difficulty = "-" if e.difficulty is None else f"{e.difficulty:.2f}"
        table.add_row(
            str(e.index), e.phase, e.task, e.station_id or "-", difficulty, e.status,
            e.trial_id or "-",
        )  # fmt: skip
    return table


def status_table(
    clinic: ClinicConfig, statuses: Mapping[str, StationStatus], alive: set[str]
) -> Table:
    """One row per configured station: up or not, state, patient, task, difficulty, health."""
    table = Table(
        "station", "device", "up", "state", "patient", "task", "difficulty", "overruns",
        "rejected", "unacked", title=f"clinic {clinic.name}",
    )  # fmt: skip
    for station in clinic.stations:
        s = statuses.get(station.id)
        up = "yes" if f"station/{station.id}" in alive else "NO"
        if s is None:
            table.add_row(station.id, station.device, up, "-", "", "", "", "", "", "")
            continue
        difficulty = "" if s.difficulty is None else f"{s.difficulty:.2f}"
        table.add_row(
            station.id, s.device_kind, up, s.state, s.patient_id or "", s.task or "", difficulty,
            str(s.loop_overruns), str(s.rejected_messages), str(s.pending_results),
        )  # fmt: skip
    return table
