"""The dashboard bridge over a real in-process Zenoh bus: what it counts from trial results."""

from __future__ import annotations

import time

import rerun as rr

from dashboard.bridge import DashboardBridge
from protocols import ClinicKeys, encode
from tests.factories import trial_result


def _drain(bridge: DashboardBridge, until, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        bridge.poll()
        time.sleep(0.01)
    time.sleep(0.2)  # and whatever else was on its way
    bridge.poll()


def test_a_resent_trial_result_counts_once_on_the_board_with_its_success(clinic, local_session):
    # A station resends an unacknowledged result (its outbox), and republishes a finished one
    # when a command is repeated: the same trial_id must not count twice.
    recording = rr.RecordingStream("test-bridge")
    kept = recording.memory_recording()  # held: a dropped sink warns and drops the data
    bridge = DashboardBridge(clinic, local_session, recording=recording)
    key = ClinicKeys(clinic.name).station("td1", "trial")
    first, second = trial_result("t1"), trial_result("t2", success=False)
    for result in (first, first, second, first):
        local_session.put(key, encode(result))
    _drain(bridge, lambda: bridge.trials_logged >= 2)
    assert bridge.trials_logged == 2
    assert kept.num_msgs() > 0
    # the board: two trials on td1, one of them a success
    board = bridge.overview_markdown().splitlines()
    assert board[2].startswith("| td1 | theradrive | offline |") and "| 2 |" in board[2]
    assert board[-1] == "| p1 | 2 | tracking | tracking: 1/2 |"
