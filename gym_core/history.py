"""The patient-history store: one SQLite file (WAL), idempotent by trial id.

Patient history = the patient, their assessments, trials, sessions, safety events, and the
adaptive state each controller learned for them, per device kind (DESIGN.md §3), so that the
next session on any station starts where the last one ended.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from pathlib import Path
from typing import Any

from protocols import (
    Assessment,
    PatientHistory,
    PatientRecord,
    SafetyEvent,
    SessionEvent,
    TrialResult,
)

from .errors import HistoryError

__all__ = ["HistoryStore"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS patients (
    patient_id TEXT PRIMARY KEY,
    record     TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trials (
    trial_id    TEXT PRIMARY KEY,
    session_id  TEXT NOT NULL,
    patient_id  TEXT NOT NULL,
    device_kind TEXT NOT NULL,
    status      TEXT NOT NULL,
    ended_at    TEXT NOT NULL,
    result      TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS trials_by_patient ON trials (patient_id, ended_at);
CREATE TABLE IF NOT EXISTS learned_state (
    patient_id  TEXT NOT NULL,
    device_kind TEXT NOT NULL,
    trial_id    TEXT NOT NULL,
    state       TEXT NOT NULL,
    PRIMARY KEY (patient_id, device_kind)
);
CREATE TABLE IF NOT EXISTS session_events (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL,
    patient_id TEXT NOT NULL,
    event      TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS assessments (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    patient_id TEXT NOT NULL,
    record     TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS safety_events (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    station_id TEXT NOT NULL,
    event      TEXT NOT NULL
);
"""


