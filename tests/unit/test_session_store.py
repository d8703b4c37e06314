"""The scheduler's record of the sessions it took: running ones resume, done ones say how they
ended (`session list`), and a file of an older release opens."""

from __future__ import annotations

import sqlite3

from protocols import SessionPlan
from scheduler.session_store import SessionStore


def one_station_plan(session_id: str) -> SessionPlan:
    """A two-trial plan on station td1 (test_scheduler_disk_full.py uses it too)."""
    return SessionPlan(
        session_id=session_id, patient_id="p01", station_id="td1", task="theradrive/tracking",
        mode="position_adaptive", trials=2, trial_duration_s=5.0,
    )  # fmt: skip


def test_done_sessions_keep_their_outcome_and_only_running_ones_resume(tmp_path) -> None:
    store = SessionStore(tmp_path / "sessions.sqlite")
    store.accept(one_station_plan("s1"))
    store.accept(one_station_plan("s2"))
    store.set_paused("s2", True)
    store.finish("s1", "abandoned: aborted by a coordinator")
    assert [(p.session_id, paused) for p, paused in store.running()] == [("s2", True)]
    assert [(p.session_id, r, q, o) for p, r, q, o in store.every()] == [
        ("s1", False, False, "abandoned: aborted by a coordinator"),
        ("s2", True, True, ""),
    ]
    store.close()


def test_a_file_from_before_session_list_opens_and_lists(tmp_path) -> None:
    path = tmp_path / "sessions.sqlite"
    db = sqlite3.connect(path)
    db.execute(
        "CREATE TABLE sessions (session_id TEXT PRIMARY KEY, plan TEXT NOT NULL,"
        " running INTEGER NOT NULL, paused INTEGER NOT NULL DEFAULT 0)"
    )
    db.execute(
        "INSERT INTO sessions VALUES (?, ?, 0, 0)",
        ("old", one_station_plan("old").model_dump_json()),
    )
    db.commit()
    db.close()
    store = SessionStore(path)
    store.accept(one_station_plan("new"))
    assert [(p.session_id, o) for p, _r, _q, o in store.every()] == [("old", ""), ("new", "")]
    store.close()
