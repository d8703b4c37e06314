"""Tables the coordinator reads on the terminal."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from rich.table import Table

from protocols import (
    Assessment,
    PatientRecord,
    PatientReply,
    PatientSchedule,
    SessionSummary,
    StationStatus,
    TrialResult,
)

from .clocks import wall_now
from .config import ClinicConfig

__all__ = [
    "CLOCK_SHOWN_S",
    "assessments_table",
    "clock_offsets",
    "patient_table",
    "patients_table",
    "schedule_table",
    "sessions_table",
    "status_table",
    "trial_table",
]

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


#: A station clock this far from the reader's is shown: the times it stamps on its trials are
#: off by as much (their order is not: `gym_core.trial_order`).
CLOCK_SHOWN_S = 2.0


def clock_offsets(statuses: Mapping[str, StationStatus]) -> dict[str, float | None]:
    """How far ahead of this computer's clock each station's was (None: an older station)."""
    now = wall_now()
    return {sid: s.clock_offset_s(now) for sid, s in statuses.items()}


def _clock(offset_s: float | None) -> str:
    if offset_s is None or abs(offset_s) < CLOCK_SHOWN_S:
        return ""
    return f"{abs(offset_s):.0f} s {'ahead' if offset_s > 0 else 'behind'}"


def status_table(
    clinic: ClinicConfig, statuses: Mapping[str, StationStatus], alive: set[str]
) -> Table:
    """One row per configured station: up or not, state, patient, task, difficulty, health,
    and its clock if it is off from this computer's."""
    table = Table(
        "station", "device", "up", "state", "patient", "task", "difficulty", "overruns",
        "rejected", "unacked", "clock", title=f"clinic {clinic.name}",
    )  # fmt: skip
    offsets = clock_offsets(statuses)
    for station in clinic.stations:
        s = statuses.get(station.id)
        up = "yes" if f"station/{station.id}" in alive else "NO"
        if s is None:
            table.add_row(station.id, station.device, up, "-", "", "", "", "", "", "", "")
            continue
        difficulty = "" if s.difficulty is None else f"{s.difficulty:.2f}"
        link = f" (link: {faults})" if (faults := s.link_faults()) else ""
        table.add_row(
            station.id, s.device_kind, up, s.state, s.patient_id or "", s.task or "", difficulty,
            str(s.loop_overruns),
            str(s.rejected_messages) + link,
            str(s.pending_results) + (f" (disk: {s.storage_fault})" if s.storage_fault else ""),
            _clock(offsets[station.id]),
        )  # fmt: skip
    return table


def _simulated_arm(simulation: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(simulation.items())) or "-"


def patients_table(patients: Iterable[PatientRecord]) -> Table:
    """One row per patient: id, name, current Fugl-Meyer score, status, simulated arm."""
    table = Table("patient", "name", "Fugl-Meyer", "status", "simulated arm", title="patients")
    for p in patients:
        score = "-" if p.fugl_meyer is None else str(p.fugl_meyer)
        status = "archived" if p.archived else "active"
        table.add_row(p.patient_id, p.name, score, status, _simulated_arm(p.simulation))
    return table


def patient_table(card: PatientReply) -> Table:
    """One patient's record and what their history holds, a field a row."""
    p = card.patients[0]
    table = Table("field", "value", title=f"patient {p.patient_id}")
    rows = [
        ("name", p.name or "-"),
        ("status", "archived" if p.archived else "active"),
        ("Fugl-Meyer", "-" if p.fugl_meyer is None else f"{p.fugl_meyer} (latest assessment)"),
        ("simulated arm", _simulated_arm(p.simulation)),
        ("trials", str(card.trials)),
        ("sessions", ", ".join(card.sessions) or "-"),
        ("learned state", ", ".join(card.learned_devices) or "-"),
    ]
    for field, value in rows:
        table.add_row(field, value)
    return table


def assessments_table(patient_id: str, assessments: Iterable[Assessment]) -> Table:
    """A patient's dated series of assessments, oldest first."""
    table = Table("date", "scale", "score", "note", title=f"assessments of {patient_id}")
    for a in assessments:
        table.add_row(a.at[:10], a.scale.replace("_", " "), str(a.score), a.note)
    return table


def sessions_table(sessions: Iterable[SessionSummary]) -> Table:
    """One row per session: state, stations, each patient's progress, how it ended."""
    table = Table("session", "kind", "state", "stations", "patients", "outcome", title="sessions")
    for s in sessions:
        patients = []
        for p in s.patients:
            done = f"{p.trials_done}/{p.trials_planned}" if p.trials_planned else "-"
            patients.append(f"{p.patient_id} {done}" + (" (paused)" if p.paused else ""))
        table.add_row(
            s.session_id, s.plan_kind, s.state, ", ".join(s.stations), "; ".join(patients),
            s.outcome or "-",
        )  # fmt: skip
    return table
