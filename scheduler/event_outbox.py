"""The scheduler's durable outbox of session events: an event is on disk before it is on the bus.

Each `SessionEvent` gets an `event_id`, is kept (SQLite, WAL, synchronous=FULL) until the
history acknowledges it (`SessionAck` on `scheduler/ack`), and is resent until then, across
restarts of the scheduler, as a station does with its results and safety events
(`gym_core.outbox`). The history stores each event once by its id, so a resend is harmless.
Resends are timed on the monotonic clock and go out in the order the events were filed.

A disk that refuses a write (full, read-only, an I/O error) loses no event and stops no
session: the event is held in memory, published and resent as usual, and written to the file
at the next resend once the disk takes it (acknowledgements too). `fault` says what the disk
said meanwhile. A crash of the scheduler while its disk refuses loses the held events the
history has not acknowledged yet; the session's trials, which are the history's, are not
among them.
"""

from __future__ import annotations

import logging
import math
import sqlite3
import threading
import time
import uuid
from pathlib import Path

import zenoh

from gym_core.errors import ProtocolError
from protocols import ClinicKeys, RejectionCounter, SessionAck, SessionEvent, decode, encode
from protocols.codec import guarded_callback

__all__ = ["RESEND_PERIOD_S", "SessionEventOutbox", "new_event_id"]

log = logging.getLogger(__name__)

#: How long an unacknowledged event waits before it is sent again.
RESEND_PERIOD_S = 1.0


def new_event_id() -> str:
    """A fresh id for a session event (unique across restarts and schedulers)."""
    return uuid.uuid4().hex


class SessionEventOutbox:
    """Publishes session events and resends each until the history acknowledges it."""

    def __init__(
        self, session: zenoh.Session, keys: ClinicKeys, path: Path, rejections: RejectionCounter
    ) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS session_events ("
            " seq INTEGER PRIMARY KEY AUTOINCREMENT, event_id TEXT NOT NULL UNIQUE,"
            " payload BLOB NOT NULL)"
        )
        self._lock = threading.Lock()
        # When (monotonic) this process last sent each event; one filed by an earlier run is
        # due at once.
        self._sent_at: dict[str, float] = {}
        # What the disk refused, in filing order, until a resend writes it: events by id, and
        # the ids acknowledged while their row could not be deleted.
        self._held: dict[str, bytes] = {}
        self._acked_on_file: set[str] = set()
        #: The last storage error, "" while the disk takes every write.
        self.fault = ""
        self._session = session
        self._key = keys.session_events
        self._rejections = rejections
        self._acks = session.declare_subscriber(keys.session_acks, self._on_ack)

    def publish(self, event: SessionEvent) -> None:
        """File the event (by its `event_id`, which it must have), then publish it."""
        payload = encode(event)
        with self._lock:
            self._sent_at[event.event_id] = time.monotonic()
            # Held while an earlier one is: the file keeps the filing order.
            if self._held or not self._file(event.event_id, payload):
                self._held[event.event_id] = payload
        self._session.put(self._key, payload)

    def _file(self, event_id: str, payload: bytes) -> bool:
        try:
            self._db.execute(
                "INSERT OR IGNORE INTO session_events (event_id, payload) VALUES (?, ?)",
                (event_id, payload),
            )
        except sqlite3.Error as err:
            self._refused(err)
            return False
        self._recovered()
        return True

    def resend_due(self, period_s: float = RESEND_PERIOD_S) -> int:
        """Write what the disk refused before, then publish again every unacknowledged event
        not sent in the last `period_s`, oldest first; how many."""
        now = time.monotonic()
        with self._lock:
            self._write_held()
            try:
                rows = self._db.execute(
                    "SELECT event_id, payload FROM session_events ORDER BY seq"
                ).fetchall()
            except sqlite3.Error as err:
                self._refused(err)
                rows = []
            rows = [r for r in rows if r[0] not in self._acked_on_file]
            rows += list(self._held.items())
            due = [r for r in rows if self._sent_at.get(r[0], -math.inf) <= now - period_s]
            self._sent_at.update((event_id, now) for event_id, _payload in due)
        for _event_id, payload in due:
            self._session.put(self._key, payload)
        return len(due)

    def _write_held(self) -> None:
        """The held events and acknowledgements, in one transaction: all of them or none."""
        if not (self._held or self._acked_on_file):
            return
        try:
            with self._db:
                self._db.execute("BEGIN IMMEDIATE")
                self._db.executemany(
                    "INSERT OR IGNORE INTO session_events (event_id, payload) VALUES (?, ?)",
                    list(self._held.items()),
                )
                self._db.executemany(
                    "DELETE FROM session_events WHERE event_id = ?",
                    [(event_id,) for event_id in self._acked_on_file],
                )
        except sqlite3.Error as err:
            self._refused(err)
            return
        self._held.clear()
        self._acked_on_file.clear()
        self._recovered()

    def _recovered(self) -> None:
        if self.fault:
            log.warning("scheduler storage recovered: the event outbox takes writes again")
        self.fault = ""

    def _refused(self, err: sqlite3.Error) -> None:
        if not self.fault:
            log.error("scheduler storage fault: the event outbox refused a write (%s)", err)
        self.fault = f"{type(err).__name__}: {err}"

    def __len__(self) -> int:
        """How many events still wait for an acknowledgement."""
        with self._lock:
            try:
                (on_file,) = self._db.execute("SELECT COUNT(*) FROM session_events").fetchone()
            except sqlite3.Error as err:
                self._refused(err)
                on_file = len(self._acked_on_file)
            return on_file - len(self._acked_on_file) + len(self._held)

    @guarded_callback("session_ack")
    def _on_ack(self, sample: zenoh.Sample) -> None:
        try:
            ack = decode(sample.payload, SessionAck)
        except ProtocolError as err:
            self._rejections.reject("session_ack", err)
            return
        with self._lock:
            self._sent_at.pop(ack.event_id, None)
            if self._held.pop(ack.event_id, None) is not None:
                return
            try:
                self._db.execute("DELETE FROM session_events WHERE event_id = ?", (ack.event_id,))
            except sqlite3.Error as err:
                self._refused(err)
                self._acked_on_file.add(ack.event_id)

    def close(self) -> None:
        """Stop hearing acknowledgements and close the file; every pending event stays in it."""
        self._acks.undeclare()
        with self._lock:
            self._db.close()
