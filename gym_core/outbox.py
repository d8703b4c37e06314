"""A station's durable outbox: a trial result is on disk before it is on the bus.

Results stay in the outbox (SQLite, WAL, synchronous=FULL) until the history service
acknowledges them, and are resent until then, across restarts of the station (DESIGN.md §3).
"""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

__all__ = ["Outbox"]


class Outbox:
    """Pending trial results of one station, keyed by trial id."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS outbox ("
            " trial_id TEXT PRIMARY KEY, payload BLOB NOT NULL, queued_at REAL NOT NULL)"
        )
        self._lock = threading.Lock()

    def put(self, trial_id: str, payload: bytes) -> None:
        """Queue a result durably (the same trial id twice keeps the first)."""
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO outbox VALUES (?, ?, ?)", (trial_id, payload, time.time())
            )

    def acknowledge(self, trial_id: str) -> bool:
        """Forget an acknowledged result; False if it was not pending."""
        with self._lock:
            return (
                self._db.execute("DELETE FROM outbox WHERE trial_id = ?", (trial_id,)).rowcount > 0
            )

    def pending(self, *, older_than_s: float = 0.0) -> list[tuple[str, bytes]]:
        """Unacknowledged results queued at least `older_than_s` ago, oldest first."""
        with self._lock:
            return self._db.execute(
                "SELECT trial_id, payload FROM outbox WHERE queued_at <= ? ORDER BY queued_at",
                (time.time() - older_than_s,),
            ).fetchall()

    def __len__(self) -> int:
        with self._lock:
            return self._db.execute("SELECT COUNT(*) FROM outbox").fetchone()[0]

    def close(self) -> None:
        """Close the file; pending results stay in it."""
        with self._lock:
            self._db.close()
