"""Supervision faults over real Zenoh, each process its own `rehab-gym` subprocess on 127.0.0.1:
the scheduler hung (SIGSTOP) for 10 s mid-trial, and a station whose wall clock jumps back an
hour mid clinic session (two patients, three stations)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections import Counter

import pytest

from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.clinic import run_session, write_clinic_file
from gym_core.clocks import CLOCK_OFFSET_ENV
from gym_core.config import load_config
from gym_core.demo import THERADRIVE_STROKE_ARM
from gym_core.history import HistoryStore
from gym_core.tables import CLOCK_SHOWN_S, clock_offsets
from protocols import (
    ClinicKeys,
    ClinicSessionPlan,
    PatientRecord,
    SafetyEvent,
    SessionEvent,
    SessionPlan,
    TrialResult,
    decode,
)
from scheduler.schedule import RETRYABLE_ABORTS

from .procs import ClinicProcesses, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

PATIENT = PatientRecord(patient_id="p-sup", fugl_meyer=29, simulation=THERADRIVE_STROKE_ARM)
#: The stations' `scheduler_timeout_s` (the default), the heartbeat's period, one watchdog
#: check, and the bus and scheduling on a loaded 2-core machine.
SAFE_BOUND_S = 1.0 + 0.05 + 0.01 + 0.5


def _plan(session_id: str, trials: int, duration_s: float) -> SessionPlan:
    return SessionPlan(
        session_id=session_id, patient_id=PATIENT.patient_id, station_id="td1", task="tracking",
        mode="position_adaptive", trials=trials, trial_duration_s=duration_s, seed=3,
    )  # fmt: skip


def _clinic(clinic_file, tmp_path, *, clock: str):  # type: ignore[no-untyped-def]
    clinic_file.write_text(clinic_file.read_text().replace('clock = "fast"', f'clock = "{clock}"'))
    clinic = load_config(clinic_file)
    with HistoryStore(clinic.history_path) as store:
        store.put_patient(PATIENT)
    procs = ClinicProcesses(clinic_file, tmp_path / "logs")
    procs.start_core()
    procs.start("station", "station", "run", "td1")
    return clinic, procs


def _check_once_each(outcome, plan: SessionPlan) -> None:  # type: ignore[no-untyped-def]
    assert outcome.final is not None and outcome.final.event == "completed", outcome.final
    trials = outcome.trials
    completed = [t for t in trials if t.status == "completed"]
    assert sorted(t.trial_index for t in completed) == list(range(plan.trials))  # none lost
    assert not [tid for tid, n in Counter(t.trial_id for t in trials).items() if n > 1]


def test_a_scheduler_hung_mid_trial_puts_the_station_in_its_safe_state_in_bound(
    clinic_file, tmp_path
):
    clinic, procs = _clinic(clinic_file, tmp_path, clock="realtime")
    plan = _plan("s-hang", trials=3, duration_s=4.0)
    events: list[SessionEvent] = []
    safety: list[tuple[SafetyEvent, float]] = []
    stopped_at: list[float] = []

    def hang_the_scheduler() -> None:
        wait_for(
            lambda: any(e.event == "trial_started" and e.trials_done == 1 for e in events),
            120,
            "trial 1 to start",
        )
        time.sleep(1.0)  # mid-trial
        scheduler = procs.procs["scheduler"]
        scheduler.send_signal(signal.SIGSTOP)
        stopped_at.append(time.monotonic())
        time.sleep(10.0)
        scheduler.send_signal(signal.SIGCONT)

    def on_safety(sample) -> None:  # type: ignore[no-untyped-def]
        safety.append((decode(sample.payload.to_bytes(), SafetyEvent), time.monotonic()))

    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            client.wait_until_alive({"history/main", "scheduler/main", "station/td1"}, 120)
            listener = session.declare_subscriber(
                ClinicKeys(clinic.name).station("td1", "event"), on_safety
            )
            chaos = threading.Thread(target=hang_the_scheduler, daemon=True)
            chaos.start()
            outcome = run_session(client, plan, on_event=events.append, timeout_s=200)
            chaos.join(timeout=15)
            listener.undeclare()
            assert stopped_at, "the scheduler was never stopped"
            lost = [at for event, at in safety if event.reason == "scheduler_link_lost"]
            assert lost, [e for e, _ in safety]
            safe_after_s = lost[0] - stopped_at[0]
            print(f"SIGSTOP of the scheduler -> station safe state heard: {safe_after_s:.3f} s")
            assert 0.9 <= safe_after_s <= SAFE_BOUND_S, safe_after_s
            _check_once_each(outcome, plan)
            aborted = [t for t in outcome.trials if t.status == "aborted"]
            assert [(t.trial_index, t.abort_reason) for t in aborted] == [
                (1, "scheduler_link_lost")
            ]
    finally:
        codes = procs.stop_all()
    assert all(code == 0 for code in codes.values()), (codes, procs.log("scheduler"))


def test_a_result_put_while_the_scheduler_was_stopped_reaches_it_when_it_asks_again(
    clinic_file, tmp_path
):
    """A trial ends while the scheduler is stopped past its lease (the router has dropped its
    session: the result never reaches it) and its station's watchdog outlasts the stop (the
    trial completes). After SIGCONT the scheduler gets the result by commanding the trial
    again (the station answers "already done" and puts it again): at once if it saw the
    station's liveliness token go and come back as it reconnected, or by asking again every
    2 s while it waits. A fault-matrix run whose scheduler missed that gap waited for such a
    result until the session timed out, ten minutes later (its waits never asked again)."""
    text = clinic_file.read_text()
    clinic_file.write_text(
        text.replace('clock = "fast"', 'clock = "fast"\nscheduler_timeout_s = 8.0')
    )
    clinic, procs = _clinic(clinic_file, tmp_path, clock="realtime")
    plan = _plan("s-missed", trials=2, duration_s=3.0)
    events: list[SessionEvent] = []
    continued: list[float] = []

    def stop_across_the_trials_end() -> None:
        wait_for(lambda: any(e.event == "trial_started" for e in events), 120, "trial 0")
        time.sleep(0.5)
        scheduler = procs.procs["scheduler"]
        scheduler.send_signal(signal.SIGSTOP)
        time.sleep(5.0)  # the trial ends 2.5 s in: past the 1 s lease, before the watchdog
        scheduler.send_signal(signal.SIGCONT)
        continued.append(time.monotonic())

    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            client.wait_until_alive({"history/main", "scheduler/main", "station/td1"}, 120)
            chaos = threading.Thread(target=stop_across_the_trials_end, daemon=True)
            chaos.start()
            outcome = run_session(client, plan, on_event=events.append, timeout_s=60)
            chaos.join(timeout=15)
            assert continued, "the scheduler was never stopped"
            _check_once_each(outcome, plan)
            assert [t.status for t in outcome.trials] == ["completed", "completed"]
    finally:
        codes = procs.stop_all()
    assert all(code == 0 for code in codes.values()), (codes, procs.log("scheduler"))


#: The clock-jump clinic: two patients on three stations, as every fault test of issue 12.
JUMP_STATIONS = ("td1", "td2", "td3")
JUMP_PATIENTS = (
    PatientRecord(patient_id="p-jump-1", fugl_meyer=29, simulation=THERADRIVE_STROKE_ARM),
    PatientRecord(patient_id="p-jump-2", fugl_meyer=40, simulation=THERADRIVE_STROKE_ARM),
)


def test_a_station_whose_wall_clock_jumps_back_keeps_its_trials_in_order(tmp_path, monkeypatch):
    config = write_clinic_file(
        tmp_path / "clinic", name="jump", stations=[(sid, "theradrive") for sid in JUMP_STATIONS]
    )
    clinic = load_config(config)
    procs = ClinicProcesses(config, tmp_path / "logs")
    procs.start_clinic(clinic, JUMP_PATIENTS, JUMP_STATIONS)
    practice = 4
    plan = ClinicSessionPlan(
        session_id="s-jump", patients=tuple(p.patient_id for p in JUMP_PATIENTS),
        stations=JUMP_STATIONS, tasks=("theradrive/tracking",), practice_trials=practice,
        test_trials=1, trial_duration_s=20.0, seed=3,
    )  # fmt: skip
    heard: list[TrialResult] = []

    def jump_the_clock() -> None:
        # td1's host steps its clock back an hour mid-session (the station restarts with the
        # new time, as after a reboot with a bad clock).
        wait_for(lambda: sum(t.station_id == "td1" for t in heard) >= 1, 120, "a td1 trial")
        station = procs.procs.pop("td1")
        station.send_signal(signal.SIGTERM)
        station.wait(timeout=30)
        monkeypatch.setitem(os.environ, CLOCK_OFFSET_ENV, "-3600")
        procs.start("td1", "station", "run", "td1")

    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            alive = {"history/main", "scheduler/main"} | {f"station/{s}" for s in JUMP_STATIONS}
            client.wait_until_alive(alive, 120)
            chaos = threading.Thread(target=jump_the_clock, daemon=True)
            chaos.start()
            outcome = run_session(client, plan, on_trial=heard.append, timeout_s=300)
            chaos.join(timeout=30)
            assert outcome.final is not None and outcome.final.event == "completed"
            for patient in JUMP_PATIENTS:
                history = client.history(patient.patient_id, session_id="s-jump").trials
                settled = Counter(
                    t.trial_index
                    for t in history
                    if t.status == "completed" or not t.abort_reason.startswith(RETRYABLE_ABORTS)
                )
                assert sorted(settled) == list(range(practice + 2)), settled  # none lost
                assert set(settled.values()) == {1}  # none twice
                # Each station's trials in the history are in the order it ran them, whatever
                # its clock said: by its sequence number.
                for sid in JUMP_STATIONS:
                    seqs = [t.station_seq for t in history if t.station_id == sid]
                    assert None not in seqs and seqs == sorted(seqs), (sid, seqs)
                # Across stations, by the history's number for each command, on no clock:
                # every trial carries its number, end to end, and the history follows it.
                numbers = [t.order_seq for t in history]
                assert None not in numbers and numbers == sorted(numbers), numbers
                # The order they ran in: the coordinator heard them so (a patient's trials run
                # one at a time). With the stations' end stamps as the order, 5 of 7, 5 of 6
                # and 6 of 6 trials of the patient on td1 moved in three runs.
                ran = [t.trial_id for t in heard if t.patient_id == patient.patient_id]
                kept = [t.trial_id for t in history if t.trial_id in ran]
                moved = sum(a != b for a, b in zip(ran, kept, strict=True))
                print(f"CLOCK-JUMP {patient.patient_id}: {moved} of {len(ran)} trials moved")
                assert kept == ran
            jumped = [t for t in heard if t.station_id == "td1"]
            stamps = [t.ended_at for t in jumped]
            assert stamps != sorted(stamps), "the clock never jumped back"
            # What the coordinator sees (`clinic status`): td1's clock an hour behind.
            offsets = clock_offsets(client.station_statuses(listen_s=0.5))
            assert -3610 < offsets["td1"] < -3590, offsets  # type: ignore[operator]
            assert abs(offsets["td2"]) < CLOCK_SHOWN_S, offsets  # type: ignore[arg-type]
    finally:
        codes = procs.stop_all()
    assert all(code in (0, None) for code in codes.values()), codes
