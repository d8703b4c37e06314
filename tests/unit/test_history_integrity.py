"""The history store commits only records it can read back, serves a damaged history minus
its damaged rows, checks its file at open, versions its schema, and reopens after a fault."""

from __future__ import annotations

import sqlite3

import pytest

from gym_core import history as history_module
from gym_core.errors import HistoryError
from gym_core.history import HistoryStore, UnreadableRecordError
from gym_core.history_schema import _MIGRATIONS, _SCHEMA_V0, SCHEMA_VERSION
from gym_core.trial_order import in_trial_order
from protocols import Assessment, PatientRecord, SafetyEvent, SessionEvent
from tests.factories import trial_result


def _version(path) -> int:  # type: ignore[no-untyped-def]
    db = sqlite3.connect(path)
    try:
        return db.execute("PRAGMA user_version").fetchone()[0]
    finally:
        db.close()


def test_a_result_with_a_nan_is_refused_before_the_commit_and_the_history_stays_readable(
    tmp_path,
):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        store.store_trial(trial_result("t1"))
        with pytest.raises(UnreadableRecordError, match=r"trial t2 would not read back: metrics"):
            store.store_trial(trial_result("t2", metrics={"rms_error_rad": float("nan")}))
        assert [t.trial_id for t in store.trials("p1")] == ["t1"]
        assert store.history("p1").damaged == ()


