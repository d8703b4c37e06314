"""Order and resends follow sequence numbers and the monotonic clock, never the wall clock:
a host whose clock jumps keeps its trials in order, its resends on time and its learned state."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest

from gym_core import clocks, outbox
from gym_core.clocks import WallClock, utc_now
from gym_core.history import HistoryStore
from gym_core.outbox import Outbox
from gym_core.trial_order import in_trial_order, is_later
from tests.factories import trial_result


def _at(minute: int) -> str:
    return f"2026-01-01T00:{minute:02d}:00.000000+00:00"


def test_the_wall_clock_is_injected_by_the_environment() -> None:
    clock = WallClock.from_env({"REHAB_GYM_CLOCK_OFFSET_S": "-3600"})
    assert 3599 < time.time() - clock.now().timestamp() < 3601
    jumping = WallClock.from_env(
        {"REHAB_GYM_CLOCK_JUMP_S": "-86400", "REHAB_GYM_CLOCK_JUMP_AFTER_S": "0.05"}
    )
    assert abs(jumping.now().timestamp() - time.time()) < 1
    time.sleep(0.06)
    assert 86399 < time.time() - jumping.now().timestamp() < 86401
    with pytest.raises(ValueError, match="clock injection"):
        WallClock.from_env({"REHAB_GYM_CLOCK_OFFSET_S": "soon"})


def test_every_stamp_is_read_through_the_one_wall_clock(monkeypatch) -> None:
    monkeypatch.setattr(clocks, "_wall", WallClock(offset_s=-7 * 86400))
    from gym_core.runtime import utc_now as runtime_utc_now

    assert runtime_utc_now is utc_now
    assert 7 * 86400 - 1 < time.time() - _timestamp(utc_now()) < 7 * 86400 + 1


def _timestamp(stamp: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(stamp).timestamp()


# -- the outbox -----------------------------------------------------------------------------------


def test_the_station_sequence_is_durable_across_restarts(tmp_path) -> None:
    box = Outbox(tmp_path / "outbox.sqlite")
    assert [box.next_seq() for _ in range(3)] == [0, 1, 2]
    box.close()
    box = Outbox(tmp_path / "outbox.sqlite")
    assert box.next_seq() == 3


def test_resends_are_timed_on_the_monotonic_clock_not_the_wall_clock(tmp_path, monkeypatch):
    box = Outbox(tmp_path / "outbox.sqlite")
    box.put("t1", b"one")
    # The wall clock leaps a day ahead: nothing is due early (it was sent a moment ago)...
    real_time = time.time
    monkeypatch.setattr(time, "time", lambda: real_time() + 86400)
    assert box.resend_due(1.0) == []
    # ... nor held back when it leaps back a day: due a period after the send.
    monkeypatch.setattr(time, "time", lambda: real_time() - 86400)
    real_monotonic = time.monotonic
    monkeypatch.setattr(outbox.time, "monotonic", lambda: real_monotonic() + 1.5)
    assert box.resend_due(1.0) == [("t1", b"one")]
    assert box.resend_due(1.0) == []  # sent again just now


def test_pending_results_come_back_in_the_order_filed_whatever_the_wall_clock(
    tmp_path, monkeypatch
) -> None:
    box = Outbox(tmp_path / "outbox.sqlite")
    monkeypatch.setattr(clocks, "_wall", WallClock(offset_s=3600))
    box.put("t1", b"one")
    monkeypatch.setattr(clocks, "_wall", WallClock(offset_s=-3600))  # the clock stepped back
    box.put("t2", b"two")
    box.close()
    assert Outbox(tmp_path / "outbox.sqlite").pending() == [("t1", b"one"), ("t2", b"two")]


# -- the order of trials --------------------------------------------------------------------------


def test_a_stations_trials_keep_their_sequence_when_its_clock_jumps_back() -> None:
    trials = [
        trial_result("a0", station_id="a", station_seq=0, ended_at=_at(10)),
        trial_result("a1", station_id="a", station_seq=1, ended_at=_at(1)),  # clock jumped back
        trial_result("a2", station_id="a", station_seq=2, ended_at=_at(2)),
        trial_result("b0", station_id="b", station_seq=7, ended_at=_at(5)),
        trial_result("old", station_id="a", ended_at=_at(0)),  # filed before sequence numbers
    ]
    ordered = [t.trial_id for t in in_trial_order(reversed(trials))]
    # Station a's own order is its sequence; b's trial falls between by `ended_at`.
    assert ordered == ["old", "b0", "a0", "a1", "a2"]
    assert is_later(trials[1], trials[0]) and not is_later(trials[0], trials[1])
    assert is_later(trials[0], None)


def test_trials_of_different_stations_follow_the_history_s_command_numbers_not_clocks() -> None:
    # Station a's clock is an hour behind; b's is right. Their commands were numbered 3, 4, 5, 6
    # as the history recorded them: that is the order, whatever the stamps say.
    trials = [
        trial_result("b3", station_id="b", station_seq=0, order_seq=3, ended_at=_at(3)),
        trial_result("a4", station_id="a", station_seq=0, order_seq=4, ended_at=_at(0)),
        trial_result("b5", station_id="b", station_seq=1, order_seq=5, ended_at=_at(5)),
        trial_result("a6", station_id="a", station_seq=1, order_seq=6, ended_at=_at(1)),
        trial_result("old", station_id="b", ended_at=_at(59)),  # before the numbers: first
    ]
    ordered = [t.trial_id for t in in_trial_order(reversed(trials))]
    assert ordered == ["old", "b3", "a4", "b5", "a6"]
    assert is_later(trials[3], trials[2]) and not is_later(trials[2], trials[3])  # a6 after b5
    assert is_later(trials[1], trials[4])  # a numbered trial after an unnumbered one
    with HistoryStore(Path(tempfile.mkdtemp()) / "h.sqlite") as store:
        for trial in trials:
            store.store_trial(trial)
        assert [t.trial_id for t in store.trials("p1")] == ordered
        assert store.history("p1").trials == tuple(in_trial_order(trials))


def test_the_history_serves_a_station_s_trials_in_sequence_order(tmp_path) -> None:
    with HistoryStore(tmp_path / "h.sqlite") as store:
        store.store_trial(trial_result("t0", trial_index=0, station_seq=0, ended_at=_at(30)))
        store.store_trial(trial_result("t1", trial_index=1, station_seq=1, ended_at=_at(2)))
        store.store_trial(trial_result("t2", trial_index=2, station_seq=2, ended_at=_at(3)))
        assert [t.trial_id for t in store.trials("p1")] == ["t0", "t1", "t2"]
        assert [t.trial_id for t in store.trials("p1", session_id="s1")] == ["t0", "t1", "t2"]


def test_a_late_older_result_never_overwrites_the_learned_state(tmp_path) -> None:
    newer = trial_result("t1", station_seq=1, learned_state={"k": [2.0]}, ended_at=_at(0))
    older = trial_result("t0", station_seq=0, learned_state={"k": [1.0]}, ended_at=_at(9))
    with HistoryStore(tmp_path / "h.sqlite") as store:
        store.store_trial(newer)
        store.store_trial(older)  # resent late from an outbox
        assert store.learned_state("p1") == {"theradrive": {"k": [2.0]}}
        store.store_trial(trial_result("t2", station_seq=2, learned_state={"k": [3.0]}))
        assert store.learned_state("p1") == {"theradrive": {"k": [3.0]}}
