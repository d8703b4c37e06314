"""A station's durable outbox: a trial result is on disk before it is on the bus.

Results stay pending (SQLite, WAL, synchronous=FULL) until the history service acknowledges
them, and are resent until then, across restarts of the station (docs/architecture.md §3).
Acknowledged results are kept, so a command that names a trial this station already ran is
answered with its result instead of running the patient through it again.

Nothing here follows the wall clock (a host's clock may jump): results come back in the order
they were filed, resends are timed on the monotonic clock, and the station's sequence number
(`next_seq`, the order of its trials in the history) is kept in the file, across restarts.

Safety events go the same way (table `safety_events`, keyed by event id), so each is resent
until the history acknowledges it (`SafetyAck`), like a result. A file that is not a sound
SQLite database is refused at open with `OutboxError` naming it: a station must not run
trials it cannot file.

A write the disk refuses later (full, read-only, an I/O error) loses nothing either: the
result or event is kept in memory, sent and resent as usual, and written to the file by
`flush()` once the disk takes it again; `fault` says what the disk said meanwhile. What it
holds is also written twice more: to RAM (`gym_core.outbox_spill`: `/dev/shm`, 0600 files in a
folder of the station's user), which outlives a crash of the station, and to the disk reserve
(`gym_core.outbox_reserve`: room the outbox set aside on its own disk while it had room),
which outlives a power cut or a reboot too. The next start takes both back, into the file if
the disk has room by then, else into memory again. Only a disk that refuses even its reserve
(a copy-on-write filesystem, a dead disk) or held items beyond the reserve's size leave RAM as
the only copy.
"""

from __future__ import annotations

import logging
import math
import sqlite3
import threading
import time
from pathlib import Path

from .clocks import wall_now
from .errors import GymError
from .outbox_reserve import DEFAULT_RESERVE_BYTES, OutboxReserve, merge_held
from .outbox_spill import OutboxSpill

__all__ = ["Outbox", "OutboxError"]

log = logging.getLogger(__name__)


class OutboxError(GymError, RuntimeError):
    """The station's outbox file cannot be used; the message names the file."""


def _check_readable(path: Path) -> None:
    """Open `path` once and run `PRAGMA quick_check`, or raise `OutboxError` naming it."""
    try:
        db = sqlite3.connect(path, isolation_level=None)
        try:
            found = [row[0] for row in db.execute("PRAGMA quick_check").fetchall()]
        finally:
            db.close()
    except sqlite3.Error as err:
        found = [str(err)]
    if found != ["ok"]:
        raise OutboxError(
            f"station outbox {path} is unreadable ({'; '.join(found[:3])}): move it aside "
            "for a person to recover its unacknowledged results, then restart the station"
        )


