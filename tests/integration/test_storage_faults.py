"""Storage faults mid clinic session, over real Zenoh, as root: the history's disk full, the
history's disk read-only, the scheduler's disk full, a station's raw folder read-only. Each
runs a clinic session of two patients on three stations and ends with every planned trial
settled once (0 lost, 0 duplicated), the session completed and every outbox drained.

Router, history, scheduler and three Theradrive stations are each a `rehab-gym` process on
127.0.0.1. The history's database and the scheduler's folder each live on their own small
tmpfs (`[history] database`; `<data_dir>/scheduler`), so filling or remounting one touches
nothing else. Linux refuses to remount a file system
read-only while a process holds a file on it open for writing (EBUSY, measured here), so the
read-only case is the history (re)starting on a read-only disk, as after a crash.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sqlite3
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.clinic import run_session, write_clinic_file
from gym_core.config import ClinicConfig, load_config
from gym_core.demo import THERADRIVE_STROKE_ARM
from gym_core.errors import GymError
from gym_core.outbox import Outbox
from protocols import ClinicSessionPlan, PatientRecord, SessionEvent, TrialResult
from scheduler.schedule import RETRYABLE_ABORTS

from .procs import ClinicProcesses, wait_for

pytestmark = [
    pytest.mark.integration,
    pytest.mark.timeout(420),
    pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root"),
]

STATIONS = ("td1", "td2", "td3")
PATIENTS = (
    PatientRecord(patient_id="p-disk-1", fugl_meyer=29, simulation=THERADRIVE_STROKE_ARM),
    PatientRecord(patient_id="p-disk-2", fugl_meyer=40, simulation=THERADRIVE_STROKE_ARM),
)
#: Practice trials per patient, between a pre-test and a post-test trial each.
PRACTICE = 4
PER_PATIENT = PRACTICE + 2


def _mount(*args: str) -> None:
    subprocess.run(["mount", *args], check=True, capture_output=True, text=True)


def _umount(folder: Path) -> None:
    subprocess.run(["umount", "-l", str(folder)], check=False, capture_output=True)


@dataclass
class _Clinic:
    clinic: ClinicConfig
    procs: ClinicProcesses
    hist_dir: Path
    sched_dir: Path
    events: list[SessionEvent] = field(default_factory=list)
    results: list[TrialResult] = field(default_factory=list)
    #: What the coordinator saw, for the report.
    seen: dict[str, object] = field(default_factory=dict)

    @property
    def raw_dir(self) -> Path:
        return self.clinic.data_dir / "stations" / "td1" / "raw"

    def filed(self, trials: int) -> Callable[[], bool]:
        """Whether the stations have filed `trials` trials of the session."""
        return lambda: len(self.results) >= trials

    def pending(self) -> tuple[int, int]:
        """(results, safety events) still waiting in the stations' outboxes."""
        results = events = 0
        for sid in STATIONS:
            box = Outbox(self.clinic.data_dir / "stations" / sid / "outbox.sqlite")
            try:
                results, events = results + len(box), events + box.pending_events()
            finally:
                box.close()
        return results, events


@pytest.fixture
def fault_clinic(tmp_path: Path) -> Iterator[_Clinic]:
    config = write_clinic_file(
        tmp_path / "clinic", name="disk", stations=[(sid, "theradrive") for sid in STATIONS]
    )
    with config.open("a") as file:
        file.write('\n[history]\ndatabase = "hist/history.sqlite"\n')
    clinic = load_config(config)
    hist_dir, sched_dir = clinic.history_path.parent, clinic.data_dir / "scheduler"
    for folder in (hist_dir, sched_dir):
        folder.mkdir(parents=True)
        try:
            _mount("-t", "tmpfs", "-o", "size=4m", "tmpfs", str(folder))
        except subprocess.CalledProcessError as err:
            _umount(hist_dir)
            pytest.skip(f"cannot mount a tmpfs here: {err.stderr.strip()}")
    procs = ClinicProcesses(config, tmp_path / "logs")
    try:
        procs.start_clinic(clinic, PATIENTS, STATIONS)
        yield _Clinic(clinic, procs, hist_dir, sched_dir)
    finally:
        codes = procs.stop_all()
        for folder in (clinic.data_dir / "stations" / "td1" / "raw", hist_dir, sched_dir):
            _umount(folder)
    assert all(code == 0 for code in codes.values()), (codes, procs.log("history"))


def _settles(trial: TrialResult) -> bool:
    """Completed, or ended for good by the device's own safety; an abort a fault caused is run
    again as `-r1`..."""
    return trial.status == "completed" or not trial.abort_reason.startswith(RETRYABLE_ABORTS)


