"""The outbox's disk reserve: room set aside while the disk had it, so what a full disk makes
the outbox hold survives a power cut. A power cut is a restart that finds no RAM spill and a
file cut anywhere in its last write."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from gym_core.outbox_reserve import OutboxReserve, merge_held
from gym_core.outbox_spill import SpilledRecord

_SIZE = 64 << 10


def _items(reserve: OutboxReserve) -> list[tuple[str, str, bytes, bool]]:
    return [(r.table, r.key, r.payload, r.acknowledged) for r, _boot in reserve.load()]


def test_it_is_made_whole_and_closed_to_others(tmp_path) -> None:
    path = tmp_path / "outbox.reserve"
    OutboxReserve(path, size_bytes=_SIZE).close()
    assert path.stat().st_size == _SIZE
    assert path.stat().st_mode & 0o777 == 0o600
    assert path.stat().st_blocks * 512 >= _SIZE  # allocated now, not when the disk is full
    assert [p.name for p in tmp_path.iterdir()] == ["outbox.reserve"]


def test_held_items_come_back_after_a_restart_in_filing_order_latest_version(tmp_path) -> None:
    path = tmp_path / "outbox.reserve"
    reserve = OutboxReserve(path, size_bytes=_SIZE)
    reserve.hold("results", "t-1", b"one", queued_at=1.0)
    reserve.hold("safety_events", "e-1", b"event")
    reserve.hold("results", "t-1", b"one", queued_at=1.0, acknowledged=True)
    reserve.hold("station_seq", "next", next_seq=7)
    del reserve  # a power cut: nothing closed
    back = OutboxReserve(path, size_bytes=_SIZE)
    assert _items(back) == [
        ("results", "t-1", b"one", True),
        ("safety_events", "e-1", b"event", False),
        ("station_seq", "next", b"", False),
    ]
    assert back.load()[2][0].next_seq == 7
    back.hold("results", "t-2", b"two")  # appended after what came back
    assert [k for _t, k, _p, _a in _items(OutboxReserve(path, size_bytes=_SIZE))] == [
        "t-1", "e-1", "next", "t-2",
    ]  # fmt: skip


def test_cleared_frames_no_longer_count(tmp_path) -> None:
    path = tmp_path / "outbox.reserve"
    reserve = OutboxReserve(path, size_bytes=_SIZE)
    reserve.hold("results", "t-1", b"one" * 100)
    reserve.hold("results", "t-2", b"two" * 100)
    reserve.clear()
    reserve.hold("results", "t-3", b"x")  # overwrites the start of t-1's frame only
    assert [k for _t, k, _p, _a in _items(OutboxReserve(path, size_bytes=_SIZE))] == ["t-3"]
    reserve.clear()
    assert OutboxReserve(path, size_bytes=_SIZE).load() == []


@settings(max_examples=60, deadline=None)
@given(
    payloads=st.lists(st.binary(max_size=300), min_size=1, max_size=8),
    cut=st.floats(min_value=0.0, max_value=1.0),
)
def test_a_write_cut_anywhere_keeps_every_frame_written_before_it(
    tmp_path_factory, payloads: list[bytes], cut: float
) -> None:
    path = tmp_path_factory.mktemp("cut") / "outbox.reserve"
    reserve = OutboxReserve(path, size_bytes=_SIZE)
    ends = []
    for k, payload in enumerate(payloads):
        reserve.hold("results", f"t-{k}", payload)
        ends.append(reserve._end)
    reserve.close()
    # The power fails during the last write: its bytes reach the disk up to `cut` of the way.
    start = ends[-2] if len(ends) > 1 else 4096
    torn_at = start + int(cut * (ends[-1] - start))
    with open(path, "r+b") as f:
        f.seek(torn_at)
        f.write(bytes(ends[-1] - torn_at))
    kept = _items(OutboxReserve(path, size_bytes=_SIZE))
    whole = len(payloads) if torn_at == ends[-1] else len(payloads) - 1
    assert kept == [("results", f"t-{k}", payloads[k], False) for k in range(whole)]


def test_a_torn_header_is_rebuilt_from_the_frames(tmp_path) -> None:
    path = tmp_path / "outbox.reserve"
    reserve = OutboxReserve(path, size_bytes=_SIZE)
    reserve.hold("results", "t-1", b"one")
    reserve.clear()  # generation 2
    reserve.hold("results", "t-2", b"two")
    reserve.close()
    with open(path, "r+b") as f:
        f.write(b"\xff" * 20)
    back = OutboxReserve(path, size_bytes=_SIZE)
    assert [k for _t, k, _p, _a in _items(back)] == ["t-2"]
    back.hold("results", "t-3", b"three")  # the generation the frames said
    assert [k for _t, k, _p, _a in _items(OutboxReserve(path, size_bytes=_SIZE))] == ["t-2", "t-3"]


def test_a_full_reserve_says_so_once_and_keeps_what_it_has(tmp_path, caplog) -> None:
    path = tmp_path / "outbox.reserve"
    reserve = OutboxReserve(path, size_bytes=8192)
    with caplog.at_level(logging.ERROR):
        for k in range(5):
            reserve.hold("results", f"t-{k}", bytes(1000))  # ~1.5 KB a frame
    assert sum("is full" in r.message for r in caplog.records) == 1
    kept = [k for _t, k, _p, _a in _items(OutboxReserve(path, size_bytes=8192))]
    assert kept == ["t-0", "t-1"]


def test_no_room_for_a_reserve_leaves_none_behind(tmp_path, caplog) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    os.chmod(folder, 0o500)
    try:
        with caplog.at_level(logging.ERROR):
            reserve = OutboxReserve(folder / "outbox.reserve", size_bytes=_SIZE)
        reserve.hold("results", "t-1", b"one")  # nowhere to go, and no raise
        if os.geteuid() != 0:  # root writes a 0500 folder all the same
            assert "cannot be used" in caplog.text
            assert list(folder.iterdir()) == []
    finally:
        os.chmod(folder, 0o700)


def _record(key: str, order: int, *, acknowledged: bool = False) -> SpilledRecord:
    return SpilledRecord.from_fields("results", key, b"p", order=order, acknowledged=acknowledged)


def test_merging_keeps_the_reserve_order_and_the_newer_version(tmp_path) -> None:
    boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    reserved = [(_record("t-1", 10), boot), (_record("t-2", 20), "an-earlier-boot")]
    spilled = [
        _record("t-1", 5, acknowledged=True),  # older than the reserve's: not taken
        _record("t-2", 1, acknowledged=True),  # this boot's, the reserve's from before: newer
        _record("t-3", 30),  # the reserve was full
    ]
    merged = merge_held(reserved, spilled)
    assert [(r.key, r.acknowledged) for r in merged] == [
        ("t-1", False), ("t-2", True), ("t-3", False),
    ]  # fmt: skip


def test_a_reserve_cut_shorter_than_its_header_is_reported_and_not_used(tmp_path, caplog) -> None:
    path = tmp_path / "outbox.reserve"
    path.write_bytes(b"RGRESV01")
    with caplog.at_level(logging.ERROR):
        reserve = OutboxReserve(path, size_bytes=_SIZE)
    assert "cannot be used" in caplog.text and reserve.load() == []
    reserve.hold("results", "t-1", b"one")  # nowhere to go, and no raise
    assert path.read_bytes() == b"RGRESV01"
