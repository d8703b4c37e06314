"""Opening the history database: integrity check, versioned schema, migrations.

The schema version lives in `PRAGMA user_version`. Releases before versioning left it at 0
with the tables of `_SCHEMA_V0`; each entry of `_MIGRATIONS` takes a database one version up,
in one transaction, so a database from any older release opens at the latest version, and a
database written by a newer release (a version this one does not know) is refused.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from .errors import HistoryError

__all__ = ["SCHEMA_VERSION", "is_storage_fault", "open_history_db"]

_SCHEMA_V0 = """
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
CREATE TABLE IF NOT EXISTS trial_conflicts (
    seq        INTEGER PRIMARY KEY AUTOINCREMENT,
    trial_id   TEXT NOT NULL,
    session_id TEXT NOT NULL,
    patient_id TEXT NOT NULL,
    result     TEXT NOT NULL,
    UNIQUE (trial_id, result)
);
CREATE TABLE IF NOT EXISTS commanded_trials (
    trial_id   TEXT PRIMARY KEY,
    station_id TEXT NOT NULL,
    patient_id TEXT NOT NULL,
    record     TEXT NOT NULL
);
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
CREATE TABLE IF NOT EXISTS estop_commands (
    seq      INTEGER PRIMARY KEY AUTOINCREMENT,
    estop_id TEXT NOT NULL,
    engaged  INTEGER NOT NULL,
    by       TEXT NOT NULL,
    at       TEXT NOT NULL,
    reason   TEXT NOT NULL,
    UNIQUE (estop_id, engaged)
)
"""

#: Statements that take a database from version `n` (the key) to `n + 1`.
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    # 0 -> 1: safety events are resent until acknowledged, so they are stored once by id
    # (events of older releases have no id: NULLs are distinct in a unique index).
    0: (
        *_SCHEMA_V0.split(";"),
        "ALTER TABLE safety_events ADD COLUMN event_id TEXT",
        "CREATE UNIQUE INDEX safety_events_by_id ON safety_events (event_id)",
    ),
    # 1 -> 2: session events too are resent until acknowledged (`SessionAck`).
    1: (
        "ALTER TABLE session_events ADD COLUMN event_id TEXT",
        "CREATE UNIQUE INDEX session_events_by_id ON session_events (event_id)",
    ),
    # 2 -> 3: a history is read in trial order a page at a time (`gym_core.history_order`),
    # from an index of every column the order and its filters need, so that no result is read
    # to place a trial. A row whose result is not JSON any more gets a blank station: it keeps
    # a place, and is reported as damaged where it is read.
    2: (
        "ALTER TABLE trials ADD COLUMN station_id TEXT NOT NULL DEFAULT ''",
        "ALTER TABLE trials ADD COLUMN run_seq INTEGER NOT NULL DEFAULT -1",
        "UPDATE trials SET station_id = coalesce(json_extract(result, '$.station_id'), ''), "
        "run_seq = coalesce(json_extract(result, '$.station_seq'), -1) WHERE json_valid(result)",
        "DROP INDEX trials_by_patient",
        "CREATE INDEX trials_in_order ON trials (patient_id, station_id, run_seq, ended_at, "
        "trial_id, session_id, device_kind, status)",
    ),
    # 3 -> 4: trials of different stations are placed by the history's number for the
    # command the station ran, on no clock (`trial_order.order_key`, the `placed_by` column;
    # every announcement of a command gets the next number, `command_numbers`); rows stored
    # before carry none, and keep their place by their end stamp.
    3: (
        "CREATE TABLE command_numbers (order_seq INTEGER PRIMARY KEY AUTOINCREMENT, "
        "trial_id TEXT NOT NULL)",
        "CREATE INDEX command_numbers_by_trial ON command_numbers (trial_id, order_seq)",
        "ALTER TABLE trials ADD COLUMN placed_by TEXT NOT NULL DEFAULT ''",
        "UPDATE trials SET placed_by = ended_at",
        "DROP INDEX trials_in_order",
        "CREATE INDEX trials_in_order ON trials (patient_id, station_id, run_seq, ended_at, "
        "trial_id, session_id, device_kind, status, placed_by)",
    ),
}

#: The schema version this release writes.
SCHEMA_VERSION = max(_MIGRATIONS) + 1

# Primary SQLite result codes after which the connection is reopened (the file may be back).
_REOPEN_CODES = frozenset(
    {
        sqlite3.SQLITE_READONLY,
        sqlite3.SQLITE_IOERR,
        sqlite3.SQLITE_CORRUPT,
        sqlite3.SQLITE_NOTADB,
        sqlite3.SQLITE_CANTOPEN,
    }
)


def is_storage_fault(err: sqlite3.Error) -> bool:
    """Whether a connection that raised `err` should be closed and opened again."""
    code = getattr(err, "sqlite_errorcode", None)
    return code is None or (code & 0xFF) in _REOPEN_CODES


def open_history_db(path: Path, *, busy_timeout_ms: int = 5000) -> sqlite3.Connection:
    """Open, check and migrate the history database at `path`, or raise `HistoryError`."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
    except (OSError, sqlite3.Error) as err:
        raise HistoryError(f"cannot open history database {path}: {err}") from None
    try:
        db.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        _check_integrity(db, path)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        _migrate(db, path)
    except sqlite3.Error as err:
        db.close()
        raise HistoryError(f"cannot open history database {path}: {err}") from None
    except HistoryError:
        db.close()
        raise
    return db


def _check_integrity(db: sqlite3.Connection, path: Path) -> None:
    """`PRAGMA quick_check`: O(N) page and index checks, without cross-checking every row."""
    found = [row[0] for row in db.execute("PRAGMA quick_check").fetchall()]
    if found != ["ok"]:
        raise HistoryError(
            f"history database {path} failed its integrity check (expected 'ok', got "
            f"{'; '.join(found[:3])}{' ...' if len(found) > 3 else ''}): restore it from a "
            "backup; the stations keep every unacknowledged result meanwhile"
        )


def _migrate(db: sqlite3.Connection, path: Path) -> None:
    version = db.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise HistoryError(
            f"history database {path} has schema version {version}, newer than this "
            f"release's {SCHEMA_VERSION}: run the release that wrote it"
        )
    while version < SCHEMA_VERSION:
        db.execute("BEGIN IMMEDIATE")
        try:
            for statement in _MIGRATIONS[version]:
                if statement.strip():
                    db.execute(statement)
            db.execute(f"PRAGMA user_version = {version + 1}")
            db.execute("COMMIT")
        except sqlite3.Error as err:
            db.execute("ROLLBACK")
            raise HistoryError(
                f"cannot migrate history database {path} from schema version {version} to "
                f"{version + 1}: {err}"
            ) from None
        version += 1
