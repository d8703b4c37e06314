"""The scheduler's own disk full stops no session: a new plan is refused with the reason, an
update of a running one (paused, finished) and every session event are held in memory and
written once the disk takes them. On a real (small) tmpfs, so SQLite meets the kernel's ENOSPC."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from protocols import ClinicKeys, RejectionCounter, SessionAck, SessionEvent, encode
from scheduler.event_outbox import SessionEventOutbox, new_event_id
from scheduler.session_store import SessionStore, StorageError
from tests.unit.test_session_store import one_station_plan
from tests.unit.test_station_disk_full import _fill

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    folder = tmp_path / "scheduler"
    folder.mkdir()
    try:
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
    except subprocess.CalledProcessError as err:
        pytest.skip(f"cannot mount a tmpfs here: {err.stderr.strip()}")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def _until(predicate: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_a_full_disk_refuses_new_plans_and_holds_updates_until_it_takes_them(small_disk) -> None:
    store = SessionStore(small_disk / "sessions.sqlite")
    store.accept(one_station_plan("s1"))
    filler = _fill(small_disk)
    with pytest.raises(StorageError, match=r"disk refused the plan.*full"):
        store.accept(one_station_plan("s2"))
    store.set_paused("s1", True)  # the e-stop paused it: this must outlive a restart
    store.finish("s1", "completed")
    assert "full" in store.fault
    assert not store.retry()
    filler.unlink()
    assert store.retry() and store.fault == ""
    store.close()
    reopened = SessionStore(small_disk / "sessions.sqlite")
    assert [(p.session_id, r, q, o) for p, r, q, o in reopened.every()] == [
        ("s1", False, True, "completed"),
    ]  # fmt: skip
    reopened.close()


def _event(name: str) -> SessionEvent:
    return SessionEvent(
        session_id="s1", patient_id="p1", event=name, at="2026-01-01T00:00:00+00:00",
        event_id=new_event_id(),
    )  # fmt: skip


def test_a_full_disk_holds_session_events_sent_and_resent_until_it_takes_them(
    small_disk, local_session
) -> None:
    keys = ClinicKeys("test")
    heard: list[bytes] = []
    sub = local_session.declare_subscriber(
        keys.session_events, lambda s: heard.append(s.payload.to_bytes())
    )
    path = small_disk / "outbox.sqlite"
    box = SessionEventOutbox(local_session, keys, path, RejectionCounter())
    first, second, third = _event("started"), _event("trial_started"), _event("completed")
    box.publish(first)
    filler = _fill(small_disk)
    box.publish(second)
    box.publish(third)
    assert "full" in box.fault and len(box) == 3
    _until(lambda: len(heard) == 3)
    assert [e.event_id for e in (first, second, third)] == [
        SessionEvent.model_validate_json(p).event_id for p in heard
    ]  # published at once all the same
    assert box.resend_due(period_s=0.0) == 3  # and resent, oldest first
    for event in (first, second):  # acknowledged: one on file, one held
        local_session.put(keys.session_acks, encode(SessionAck(event_id=event.event_id)))
    _until(lambda: len(box) == 1)
    assert len(box) == 1  # the third waits
    heard.clear()
    assert box.resend_due(period_s=0.0) == 1 and "full" in box.fault
    filler.unlink()
    assert box.resend_due(period_s=0.0) == 1 and box.fault == ""
    _until(lambda: len(heard) == 2)
    assert {SessionEvent.model_validate_json(p).event_id for p in heard} == {third.event_id}
    box.close()
    sub.undeclare()
    with sqlite3.connect(path) as db:
        on_file = [row[0] for row in db.execute("SELECT event_id FROM session_events")]
    assert on_file == [third.event_id]
