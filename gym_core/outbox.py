"""A station's durable outbox: a trial result is on disk before it is on the bus.

Results stay pending (SQLite, WAL, synchronous=FULL) until the history service acknowledges
them, and are resent until then, across restarts of the station (DESIGN.md §3). Acknowledged
results are kept, so a command that names a trial this station already ran is answered with
its result instead of running the patient through it again.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

__all__ = ["Outbox"]


class Outbox:
    """Trial results of one station, keyed by trial id."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS results ("
            " trial_id TEXT PRIMARY KEY, payload BLOB NOT NULL, queued_at REAL NOT NULL,"
            " acknowledged INTEGER NOT NULL DEFAULT 0)"
        )
        self._lock = threading.Lock()

    def put(self, trial_id: str, payload: bytes) -> None:
        """Queue a result durably (the same trial id twice keeps the first)."""
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO results VALUES (?, ?, ?, 0)",
                (trial_id, payload, time.time()),
            )

    def acknowledge(self, trial_id: str) -> bool:
        """Mark a result as stored by the history; False if it was not pending."""
        with self._lock:
            return (
                self._db.execute(
                    "UPDATE results SET acknowledged = 1 WHERE trial_id = ? AND acknowledged = 0",
                    (trial_id,),
                ).rowcount
                > 0
            )

    def pending(self, *, older_than_s: float = 0.0) -> list[tuple[str, bytes]]:
        """Unacknowledged results queued at least `older_than_s` ago, oldest first."""
        with self._lock:
            return self._db.execute(
                "SELECT trial_id, payload FROM results WHERE acknowledged = 0 AND queued_at <= ?"
                " ORDER BY queued_at",
                (time.time() - older_than_s,),
            ).fetchall()

    def result(self, trial_id: str) -> bytes | None:
        """The result this station filed for `trial_id`, acknowledged or not."""
        with self._lock:
            row = self._db.execute(
                "SELECT payload FROM results WHERE trial_id = ?", (trial_id,)
            ).fetchone()
        return row[0] if row else None

    def __len__(self) -> int:
        """How many results still wait for an acknowledgement."""
        with self._lock:
            return self._db.execute(
                "SELECT COUNT(*) FROM results WHERE acknowledged = 0"
            ).fetchone()[0]

    def close(self) -> None:
        """Close the file; every result stays in it."""
        with self._lock:
            self._db.close()