class Outbox:
    """Trial results and safety events of one station, keyed by their ids."""

    def __init__(
        self,
        path: str | Path,
        *,
        spill_folder: Path | None = None,
        reserve_bytes: int = DEFAULT_RESERVE_BYTES,
    ) -> None:
        """`spill_folder`: where held items go in RAM (default `OutboxSpill.for_outbox`);
        `reserve_bytes`: the disk reserve's size when it is made (0: no reserve)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _check_readable(self.path)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS results ("
            " trial_id TEXT PRIMARY KEY, payload BLOB NOT NULL, queued_at REAL NOT NULL,"
            " acknowledged INTEGER NOT NULL DEFAULT 0)"
        )
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS station_seq ("
            " id INTEGER PRIMARY KEY CHECK (id = 0), next INTEGER NOT NULL)"
        )
        self._db.execute("INSERT OR IGNORE INTO station_seq VALUES (0, 0)")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS safety_events ("
            " event_id TEXT PRIMARY KEY, payload BLOB NOT NULL,"
            " acknowledged INTEGER NOT NULL DEFAULT 0)"
        )
        (self._next_seq,) = self._db.execute("SELECT next FROM station_seq").fetchone()
        self._lock = threading.Lock()
        # When (monotonic) each result / event was last sent by this process; one filed by an
        # earlier run is due at once.
        self._sent_at: dict[str, float] = {}
        self._event_sent_at: dict[str, float] = {}
        # What the disk refused, in filing order, until `flush()` writes it: results as
        # [payload, queued_at, acknowledged], events as [payload, acknowledged].
        self._unsaved: dict[str, list] = {}
        self._unsaved_events: dict[str, list] = {}
        self._seq_unsaved = False
        #: The last storage error, "" while the disk takes every write.
        self.fault = ""
        self._spill = (
            OutboxSpill(spill_folder) if spill_folder else OutboxSpill.for_outbox(self.path)
        )
        self._reserve = OutboxReserve(
            self.path.with_suffix(".reserve") if reserve_bytes else None, size_bytes=reserve_bytes
        )
        self._take_back_held()

    def _hold(
        self, table: str, key: str, payload: bytes = b"", **fields: float | int | bool
    ) -> None:
        """Keep a copy of one held item in RAM and on the disk reserve."""
        self._spill.hold(table, key, payload, **fields)
        self._reserve.hold(table, key, payload, **fields)

    def _take_back_held(self) -> None:
        """What an earlier run held when it ended: into the file, or held again."""
        records = merge_held(self._reserve.load(), self._spill.load())
        if not records:
            return
        for r in records:
            if r.table == "results":
                self._unsaved.setdefault(r.key, [r.payload, r.queued_at, r.acknowledged])
            elif r.table == "safety_events":
                self._unsaved_events.setdefault(r.key, [r.payload, r.acknowledged])
            else:
                self._next_seq = max(self._next_seq, r.next_seq)
                self._seq_unsaved = True
        log.warning(
            "station outbox %s: %d results and %d events an earlier run held in memory, taken "
            "back from %s and %s", self.path, len(self._unsaved), len(self._unsaved_events),
            self._spill.folder, self._reserve.path,
        )  # fmt: skip
        self.flush()

    def _refused(self, err: sqlite3.Error) -> None:
        if not self.fault:
            log.error("station outbox %s refused a write (%s): holding in memory", self.path, err)
        self.fault = f"{type(err).__name__}: {err}"

    def next_seq(self) -> int:
        """The station's next result sequence number (0, 1, 2, ...), durably taken while the
        disk allows."""
        with self._lock:
            seq = self._next_seq
            self._next_seq += 1
            try:
                self._db.execute("UPDATE station_seq SET next = ? WHERE id = 0", (self._next_seq,))
            except sqlite3.Error as err:
                self._refused(err)
                self._seq_unsaved = True
                self._hold("station_seq", "next", next_seq=self._next_seq)
        return seq

    def put(self, trial_id: str, payload: bytes) -> None:
        """Queue a result durably (the same trial id twice keeps the first); the caller
        sends it now, so its first resend is due a period from now."""
        queued_at = wall_now().timestamp()  # for people: nothing orders by it
        with self._lock:
            self._sent_at.setdefault(trial_id, time.monotonic())
            if trial_id in self._unsaved:
                return
            try:
                self._db.execute(
                    "INSERT OR IGNORE INTO results VALUES (?, ?, ?, 0)",
                    (trial_id, payload, queued_at),
                )
            except sqlite3.Error as err:
                self._refused(err)
                self._unsaved[trial_id] = [payload, queued_at, False]
                self._hold("results", trial_id, payload, queued_at=queued_at)

    def acknowledge(self, trial_id: str) -> bool:
        """Mark a result as stored by the history; False if it was not pending."""
        with self._lock:
            held = self._unsaved.get(trial_id)
            if held is not None:
                was_pending, held[2] = not held[2], True
                self._hold("results", trial_id, held[0], queued_at=held[1], acknowledged=True)
                return was_pending
            return self._write(
                "UPDATE results SET acknowledged = 1 WHERE trial_id = ? AND acknowledged = 0",
                (trial_id,),
            )

    def _write(self, sql: str, args: tuple) -> bool:
        # An acknowledgement the disk refuses is lost harmlessly: the result is resent, and the
        # history acknowledges its duplicate again.
        try:
            return self._db.execute(sql, args).rowcount > 0
        except sqlite3.Error as err:
            self._refused(err)
            return False

    def _rows(self, sql: str) -> list[tuple]:
        try:
            return self._db.execute(sql).fetchall()
        except sqlite3.Error as err:
            self._refused(err)
            return []

    def pending(self, *, older_than_s: float = 0.0) -> list[tuple[str, bytes]]:
        """Unacknowledged results not sent in the last `older_than_s` (monotonic), in the order
        they were filed."""
        with self._lock:
            rows = self._rows(
                "SELECT trial_id, payload FROM results WHERE acknowledged = 0 ORDER BY rowid"
            )
            rows += [(t, held[0]) for t, held in self._unsaved.items() if not held[2]]
            due_before = time.monotonic() - older_than_s
            return [r for r in rows if self._sent_at.get(r[0], -math.inf) <= due_before]

    def resend_due(self, period_s: float) -> list[tuple[str, bytes]]:
        """The results to send again now (none sent in the last `period_s`); marks them sent."""
        due = self.pending(older_than_s=period_s)
        now = time.monotonic()
        with self._lock:
            self._sent_at.update((trial_id, now) for trial_id, _payload in due)
        return due

    def put_event(self, event_id: str, payload: bytes) -> None:
        """Queue a safety event durably; the caller sends it now (first resend a period on)."""
        with self._lock:
            self._event_sent_at.setdefault(event_id, time.monotonic())
            if event_id in self._unsaved_events:
                return
            try:
                self._db.execute(
                    "INSERT OR IGNORE INTO safety_events VALUES (?, ?, 0)", (event_id, payload)
                )
            except sqlite3.Error as err:
                self._refused(err)
                self._unsaved_events[event_id] = [payload, False]
                self._hold("safety_events", event_id, payload)

    def acknowledge_event(self, event_id: str) -> bool:
        """Mark a safety event as stored by the history; False if it was not pending."""
        with self._lock:
            held = self._unsaved_events.get(event_id)
            if held is not None:
                was_pending, held[1] = not held[1], True
                self._hold("safety_events", event_id, held[0], acknowledged=True)
                return was_pending
            return self._write(
                "UPDATE safety_events SET acknowledged = 1 WHERE event_id = ? AND acknowledged = 0",
                (event_id,),
            )

    def events_due(self, period_s: float) -> list[tuple[str, bytes]]:
        """Unacknowledged safety events not sent in the last `period_s`, in the order they
        were filed; marks them sent now."""
        now = time.monotonic()
        with self._lock:
            rows = self._rows(
                "SELECT event_id, payload FROM safety_events WHERE acknowledged = 0 ORDER BY rowid"
            )
            rows += [(e, held[0]) for e, held in self._unsaved_events.items() if not held[1]]
            due = [r for r in rows if self._event_sent_at.get(r[0], -math.inf) <= now - period_s]
            self._event_sent_at.update((event_id, now) for event_id, _payload in due)
        return due

    def pending_events(self) -> int:
        """How many safety events still wait for an acknowledgement."""
        with self._lock:
            rows = self._rows("SELECT COUNT(*) FROM safety_events WHERE acknowledged = 0")
            held = sum(not h[1] for h in self._unsaved_events.values())
            return (rows[0][0] if rows else 0) + held

    def result(self, trial_id: str) -> bytes | None:
        """The result this station filed for `trial_id`, acknowledged or not."""
        with self._lock:
            if (held := self._unsaved.get(trial_id)) is not None:
                return held[0]
            try:
                row = self._db.execute(
                    "SELECT payload FROM results WHERE trial_id = ?", (trial_id,)
                ).fetchone()
            except sqlite3.Error as err:
                self._refused(err)
                return None
        return row[0] if row else None

    def flush(self) -> bool:
        """Write what the disk refused before, in filing order; True once nothing is held."""
        with self._lock:
            if not (self._unsaved or self._unsaved_events or self._seq_unsaved):
                return True
            try:
                with self._db:  # one transaction: all of it reaches the file, or none
                    self._db.execute("BEGIN IMMEDIATE")
                    self._db.executemany(
                        "INSERT OR IGNORE INTO results VALUES (?, ?, ?, ?)",
                        [(t, p, q, int(a)) for t, (p, q, a) in self._unsaved.items()],
                    )
                    self._db.executemany(
                        "INSERT OR IGNORE INTO safety_events VALUES (?, ?, ?)",
                        [(e, p, int(a)) for e, (p, a) in self._unsaved_events.items()],
                    )
                    self._db.execute(
                        "UPDATE station_seq SET next = max(next, ?) WHERE id = 0",
                        (self._next_seq,),
                    )
            except sqlite3.Error as err:
                self._refused(err)
                return False
            log.warning(
                "station outbox %s writable again: %d results and %d events written",
                self.path, len(self._unsaved), len(self._unsaved_events),
            )  # fmt: skip
            self._unsaved.clear()
            self._unsaved_events.clear()
            self._spill.clear()
            self._reserve.clear()
            self._seq_unsaved, self.fault = False, ""
            return True

    def __len__(self) -> int:
        """How many results still wait for an acknowledgement."""
        with self._lock:
            rows = self._rows("SELECT COUNT(*) FROM results WHERE acknowledged = 0")
            return (rows[0][0] if rows else 0) + sum(not h[2] for h in self._unsaved.values())

    def close(self) -> None:
        """Close the file; every result stays in it (a last try for what the disk refused)."""
        self.flush()
        with self._lock:
            self._db.close()
            self._reserve.close()
