"""A station whose own disk is full files every trial all the same: the outbox holds what the
disk refuses (in memory, in a RAM spill, in the disk reserve it set aside), sends and resends
it, and writes it to the file once the disk takes it again. On a real (small) tmpfs, so SQLite
meets the kernel's own ENOSPC. (A read-only remount is refused while the outbox is open for
writing, so that case is not here: it takes the same path, any `sqlite3.Error` of a write.)"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from gym_core.outbox import Outbox
from gym_core.outbox_reserve import OutboxReserve
from protocols import TrialAck, encode
from tests.unit.test_station_runtime import _Station, _wait

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


def _mount(*args: str) -> None:
    subprocess.run(["mount", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    folder = tmp_path / "disk"
    folder.mkdir()
    try:
        _mount("-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder))
    except subprocess.CalledProcessError as err:
        pytest.skip(f"cannot mount a tmpfs here: {err.stderr.strip()}")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def _fill(folder: Path) -> Path:
    filler = folder / "filler"
    # The close too: it flushes what the last write left in the buffer, and meets the full disk.
    with contextlib.suppress(OSError), open(filler, "wb") as out:
        while True:
            out.write(b"\0" * 65536)
            out.flush()
    return filler


def test_a_full_disk_holds_results_and_events_in_memory_until_it_takes_them(small_disk) -> None:
    box = Outbox(small_disk / "outbox.sqlite")
    box.put("t-0", b"before")
    filler = _fill(small_disk)
    seqs = [box.next_seq(), box.next_seq()]
    box.put("t-1", b"x" * 200_000)  # more than one page: the file must grow, and cannot
    box.put_event("e-1", b"y" * 200_000)
    assert "full" in box.fault
    assert box.result("t-1") == b"x" * 200_000
    assert [t for t, _ in box.pending()] == ["t-0", "t-1"]
    assert len(box) == 2 and box.pending_events() == 1
    assert not box.flush()
    assert box.acknowledge("t-1") and not box.acknowledge("t-1")

    filler.unlink()
    assert box.flush() and box.fault == ""
    box.close()
    reopened = Outbox(small_disk / "outbox.sqlite")
    assert reopened.result("t-1") == b"x" * 200_000
    assert [t for t, _ in reopened.pending()] == ["t-0"]  # t-1's ack was kept too
    assert reopened.pending_events() == 1
    assert reopened.next_seq() == seqs[-1] + 1  # no sequence number is reused
    reopened.close()


def test_a_crash_while_the_disk_is_full_loses_nothing_held(small_disk, tmp_path) -> None:
    # The station dies (no close, no flush) while its disk refuses writes: what it held in
    # memory is in the RAM spill, taken back by the next start, held again while the disk is
    # still full, and written to the file once it has room.
    spill = tmp_path / "spill"
    box = Outbox(small_disk / "outbox.sqlite", spill_folder=spill)
    box.put("t-0", b"before")
    filler = _fill(small_disk)
    seqs = [box.next_seq(), box.next_seq()]
    box.put("t-1", b"x" * 200_000)
    box.put_event("e-1", b"y" * 200_000)
    assert "full" in box.fault
    assert sorted(p.stat().st_mode & 0o777 for p in spill.iterdir()) == [0o600] * 3
    assert spill.stat().st_mode & 0o777 == 0o700
    del box  # the crash: nothing more is written

    restarted = Outbox(small_disk / "outbox.sqlite", spill_folder=spill)
    assert "full" in restarted.fault  # still full: held in memory again
    assert [t for t, _ in restarted.pending()] == ["t-0", "t-1"]
    assert restarted.pending_events() == 1
    del restarted  # and it crashes again

    filler.unlink()
    back = Outbox(small_disk / "outbox.sqlite", spill_folder=spill)
    assert back.fault == "" and list(spill.glob("*.json")) == []
    assert back.result("t-1") == b"x" * 200_000
    assert [t for t, _ in back.pending()] == ["t-0", "t-1"]
    assert back.pending_events() == 1
    assert back.next_seq() == seqs[-1] + 1  # no sequence number is reused
    back.close()
    again = Outbox(small_disk / "outbox.sqlite", spill_folder=spill)  # it is in the file now
    assert [t for t, _ in again.pending()] == ["t-0", "t-1"]
    again.close()


def test_a_power_cut_while_the_disk_is_full_loses_nothing_held(small_disk, tmp_path) -> None:
    # The power fails while the disk refuses writes: the process and the RAM spill are gone
    # (a reboot empties /dev/shm), the disk is as it was. What was held is in the disk reserve
    # the outbox set aside when it opened.
    spill = tmp_path / "spill"
    box = Outbox(small_disk / "outbox.sqlite", spill_folder=spill, reserve_bytes=1 << 20)
    box.put("t-0", b"before")
    filler = _fill(small_disk)
    seqs = [box.next_seq(), box.next_seq()]
    box.put("t-1", b"x" * 200_000)
    box.put_event("e-1", b"y" * 200_000)
    box.put("t-2", b"z" * 1000)
    assert box.acknowledge("t-2")
    assert "full" in box.fault
    del box
    shutil.rmtree(spill)  # the power cut

    restarted = Outbox(small_disk / "outbox.sqlite", spill_folder=spill, reserve_bytes=1 << 20)
    assert "full" in restarted.fault  # still full after the reboot: held in memory again
    assert [t for t, _ in restarted.pending()] == ["t-0", "t-1"]  # t-2's ack was kept
    assert restarted.result("t-2") == b"z" * 1000
    assert restarted.pending_events() == 1
    del restarted
    shutil.rmtree(spill, ignore_errors=True)  # and the power fails again

    filler.unlink()
    back = Outbox(small_disk / "outbox.sqlite", spill_folder=spill, reserve_bytes=1 << 20)
    assert back.fault == ""
    assert back.result("t-1") == b"x" * 200_000
    assert [t for t, _ in back.pending()] == ["t-0", "t-1"]
    assert back.pending_events() == 1
    assert back.next_seq() == seqs[-1] + 1  # no sequence number is reused
    back.close()
    again = Outbox(small_disk / "outbox.sqlite", spill_folder=spill, reserve_bytes=1 << 20)
    assert again._reserve.load() == []  # in the file now, the reserve cleared
    assert [t for t, _ in again.pending()] == ["t-0", "t-1"]
    again.close()


def test_a_station_on_a_full_disk_files_the_trial_and_writes_it_once_the_disk_is_back(
    clinic, local_session
) -> None:
    station_dir = clinic.data_dir / "stations" / "td1"
    station_dir.mkdir(parents=True)
    _mount("-t", "tmpfs", "-o", "size=10m", "tmpfs", str(station_dir))  # 8 MiB of reserve
    try:
        station = _Station(clinic, local_session)
        try:
            filler = _fill(station_dir)
            assert station.ask("t-full", duration_s=0.5).accepted
            result = _wait(lambda: station.results.get("t-full"), "the trial result")
            assert result.status == "completed"
            assert result.raw_error  # no room for the raw file either, and the result says so
            outbox = station.runtime._outbox
            assert outbox.fault and len(outbox) == 1
            # Held in the disk reserve too, for a power cut (as the next start would read it).
            reserved = OutboxReserve(station_dir / "outbox.reserve").load()
            assert "t-full" in [r.key for r, _boot in reserved]
            # The coordinator sees it: the station's status says what the disk refused.
            _wait(lambda: "full" in station.status.storage_fault, "the fault in the status")
            # Resent from memory until acknowledged, as from the file.
            station.results.clear()
            assert _wait(lambda: station.results.get("t-full"), "a resend") == result
            filler.unlink()
            _wait(lambda: not outbox.fault, "the outbox to write what it held")
            _wait(lambda: station.status.storage_fault == "", "the status to clear")
            station.session.put(
                station.keys.station("td1", "ack"), encode(TrialAck(trial_id="t-full"))
            )
            _wait(lambda: len(outbox) == 0, "the ack")
            # The station lives on: the next trial runs, with its raw file.
            assert station.ask("t-next", duration_s=0.5).accepted
            assert _wait(lambda: station.results.get("t-next"), "the next result").raw_sha256
        finally:
            station.stop()
    finally:
        subprocess.run(["umount", "-l", str(station_dir)], check=False)
