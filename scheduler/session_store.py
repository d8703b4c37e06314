"""The scheduler's own durable record: which sessions it accepted and has not finished.

Progress is never kept here (it is the patient history); only the plans, so that a scheduler
restarted after a crash resumes every session that was running.
"""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

from pydantic import TypeAdapter

from protocols import ClinicSessionPlan, SessionPlan

__all__ = ["AnyPlan", "SessionStore"]

AnyPlan = SessionPlan | ClinicSessionPlan
_PLAN = TypeAdapter(AnyPlan)


class SessionStore:
    """Accepted session plans (SQLite, WAL), with a running/finished flag."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS sessions ("
            " session_id TEXT PRIMARY KEY, plan TEXT NOT NULL, running INTEGER NOT NULL)"
        )
        self._lock = threading.Lock()

    def accept(self, plan: AnyPlan) -> None:
        """Record a plan as running (again, if it was finished)."""
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO sessions VALUES (?, ?, 1)",
                (plan.session_id, plan.model_dump_json()),
            )

    def finish(self, session_id: str) -> None:
        """The session completed or was abandoned: do not resume it."""
        with self._lock:
            self._db.execute("UPDATE sessions SET running = 0 WHERE session_id = ?", (session_id,))

    def running(self) -> list[AnyPlan]:
        """Plans to resume, oldest first."""
        with self._lock:
            rows = self._db.execute("SELECT plan FROM sessions WHERE running = 1 ORDER BY rowid")
            return [_PLAN.validate_json(row[0]) for row in rows.fetchall()]

    def close(self) -> None:
        """Close the file."""
        with self._lock:
            self._db.close()
