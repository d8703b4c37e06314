"""The history store is idempotent by trial id, keeps conflicting copies apart, and keeps learned
state from completed trials."""

from __future__ import annotations

import sqlite3

import pytest

from gym_core.errors import HistoryError
from gym_core.history import HistoryStore
from protocols import Assessment, PatientRecord, SafetyEvent
from tests.factories import commanded_trial, trial_result


def _result(trial_id: str, *, status: str = "completed", state: dict | None = None, **kw):
    # ended_at follows the id's last digit, so the store's ordering can be checked.
    return trial_result(
        trial_id,
        status=status,
        success=status == "completed",
        learned_state=state or {},
        started_at=f"2026-01-01T00:00:0{trial_id[-1]}+00:00",
        ended_at=f"2026-01-01T00:01:0{trial_id[-1]}+00:00",
        **kw,
    )


def test_a_trial_is_stored_once_however_often_it_arrives(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        assert store.store_trial(_result("t1")) == "stored"
        assert store.store_trial(_result("t1")) == "duplicate"
        assert [t.trial_id for t in store.trials("p1")] == ["t1"]
        assert store.conflicts("p1") == []


def test_a_copy_with_other_content_is_a_conflict_kept_apart_across_reopening(tmp_path):
    path = tmp_path / "h.sqlite"
    first, other = _result("t1", state={"k": [1.0]}), _result("t1", state={"k": [7.0]})
    with HistoryStore(path) as store:
        assert store.store_trial(first) == "stored"
        assert store.store_trial(other) == "conflict"
        assert store.store_trial(other) == "conflict"
        assert store.store_trial(first) == "duplicate"
    with HistoryStore(path) as store:
        history = store.history("p1")
        assert history.trials == (first,) and history.conflicts == (other,)
        # The conflicting copy moves nothing: the learned state is the stored trial's.
        assert history.learned_state == {"theradrive": {"k": [1.0]}}
        assert store.history("p1", session_id="s2").conflicts == ()


def test_the_same_content_spelt_otherwise_is_a_duplicate(tmp_path):
    # Two dicts with the same items in another order are the same result.
    one = _result("t1", metrics={"a": 1.0, "b": 2.0})
    two = _result("t1", metrics={"b": 2.0, "a": 1.0})
    with HistoryStore(tmp_path / "h.sqlite") as store:
        assert store.store_trial(one) == "stored"
        assert store.store_trial(two) == "duplicate"


def test_commanded_trials_are_durable_and_the_first_word_stands(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryStore(path) as store:
        assert store.commanded("t1") is None
        assert store.record_commanded(commanded_trial("t1")).station_id == "td1"
        assert store.record_commanded(commanded_trial("t1", station_id="td2")).station_id == "td1"
    with HistoryStore(path) as store:
        assert store.commanded("t1") == commanded_trial("t1")
        # Each announcement is numbered, one counter for the clinic, across restarts: a trial
        # announced again (its station did not take it) is placed where it then ran.
        assert store.record_commanded(commanded_trial("t2")).order_seq == 3
        assert store.record_commanded(commanded_trial("t1")).order_seq == 4
        assert [store.was_numbered("t1", n) for n in (1, 2, 3, 4)] == [True, True, False, True]


def test_trials_come_back_in_the_order_they_ended_and_filter_by_session(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        for tid in ("t3", "t1", "t2"):
            store.store_trial(_result(tid, session_id="s2" if tid == "t2" else "s1"))
        assert [t.trial_id for t in store.trials("p1")] == ["t1", "t2", "t3"]
        assert [t.trial_id for t in store.trials("p1", session_id="s1")] == ["t1", "t3"]


def test_learned_state_moves_only_with_completed_trials(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        store.store_trial(_result("t1", state={"k": [1.0]}))
        store.store_trial(_result("t2", status="aborted", state={"k": [9.0]}, abort_reason="x"))
        assert store.learned_state("p1") == {"theradrive": {"k": [1.0]}}
        store.store_trial(_result("t3", state={"k": [2.0]}))
        assert store.learned_state("p1") == {"theradrive": {"k": [2.0]}}


def test_everything_survives_closing_and_reopening_the_file(tmp_path):
    path = tmp_path / "h.sqlite"
    with HistoryStore(path) as store:
        store.put_patient(PatientRecord(patient_id="p1", fugl_meyer=29))
        store.store_trial(_result("t1", state={"k": [1.0]}))
        store.record_safety_event(SafetyEvent(station_id="td1", reason="estop", at="now"))
    with HistoryStore(path) as store:
        history = store.history("p1")
        assert history.patient is not None and history.patient.fugl_meyer == 29
        assert [t.trial_id for t in history.trials] == ["t1"]
        assert history.learned_state == {"theradrive": {"k": [1.0]}}
        assert [e.reason for e in store.safety_events()] == ["estop"]
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_an_unknown_patient_has_an_empty_history(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        history = store.history("nobody")
        assert history.patient is None and history.trials == () and history.learned_state == {}


def test_assessments_form_a_series_and_the_latest_is_the_current_score(tmp_path):
    with HistoryStore(tmp_path / "h.sqlite") as store:
        store.put_patient(PatientRecord(patient_id="p1", fugl_meyer=20))
        store.record_assessment(Assessment(patient_id="p1", score=22, at="2026-01-01"))
        store.record_assessment(Assessment(patient_id="p1", score=31, at="2026-02-01"))
        history = store.history("p1")
        assert [a.score for a in history.assessments] == [22, 31]
        assert history.patient is not None and history.patient.fugl_meyer == 31
        with pytest.raises(HistoryError, match="no patient"):
            store.record_assessment(Assessment(patient_id="ghost", score=10, at="x"))
        assert store.assessments("ghost") == []
