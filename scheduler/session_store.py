"""The scheduler's own durable record: which sessions it accepted, which it has not finished.

Progress is never kept here (it is the patient history); only the plans, so that a scheduler
restarted after a crash resumes every session that was running, and whether the e-stop paused
each one (a pause ends only with a coordinator's `session resume`, not with a restart).

A disk that refuses a write (full, read-only, an I/O error) stops no session. A new plan is
refused with the reason (`StorageError`): one the scheduler could not resume after a crash
must not start. An update of a running one (paused, resumed, finished) is held in memory and
written, in order, at the next write or `retry()` (the scheduler calls it every second), so a
restart after the disk heals resumes what was last decided: a session the e-stop paused
stays paused. `fault` says what the disk said meanwhile.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
from pathlib import Path

from pydantic import TypeAdapter

from gym_core.errors import GymError
from protocols import ClinicSessionPlan, SessionPlan

__all__ = ["AnyPlan", "SessionStore", "StorageError"]

log = logging.getLogger(__name__)

AnyPlan = SessionPlan | ClinicSessionPlan
_PLAN = TypeAdapter(AnyPlan)


class StorageError(GymError, RuntimeError):
    """The scheduler's disk refused to record a new plan; the message says what it said."""


class SessionStore:
    """Accepted session plans (SQLite, WAL), with a running/finished flag and how each ended."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS sessions ("
            " session_id TEXT PRIMARY KEY, plan TEXT NOT NULL, running INTEGER NOT NULL,"
            " paused INTEGER NOT NULL DEFAULT 0)"
        )
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(sessions)")}
        if "paused" not in columns:  # a file of the release before the e-stop pause
            self._db.execute("ALTER TABLE sessions ADD COLUMN paused INTEGER NOT NULL DEFAULT 0")
        if "outcome" not in columns:  # a file of the release before `session list`
            self._db.execute("ALTER TABLE sessions ADD COLUMN outcome TEXT NOT NULL DEFAULT ''")
        self._lock = threading.Lock()
        # Updates the disk refused, in the order they were made (each sets, so replaying the
        # list in order leaves the file as if none had been refused).
        self._unsaved: list[tuple[str, tuple[object, ...]]] = []
        #: The last storage error, "" while the disk takes every write.
        self.fault = ""

    def accept(self, plan: AnyPlan) -> None:
        """Record a plan as running (again, if it was finished); `StorageError` if the disk
        refuses it."""
        statement = (
            "INSERT OR REPLACE INTO sessions VALUES (?, ?, 1, 0, '')",
            (plan.session_id, plan.model_dump_json()),
        )
        with self._lock:
            self._unsaved.append(statement)
            if self._write_unsaved():
                return
            self._unsaved.remove(statement)  # refused, not held: the plan does not start
        raise StorageError(
            f"the scheduler's disk refused the plan ({self.fault}): free room in "
            f"{self.path.parent} and submit it again"
        )

    def finish(self, session_id: str, outcome: str) -> None:
        """The session completed or was abandoned (`outcome` says which): do not resume it."""
        self._update(
            "UPDATE sessions SET running = 0, outcome = ? WHERE session_id = ?",
            (outcome, session_id),
        )

    def set_paused(self, session_id: str, paused: bool) -> None:
        """Record that the e-stop paused the session (or that a coordinator resumed it)."""
        self._update(
            "UPDATE sessions SET paused = ? WHERE session_id = ?", (int(paused), session_id)
        )

    def retry(self) -> bool:
        """Write the updates the disk refused before; True once none is held."""
        with self._lock:
            return self._write_unsaved()

    def _update(self, sql: str, args: tuple[object, ...]) -> None:
        with self._lock:
            self._unsaved.append((sql, args))
            self._write_unsaved()

    def _write_unsaved(self) -> bool:
        """Every held update in one transaction: all of them reach the file, or none."""
        if not self._unsaved:
            return True
        try:
            with self._db:
                self._db.execute("BEGIN IMMEDIATE")
                for sql, args in self._unsaved:
                    self._db.execute(sql, args)
        except sqlite3.Error as err:
            self._refused(err)
            return False
        if self.fault:
            log.warning(
                "scheduler storage recovered: %d session updates written to %s",
                len(self._unsaved), self.path,
            )  # fmt: skip
        self._unsaved.clear()
        self.fault = ""
        return True

    def _refused(self, err: sqlite3.Error) -> None:
        if not self.fault:
            log.error("scheduler storage fault: %s refused a write (%s)", self.path, err)
        self.fault = f"{type(err).__name__}: {err}"

    def running(self) -> list[tuple[AnyPlan, bool]]:
        """Plans to resume, oldest first, each with whether the e-stop had paused it."""
        with self._lock:
            rows = self._db.execute(
                "SELECT plan, paused FROM sessions WHERE running = 1 ORDER BY rowid"
            )
            return [(_PLAN.validate_json(plan), bool(paused)) for plan, paused in rows.fetchall()]

    def every(self) -> list[tuple[AnyPlan, bool, bool, str]]:
        """Every plan accepted, oldest first: (plan, running, paused by the e-stop, outcome)."""
        with self._lock:
            rows = self._db.execute(
                "SELECT plan, running, paused, outcome FROM sessions ORDER BY rowid"
            ).fetchall()
        return [(_PLAN.validate_json(p), bool(r), bool(q), o) for p, r, q, o in rows]

    def close(self) -> None:
        """Close the file."""
        with self._lock:
            self._db.close()
