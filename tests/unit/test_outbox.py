"""The outbox keeps results on disk until acknowledged, across restarts, and remembers them."""

from __future__ import annotations

from gym_core.outbox import Outbox


def test_pending_results_survive_a_restart_until_acknowledged(tmp_path):
    path = tmp_path / "outbox.sqlite"
    box = Outbox(path)
    box.put("t1", b"one")
    box.put("t2", b"two")
    box.put("t1", b"changed")
    box.close()
    box = Outbox(path)
    assert box.pending() == [("t1", b"one"), ("t2", b"two")]
    assert box.acknowledge("t1") is True
    assert box.acknowledge("t1") is False
    assert len(box) == 1
    box.close()
    assert Outbox(path).pending() == [("t2", b"two")]


def test_acknowledged_results_are_still_found_by_trial_id(tmp_path):
    box = Outbox(tmp_path / "outbox.sqlite")
    box.put("t1", b"one")
    box.acknowledge("t1")
    assert box.result("t1") == b"one"
    assert box.result("t9") is None


def test_fresh_results_are_not_yet_due_for_a_resend(tmp_path):
    box = Outbox(tmp_path / "outbox.sqlite")
    box.put("t1", b"one")
    assert box.pending(older_than_s=60.0) == []
    assert box.pending() == [("t1", b"one")]