class HistoryStore:
    """Thread-safe access to the history database (Zenoh callbacks arrive on their own threads)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA busy_timeout=5000")
            self._db.executescript(_SCHEMA)
        except sqlite3.Error as err:
            raise HistoryError(f"cannot open history database {self.path}: {err}") from None
        self._lock = threading.Lock()

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            self._db.close()

    def __enter__(self) -> HistoryStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self, sql: str, args: tuple[Any, ...]) -> int:
        with self._lock:
            try:
                return self._db.execute(sql, args).rowcount
            except sqlite3.Error as err:
                raise HistoryError(f"history write failed: {err}") from None

    def _read(self, sql: str, args: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            try:
                return self._db.execute(sql, args).fetchall()
            except sqlite3.Error as err:
                raise HistoryError(f"history read failed: {err}") from None

    def put_patient(self, patient: PatientRecord) -> None:
        """Add a patient, or replace their record."""
        self._write(
            "INSERT OR REPLACE INTO patients VALUES (?, ?)",
            (patient.patient_id, patient.model_dump_json()),
        )

    def patient(self, patient_id: str) -> PatientRecord | None:
        """One patient's record, if known."""
        rows = self._read("SELECT record FROM patients WHERE patient_id = ?", (patient_id,))
        return PatientRecord.model_validate_json(rows[0][0]) if rows else None

    def patients(self) -> list[PatientRecord]:
        """Every patient, by id."""
        rows = self._read("SELECT record FROM patients ORDER BY patient_id")
        return [PatientRecord.model_validate_json(r[0]) for r in rows]

    def store_trial(self, result: TrialResult) -> bool:
        """Store a trial once; return False when this trial id was already stored.

        The learned state moves forward only with a completed trial: an aborted one may have
        adapted on a partial, unsafe run.
        """
        with self._lock:
            try:
                self._db.execute("BEGIN IMMEDIATE")
                inserted = self._db.execute(
                    "INSERT OR IGNORE INTO trials VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (
                        result.trial_id,
                        result.session_id,
                        result.patient_id,
                        result.device_kind,
                        result.status,
                        result.ended_at,
                        result.model_dump_json(),
                    ),
                ).rowcount
                if inserted and result.status == "completed" and result.learned_state:
                    self._db.execute(
                        "INSERT OR REPLACE INTO learned_state VALUES (?, ?, ?, ?)",
                        (
                            result.patient_id,
                            result.device_kind,
                            result.trial_id,
                            json.dumps(result.learned_state, separators=(",", ":")),
                        ),
                    )
                self._db.execute("COMMIT")
            except sqlite3.Error as err:
                self._db.execute("ROLLBACK")
                raise HistoryError(f"cannot store trial {result.trial_id}: {err}") from None
        return bool(inserted)

    def trials(self, patient_id: str, *, session_id: str | None = None) -> list[TrialResult]:
        """A patient's trials in the order they ended (optionally one session's)."""
        if session_id is None:
            rows = self._read(
                "SELECT result FROM trials WHERE patient_id = ? ORDER BY ended_at, trial_id",
                (patient_id,),
            )
        else:
            rows = self._read(
                "SELECT result FROM trials WHERE patient_id = ? AND session_id = ? "
                "ORDER BY ended_at, trial_id",
                (patient_id, session_id),
            )
        return [TrialResult.model_validate_json(r[0]) for r in rows]

    def learned_state(self, patient_id: str) -> dict[str, dict[str, Any]]:
        """The latest learned controller state of a patient, by device kind."""
        rows = self._read(
            "SELECT device_kind, state FROM learned_state WHERE patient_id = ?", (patient_id,)
        )
        return {kind: json.loads(state) for kind, state in rows}

    def record_assessment(self, assessment: Assessment) -> None:
        """Append an assessment, and make its score the patient's current one."""
        with self._lock:
            try:
                self._db.execute("BEGIN IMMEDIATE")
                self._db.execute(
                    "INSERT INTO assessments (patient_id, record) VALUES (?, ?)",
                    (assessment.patient_id, assessment.model_dump_json()),
                )
                row = self._db.execute(
                    "SELECT record FROM patients WHERE patient_id = ?", (assessment.patient_id,)
                ).fetchone()
                if row is None:
                    raise HistoryError(f"no patient {assessment.patient_id!r} to assess")
                patient = PatientRecord.model_validate_json(row[0])
                updated = patient.model_copy(update={"fugl_meyer": assessment.score})
                self._db.execute(
                    "UPDATE patients SET record = ? WHERE patient_id = ?",
                    (updated.model_dump_json(), assessment.patient_id),
                )
                self._db.execute("COMMIT")
            except HistoryError:
                self._db.execute("ROLLBACK")
                raise
            except sqlite3.Error as err:
                self._db.execute("ROLLBACK")
                raise HistoryError(f"cannot store the assessment: {err}") from None

    def assessments(self, patient_id: str) -> list[Assessment]:
        """A patient's assessments, oldest first."""
        rows = self._read(
            "SELECT record FROM assessments WHERE patient_id = ? ORDER BY seq", (patient_id,)
        )
        return [Assessment.model_validate_json(r[0]) for r in rows]

    def history(self, patient_id: str, *, session_id: str | None = None) -> PatientHistory:
        """Everything the history holds for one patient."""
        return PatientHistory(
            patient=self.patient(patient_id),
            trials=tuple(self.trials(patient_id, session_id=session_id)),
            learned_state=self.learned_state(patient_id),
            assessments=tuple(self.assessments(patient_id)),
        )

    def record_session_event(self, event: SessionEvent) -> None:
        """Append a session event."""
        self._write(
            "INSERT INTO session_events (session_id, patient_id, event) VALUES (?, ?, ?)",
            (event.session_id, event.patient_id, event.model_dump_json()),
        )

    def record_safety_event(self, event: SafetyEvent) -> None:
        """Append a safety event (they are kept like trials, DESIGN.md §4)."""
        self._write(
            "INSERT INTO safety_events (station_id, event) VALUES (?, ?)",
            (event.station_id, event.model_dump_json()),
        )

    def safety_events(self) -> list[SafetyEvent]:
        """Every safety event, oldest first."""
        rows = self._read("SELECT event FROM safety_events ORDER BY seq")
        return [SafetyEvent.model_validate_json(r[0]) for r in rows]
