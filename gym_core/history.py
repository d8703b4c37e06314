"""The patient-history store: one SQLite file (WAL), idempotent by trial id.

Patient history = the patient, their assessments, trials, sessions, safety events, and the
adaptive state each controller learned for them, per device kind (docs/architecture.md §3), so
that the next session on any station starts where the last one ended. The patient and
assessment rows are `PatientRows`'s (`gym_core.history_patients`); a history read in parts
reads its trials in their order, a page at a time (`TrialOrder`, `gym_core.history_order`).
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, Literal

from protocols import CommandedTrial, PatientHistory, TrialResult

from .errors import HistoryError
from .history_events import EventRows
from .history_order import TrialOrder, run_seq, trials_where
from .history_patients import PatientRows
from .history_rows import (
    UnreadableRecordError,
    json_object,
    read_back,
    readable,
    rollback,
    valid_rows,
)
from .history_schema import is_storage_fault, open_history_db
from .trial_order import in_trial_order, order_key

__all__ = ["HistoryStore", "StoreOutcome", "UnreadableRecordError"]


#: How long a store that lost its database waits before opening it again.
_REOPEN_AFTER_S = 1.0

#: What `HistoryStore.store_trial` made of a result.
StoreOutcome = Literal["stored", "duplicate", "conflict"]


class HistoryStore(PatientRows, EventRows, TrialOrder):
    """Thread-safe access to the history database (Zenoh callbacks arrive on their own threads).

    After a storage fault (read-only, I/O error, corrupt page, file gone) the connection is
    closed and opened again, with its integrity check, on the next call (reads go on while
    only writes fail); an open that fails is tried again at most once per `_REOPEN_AFTER_S`:
    the store recovers by itself when the fault clears. With
    `tolerate_faults`, a database that cannot be opened yet is not an error here but on each
    call until it opens (the history service stays up; `fault` says why).
    """

    def __init__(
        self, path: str | Path, *, tolerate_faults: bool = False, busy_timeout_ms: int = 5000
    ) -> None:
        self.path = Path(path)
        self._busy_timeout_ms = busy_timeout_ms
        self._lock = threading.Lock()
        self._db: sqlite3.Connection | None = None
        # When (monotonic) an open last failed; -inf: open at the next call.
        self._open_failed_at = -math.inf
        # Whether the file was not writable when the connection opened (it is read-only then).
        self._read_only = False
        #: Why the database is not open ("" while it is).
        self.fault = ""
        try:
            self._open()
        except HistoryError:
            if not tolerate_faults:
                raise

    def _open(self, *, write: bool = False) -> sqlite3.Connection:
        """The open connection; opens it (again) if a fault closed it. Holds `_lock`.

        SQLite opens a file on a read-only file system read-only, and the connection stays
        so: one about to write is opened again once the file is writable.
        """
        if self._db is not None and write and self._read_only and os.access(self.path, os.W_OK):
            self._db.close()
            self._db = None
        if self._db is not None:
            return self._db
        if time.monotonic() - self._open_failed_at < _REOPEN_AFTER_S:
            raise HistoryError(self.fault)
        try:
            self._db = open_history_db(self.path, busy_timeout_ms=self._busy_timeout_ms)
        except HistoryError as err:
            self._open_failed_at = time.monotonic()
            self.fault = str(err)
            raise
        self._open_failed_at = -math.inf
        self._read_only = not os.access(self.path, os.W_OK)
        self.fault = ""
        return self._db

    def _drop(self, err: sqlite3.Error) -> None:
        """Close the connection after a storage fault, so the next call opens it again."""
        if self._db is not None and is_storage_fault(err):
            self.fault = f"history database {self.path}: {err}"
            with suppress(sqlite3.Error):
                self._db.close()
            self._db = None

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            if self._db is not None:
                self._db.close()
                self._db = None

    def __enter__(self) -> HistoryStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _transaction(self, what: str) -> Iterator[sqlite3.Connection]:
        """`BEGIN IMMEDIATE` ... `COMMIT`, rolled back on any error; sqlite errors become
        `HistoryError` naming `what`."""
        with self._lock:
            db = self._open(write=True)
            try:
                db.execute("BEGIN IMMEDIATE")
                yield db
                db.execute("COMMIT")
            except (sqlite3.Error, HistoryError) as err:
                rollback(db)
                if isinstance(err, HistoryError):
                    raise
                self._drop(err)
                raise HistoryError(f"{what}: {err}") from None

    def _write(self, sql: str, args: tuple[Any, ...]) -> int:
        with self._lock:
            db = self._open(write=True)
            try:
                return db.execute(sql, args).rowcount
            except sqlite3.Error as err:
                self._drop(err)
                raise HistoryError(f"history write failed: {err}") from None

    def _read(self, sql: str, args: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            db = self._open()
            try:
                return db.execute(sql, args).fetchall()
            except sqlite3.Error as err:
                self._drop(err)
                raise HistoryError(f"history read failed: {err}") from None

    def store_trial(self, result: TrialResult) -> StoreOutcome:
        """Store a trial once by trial id, and say what became of it.

        "stored" the first time; "duplicate" when the stored trial has the same content;
        "conflict" when it has other content: this copy is kept apart (`conflicts`), never
        merged into the trial, for a person to look at. The learned state moves forward only
        with a completed trial: an aborted one may have adapted on a partial, unsafe run.
        """
        content = readable(result, f"trial {result.trial_id}")
        with self._transaction(f"cannot store trial {result.trial_id}") as db:
            outcome = self._store_trial(db, result, content)
            read_back(db, result)
        return outcome

    @staticmethod
    def _store_trial(db: sqlite3.Connection, result: TrialResult, content: str) -> StoreOutcome:
        """`store_trial` inside its transaction."""
        row = db.execute(
            "SELECT result FROM trials WHERE trial_id = ?", (result.trial_id,)
        ).fetchone()
        if row is not None:
            if _canonical(row[0]) == _canonical(content):
                return "duplicate"
            db.execute(
                "INSERT OR IGNORE INTO trial_conflicts (trial_id, session_id, patient_id, result) "
                "VALUES (?, ?, ?, ?)",
                (result.trial_id, result.session_id, result.patient_id, content),
            )
            return "conflict"
        db.execute(
            "INSERT INTO trials (trial_id, session_id, patient_id, device_kind, status, "
            "ended_at, result, station_id, run_seq, placed_by) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                result.trial_id,
                result.session_id,
                result.patient_id,
                result.device_kind,
                result.status,
                result.ended_at,
                content,
                result.station_id,
                run_seq(result),
                order_key(result),
            ),
        )
        if result.status == "completed" and result.learned_state:
            db.execute(
                "INSERT OR REPLACE INTO learned_state VALUES (?, ?, ?, ?)",
                (
                    result.patient_id,
                    result.device_kind,
                    result.trial_id,
                    json.dumps(result.learned_state, separators=(",", ":")),
                ),
            )
        return "stored"

    def conflicts(self, patient_id: str, *, session_id: str | None = None) -> list[TrialResult]:
        """Copies of a patient's stored trials that came with other content, as they arrived."""
        return self._conflicts(patient_id, session_id, [])

    def _conflicts(
        self, patient_id: str, session_id: str | None, damaged: list[str]
    ) -> list[TrialResult]:
        sql = "SELECT seq, result FROM trial_conflicts WHERE patient_id = ?"
        args: tuple[str, ...] = (patient_id,)
        if session_id is not None:
            sql, args = sql + " AND session_id = ?", (patient_id, session_id)
        rows = self._read(sql + " ORDER BY seq", args)
        return valid_rows(rows, TrialResult, "trial_conflicts", damaged)

    def record_commanded(self, trial: CommandedTrial) -> CommandedTrial:
        """Keep a trial the scheduler commanded; the first word on a trial id stands.

        Returns what is kept, so the caller sees when a later copy disagrees with it, with
        this announcement's number (`order_seq`: one counter for the clinic). Each
        announcement gets the next number: a trial announced again, because its station did
        not take it the first time, is placed where it ran, not where it was first meant to.
        """
        record = readable(trial, f"commanded trial {trial.trial_id}")
        with self._transaction(f"cannot record commanded trial {trial.trial_id}") as db:
            db.execute(
                "INSERT OR IGNORE INTO commanded_trials VALUES (?, ?, ?, ?)",
                (trial.trial_id, trial.station_id, trial.patient_id, record),
            )
            number = db.execute(
                "INSERT INTO command_numbers (trial_id) VALUES (?)", (trial.trial_id,)
            ).lastrowid
        kept = self.commanded(trial.trial_id)
        if kept is None:
            raise HistoryError(f"commanded trial {trial.trial_id} was not kept")
        return kept.model_copy(update={"order_seq": number})

    def commanded(self, trial_id: str) -> CommandedTrial | None:
        """The commanded trial of this id, if the scheduler announced one."""
        rows = self._read(
            "SELECT trial_id, record FROM commanded_trials WHERE trial_id = ?", (trial_id,)
        )
        found = valid_rows(rows, CommandedTrial, "commanded_trials", [])
        return found[0] if found else None

    def was_numbered(self, trial_id: str, order_seq: int) -> bool:
        """Whether the history gave `order_seq` to an announcement of `trial_id`."""
        return bool(
            self._read(
                "SELECT 1 FROM command_numbers WHERE trial_id = ? AND order_seq = ?",
                (trial_id, order_seq),
            )
        )

    def trials(
        self, patient_id: str, *, session_id: str | None = None, through: int | None = None
    ) -> list[TrialResult]:
        """A patient's trials in the order they ran (optionally one session's, optionally those
        stored up to row `through`, `last_trial_row`): each station's by its sequence number,
        whatever its wall clock said (`gym_core.trial_order`).

        Stored rows that no longer validate are left out (`history` reports them).
        """
        return self._trials(patient_id, session_id, [], through)

    def _trials(
        self,
        patient_id: str,
        session_id: str | None,
        damaged: list[str],
        through: int | None = None,
    ) -> list[TrialResult]:
        where, args = trials_where(patient_id, session_id, through)
        rows = self._read(f"SELECT trial_id, result FROM trials WHERE {where}", args)
        return in_trial_order(valid_rows(rows, TrialResult, "trials", damaged))

    def last_trial_row(self) -> int:
        """Where the trials table ends now (0 when empty): trials are only ever added, each
        in a later row (no row of `trials` is ever deleted, nor the table vacuumed), so the
        trials up to it are a snapshot that never changes."""
        return int(self._read("SELECT coalesce(max(rowid), 0) FROM trials")[0][0])

    def trials_by_id(self, trial_ids: Sequence[str]) -> dict[str, TrialResult]:
        """The stored trials of these ids (those stored and readable), by id."""
        marks = ", ".join("?" * len(trial_ids))
        rows = self._read(
            f"SELECT trial_id, result FROM trials WHERE trial_id IN ({marks})", tuple(trial_ids)
        )
        return {t.trial_id: t for t in valid_rows(rows, TrialResult, "trials", [])}

    def learned_state(self, patient_id: str) -> dict[str, dict[str, Any]]:
        """The learned controller state of a patient's latest completed trial, by device kind:
        by the trial's end (its station's sequence), not by which result arrived last."""
        return self._learned_state(patient_id, [])

    def _learned_state(self, patient_id: str, damaged: list[str]) -> dict[str, dict[str, Any]]:
        rows = self._read(
            "SELECT device_kind, state FROM learned_state WHERE patient_id = ?", (patient_id,)
        )
        states = {}
        for kind, state in rows:
            try:
                states[kind] = json_object(state)
            except ValueError as err:
                damaged.append(f"learned_state {patient_id}/{kind}: {err}")
        # A result resent late (an outbox after a partition) is stored last but ran earlier:
        # the newest trial's state stands, whichever arrived last (its damage is reported above).
        # Every kind with a learned state has its row above: no other kind's trials are read.
        for kind, _state in rows:
            latest = self._latest_learning(patient_id, kind)
            if latest is not None:
                states[kind] = latest.learned_state
        return states

    def history(
        self,
        patient_id: str,
        *,
        session_id: str | None = None,
        through: int | None = None,
        trials: bool = True,
    ) -> PatientHistory:
        """Everything the history holds for one patient (the trials those stored up to row
        `through`, if given; none without `trials`, for a reader of `trial_rows`); rows that
        no longer validate are left out and named, with the reason, in `damaged`."""
        damaged: list[str] = []
        return PatientHistory(
            patient=self._patient(patient_id, damaged),
            trials=tuple(self._trials(patient_id, session_id, damaged, through) if trials else ()),
            learned_state=self._learned_state(patient_id, damaged),
            assessments=tuple(self._assessments(patient_id, damaged)),
            conflicts=tuple(self._conflicts(patient_id, session_id, damaged)),
            damaged=tuple(damaged),
        )


def _canonical(result_json: str) -> str:
    """A stored result's content in one spelling (key order, whitespace) for comparison."""
    return json.dumps(json.loads(result_json), sort_keys=True, separators=(",", ":"))