def test_every_kind_of_record_is_round_tripped_before_it_is_stored(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        with pytest.raises(UnreadableRecordError, match="safety event"):
            store.record_safety_event(
                SafetyEvent(station_id="td1", reason="x", at="t", safe_after_s=float("inf"))
            )
        with pytest.raises(UnreadableRecordError, match="patient p1"):
            store.put_patient(PatientRecord(patient_id="p1", simulation={"k": float("nan")}))
        assert store.safety_events() == [] and store.patients() == []


def test_a_damaged_history_is_served_minus_its_damaged_rows_each_named_with_its_reason(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryStore(path) as store:
        store.put_patient(PatientRecord(patient_id="p1", fugl_meyer=30))
        for trial_id in ("t1", "t2", "t3"):
            store.store_trial(trial_result(trial_id, learned_state={"k": [1.0]}))
        store.record_assessment(Assessment(patient_id="p1", score=31, at="2026-01-01"))
    # What an older release let through: a NaN metric stored as null, and a garbled state.
    db = sqlite3.connect(path)
    db.execute(
        "UPDATE trials SET result = json_set(result, '$.metrics.rms_error_rad', json('null')) "
        "WHERE trial_id = 't2'"
    )
    db.execute("UPDATE learned_state SET state = '{not json'")
    db.commit()
    db.close()
    with HistoryStore(path) as store:
        history = store.history("p1")
        assert [t.trial_id for t in history.trials] == ["t1", "t3"]
        assert history.patient is not None and history.patient.fugl_meyer == 31
        assert len(history.assessments) == 1
        # The newest readable completed trial's state stands in for the garbled row.
        assert history.learned_state == {"theradrive": {"k": [1.0]}}
        assert len(history.damaged) == 2, history.damaged
        assert history.damaged[0].startswith("trials t2: metrics.rms_error_rad: ")
        assert history.damaged[1].startswith("learned_state p1/theradrive: not JSON")
        assert [t.trial_id for t in store.trials("p1")] == ["t1", "t3"]


def test_a_fresh_database_is_at_the_latest_schema_version(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite"):
        pass
    assert _version(tmp_path / "h.sqlite") == SCHEMA_VERSION == 4


def test_a_database_of_the_release_before_versioning_is_migrated_with_its_data(tmp_path):
    path = tmp_path / "h.sqlite"
    db = sqlite3.connect(path)
    db.executescript(_SCHEMA_V0)
    old = SafetyEvent(station_id="td1", reason="torque_cap", at="2025-01-01T00:00:00+00:00")
    db.execute("INSERT INTO safety_events (station_id, event) VALUES ('td1', ?)", (
        old.model_dump_json(),
    ))  # fmt: skip
    db.commit()
    db.close()
    assert _version(path) == 0
    with HistoryStore(path) as store:
        assert store.safety_events() == [old]
        new = SafetyEvent(station_id="td1", reason="estop", at="t", event_id="td1-e1")
        assert store.record_safety_event(new) is True
        assert store.record_safety_event(new) is False  # a resend: stored once
        assert store.safety_events() == [old, new]
    assert _version(path) == SCHEMA_VERSION


def test_session_events_of_a_version_1_database_are_kept_and_new_ones_stored_once(tmp_path):
    path = tmp_path / "h.sqlite"
    db = sqlite3.connect(path)
    db.executescript(_SCHEMA_V0)
    db.execute("ALTER TABLE safety_events ADD COLUMN event_id TEXT")
    db.execute("PRAGMA user_version = 1")
    old = SessionEvent(session_id="s1", patient_id="p1", event="started", at="t0")
    db.execute("INSERT INTO session_events (session_id, patient_id, event) VALUES (?, ?, ?)",
               ("s1", "p1", old.model_dump_json()))  # fmt: skip
    db.commit()
    db.close()
    with HistoryStore(path) as store:
        new = old.model_copy(update={"event": "completed", "event_id": "ev1"})
        assert store.record_session_event(new) is True
        assert store.record_session_event(new) is False  # the scheduler's resend: stored once
        older = old.model_copy(update={"at": "t1"})  # no id (an older scheduler): each kept
        assert store.record_session_event(older) is True
    assert _version(path) == SCHEMA_VERSION
    with sqlite3.connect(path) as db:
        rows = db.execute("SELECT event_id, event FROM session_events ORDER BY seq").fetchall()
    assert [(i, SessionEvent.model_validate_json(e).event) for i, e in rows] == [
        (None, "started"), ("ev1", "completed"), (None, "started"),
    ]  # fmt: skip


def test_trials_of_a_version_2_database_keep_their_order_once_migrated(tmp_path):
    path = tmp_path / "h.sqlite"
    db = sqlite3.connect(path)
    for version in (0, 1):
        for statement in _MIGRATIONS[version]:
            db.execute(statement)
    db.execute("PRAGMA user_version = 2")
    # td2's clock jumped back: its second trial ended "before" its first, and before td1's
    # (whose first result has no sequence number, from a release before them).
    trials = [
        trial_result("a1", station_id="td1", station_seq=1, ended_at="2026-01-01T00:02:00Z"),
        trial_result("b1", station_id="td2", station_seq=1, ended_at="2026-01-01T00:03:00Z"),
        trial_result("b2", station_id="td2", station_seq=2, ended_at="2026-01-01T00:00:00Z"),
        trial_result("old", station_id="td1", ended_at="2026-01-01T00:05:00Z"),
        trial_result("bad", station_id="td1", station_seq=2, ended_at="2026-01-01T00:04:00Z"),
    ]
    for t in trials:
        content = "{not json" if t.trial_id == "bad" else t.model_dump_json()
        db.execute("INSERT INTO trials VALUES (?, ?, ?, ?, ?, ?, ?)", (t.trial_id, t.session_id,
                   t.patient_id, t.device_kind, t.status, t.ended_at, content))  # fmt: skip
    db.commit()
    db.close()
    with HistoryStore(path) as store:
        history = store.history("p1")
        assert [t.trial_id for t in history.trials] == ["b1", "b2", "old", "a1"]
        assert history.trials == tuple(in_trial_order(trials[:4]))
        assert len(history.damaged) == 1 and history.damaged[0].startswith("trials bad: ")
    assert _version(path) == SCHEMA_VERSION


def test_a_database_of_a_newer_release_is_refused_by_name(tmp_path):
    path = tmp_path / "h.sqlite"
    db = sqlite3.connect(path)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.close()
    newer = rf"schema version {SCHEMA_VERSION + 1}, newer than this release's {SCHEMA_VERSION}"
    with pytest.raises(HistoryError, match=newer):
        HistoryStore(path)


def test_a_corrupt_database_fails_its_integrity_check_at_open(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryStore(path) as store:
        for i in range(200):
            store.store_trial(trial_result(f"t{i}", metrics={"x": float(i)}))
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    (root,) = db.execute("SELECT rootpage FROM sqlite_master WHERE name = 'trials_in_order'")
    page_size = db.execute("PRAGMA page_size").fetchone()[0]
    db.close()
    raw = bytearray(path.read_bytes())
    start = (root[0] - 1) * page_size
    raw[start : start + 64] = b"\xff" * 64  # a scribbled b-tree page header (a bad sector)
    path.write_bytes(bytes(raw))
    with pytest.raises(HistoryError, match=r"failed its integrity check|malformed"):
        HistoryStore(path)


def test_a_file_that_is_not_a_database_is_a_history_error_naming_it(tmp_path):
    path = tmp_path / "h.sqlite"
    path.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(HistoryError, match=str(path)):
        HistoryStore(path)


def test_a_tolerant_store_that_cannot_open_retries_and_recovers_by_itself(tmp_path, monkeypatch):
    monkeypatch.setattr(history_module, "_REOPEN_AFTER_S", 0.0)
    path = tmp_path / "h.sqlite"
    path.write_bytes(b"garbage" * 1000)
    store = HistoryStore(path, tolerate_faults=True)
    assert "cannot open history database" in store.fault
    with pytest.raises(HistoryError):
        store.trials("p1")
    path.unlink()  # the coordinator restores it (here: a fresh file)
    assert store.store_trial(trial_result("t1")) == "stored"
    assert store.fault == ""
    store.close()


def test_a_locked_database_is_a_history_error_not_a_crash_and_passes(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryStore(path, busy_timeout_ms=50) as store:
        other = sqlite3.connect(path, isolation_level=None)
        other.execute("BEGIN IMMEDIATE")
        with pytest.raises(HistoryError, match="cannot store trial t1: database is locked"):
            store.store_trial(trial_result("t1"))
        other.execute("ROLLBACK")
        other.close()
        assert store.store_trial(trial_result("t1")) == "stored"
