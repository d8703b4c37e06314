"""The outbox keeps results on disk until acknowledged, across restarts."""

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