def _run(fc: _Clinic, chaos: Callable[[ClinicClient], None]) -> list[TrialResult]:
    """Run a clinic session with `chaos` in a thread; check 0 lost, 0 duplicated."""
    plan = ClinicSessionPlan(
        session_id="s-disk", patients=tuple(p.patient_id for p in PATIENTS), stations=STATIONS,
        tasks=("theradrive/tracking",), practice_trials=PRACTICE, test_trials=1,
        trial_duration_s=40.0, seed=3,
    )  # fmt: skip
    failures: list[BaseException] = []
    with open_session(fc.clinic, "coordinator.test", wait_s=30) as session:
        client = ClinicClient(session, fc.clinic.name)
        alive = {"history/main", "scheduler/main"} | {f"station/{sid}" for sid in STATIONS}
        client.wait_until_alive(alive, 120)

        def guarded() -> None:
            try:
                chaos(client)
            except BaseException as err:  # reported by the test thread
                failures.append(err)

        thread = threading.Thread(target=guarded, daemon=True)
        thread.start()
        outcome = run_session(
            client, plan, on_trial=fc.results.append, on_event=fc.events.append, timeout_s=300
        )
        thread.join(timeout=120)
        if failures:
            raise failures[0]
        assert outcome.final is not None and outcome.final.event == "completed", fc.events[-3:]
        trials = outcome.trials
        # 0 lost: every trial a station filed (heard live) is in the history, as filed, and
        # every planned trial of each patient settled.
        stored = {t.trial_id: t for t in trials}
        assert all(stored.get(t.trial_id) == t for t in fc.results), "a filed trial is missing"
        for patient in PATIENTS:
            settled = Counter(
                t.trial_index for t in trials if t.patient_id == patient.patient_id and _settles(t)
            )
            # 0 duplicated: each planned trial settled once, one stored trial per id.
            assert sorted(settled) == list(range(PER_PATIENT)), (patient.patient_id, settled)
            assert set(settled.values()) == {1}, settled
        assert len(stored) == len(trials)
        wait_for(lambda: fc.pending() == (0, 0), 30, "the stations' outboxes to drain")
        assert fc.procs.procs["history"].poll() is None, "the history service exited"
        return list(trials)


def _heal_and_time(fc: _Clinic, heal: Callable[[], None]) -> None:
    """Heal the fault; measure until the history stored the waiting result (outbox empty)."""
    healed_at = time.monotonic()
    heal()
    wait_for(lambda: fc.pending()[0] == 0, 60, "the waiting result to be stored")
    fc.seen["recovered_after_s"] = round(time.monotonic() - healed_at, 2)


def _see(fc: _Clinic, client: ClinicClient) -> None:
    """What a coordinator sees while the fault lasts."""
    statuses = client.station_statuses(listen_s=0.5)
    fc.seen["pending_results"] = sum(statuses[sid].pending_results for sid in STATIONS)
    try:
        history = client.history(PATIENTS[0].patient_id)
        fc.seen["history_answer"] = f"served, {len(history.trials)} trials"
    except GymError as err:
        fc.seen["history_answer"] = str(err)


def _short(seen: dict[str, object]) -> dict[str, str]:
    return {key: str(value).splitlines()[0][-90:] for key, value in seen.items()}


def _fill(folder: Path) -> Path:
    filler = folder / "filler"
    with contextlib.suppress(OSError), filler.open("wb") as file:
        while True:
            file.write(b"\0" * 65536)
            file.flush()
    return filler


def test_the_history_disk_full_then_freed_loses_no_trial(fault_clinic: _Clinic) -> None:
    fc = fault_clinic

    def chaos(client: ClinicClient) -> None:
        wait_for(fc.filed(1), 120, "a trial filed")
        filler = _fill(fc.hist_dir)
        wait_for(lambda: "history storage fault" in fc.procs.log("history"), 120, "the fault")
        wait_for(lambda: fc.pending()[0] >= 1, 60, "a result waiting in the outbox")
        time.sleep(3.0)  # several resends meet the full disk
        _see(fc, client)
        _heal_and_time(fc, filler.unlink)

    _run(fc, chaos)
    log = fc.procs.log("history")
    assert log.count("history storage fault") == 1, log
    assert "database or disk is full" in log and "history storage recovered" in log
    assert fc.seen["pending_results"] >= 1
    print(f"\nMEASURED disk full: {_short(fc.seen)}")


def test_the_history_starting_on_a_read_only_disk_serves_errors_until_it_is_writable(
    fault_clinic: _Clinic,
) -> None:
    fc = fault_clinic

    def chaos(client: ClinicClient) -> None:
        wait_for(fc.filed(1), 120, "a trial filed")
        try:
            _mount("-o", "remount,ro", str(fc.hist_dir))
        except subprocess.CalledProcessError as err:
            fc.seen["remount_ro_while_open"] = err.stderr.strip()
        fc.procs.kill("history")  # a crash, then a restart on a read-only disk
        _mount("-o", "remount,ro", str(fc.hist_dir))
        probe = fc.hist_dir / "probe"
        with pytest.raises(OSError) as refused:
            probe.write_bytes(b"x")
        assert refused.value.errno == errno.EROFS
        fc.procs.start("history", "history", "serve")
        wait_for(lambda: "history storage fault" in fc.procs.log("history"), 60, "the fault")
        wait_for(lambda: fc.pending()[0] >= 1, 120, "a result waiting in the outbox")
        time.sleep(3.0)
        assert fc.procs.procs["history"].poll() is None, "the history exited on a ro disk"
        _see(fc, client)
        _heal_and_time(fc, lambda: _mount("-o", "remount,rw", str(fc.hist_dir)))

    _run(fc, chaos)
    log = fc.procs.log("history")
    assert log.count("history storage fault") == 1, log
    assert "history storage recovered" in log
    print(f"\nMEASURED read-only: {_short(fc.seen)}")


def test_the_scheduler_disk_full_then_freed_loses_no_trial_nor_session_event(
    fault_clinic: _Clinic,
) -> None:
    # A clinic session's scheduler writes its disk at the patients' ends: their "completed"
    # events and the session's outcome meet the full disk.
    fc = fault_clinic

    def chaos(_client: ClinicClient) -> None:
        wait_for(fc.filed(1), 120, "a trial filed")
        filler = _fill(fc.sched_dir)
        wait_for(lambda: "scheduler storage fault" in fc.procs.log("scheduler"), 300, "the fault")
        time.sleep(3.0)  # several resends and retries meet the full disk
        filler.unlink()
        healed_at = time.monotonic()
        wait_for(lambda: "scheduler storage recovered" in fc.procs.log("scheduler"), 30, "recovery")
        fc.seen["recovered_after_s"] = round(time.monotonic() - healed_at, 2)

    _run(fc, chaos)
    assert fc.procs.procs["scheduler"].poll() is None, "the scheduler exited"
    # Every session event the coordinator heard reached the history, once.
    heard = Counter(e.event_id for e in fc.events)
    with sqlite3.connect(fc.clinic.history_path) as db:
        rows = db.execute("SELECT event_id FROM session_events WHERE session_id = 's-disk'")
        stored = Counter(row[0] for row in rows)
    assert set(stored) >= set(heard) and max(stored.values()) == 1, (heard, stored)
    outbox = fc.sched_dir / "outbox.sqlite"
    wait_for(
        lambda: (
            sqlite3.connect(outbox).execute("SELECT COUNT(*) FROM session_events").fetchone()
            == (0,)
        ),
        30,
        "the scheduler's outbox to empty",
    )
    # The outcome the full disk refused was written once it healed: no restart resumes it.
    with sqlite3.connect(fc.sched_dir / "sessions.sqlite") as db:
        rows = db.execute("SELECT running, outcome FROM sessions WHERE session_id = 's-disk'")
        assert rows.fetchall() == [(0, "completed")]
    log = fc.procs.log("scheduler")
    assert "database or disk is full" in log, log
    print(f"\nMEASURED scheduler disk full: {_short(fc.seen)}")


def test_a_station_raw_folder_read_only_files_its_trials_without_raw_data(
    fault_clinic: _Clinic,
) -> None:
    fc = fault_clinic

    def chaos(_client: ClinicClient) -> None:
        wait_for(fc.filed(1), 120, "a trial filed")
        _mount("-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(fc.raw_dir))
        wait_for(
            lambda: any(t.station_id == "td1" and t.raw_error for t in fc.results),
            200,
            "td1 to file a trial without its raw file",
        )
        _umount(fc.raw_dir)

    trials = _run(fc, chaos)
    missing = [t for t in trials if t.raw_error]
    assert missing, "no trial met the read-only raw folder"
    assert all(t.raw_data_path == "" and t.raw_sha256 is None for t in missing)
    assert all("Read-only file system" in t.raw_error for t in missing), missing[0].raw_error
    assert {t.station_id for t in missing} == {"td1"}  # the others' raw folders were fine
    kept = [t for t in trials if not t.raw_error]
    assert kept and all(Path(t.raw_data_path).exists() and t.raw_sha256 for t in kept)
    assert "raw data not saved" in fc.procs.log("td1")
    print(f"\nMEASURED raw ro: {len(missing)} of {len(trials)} trials filed without raw data")
