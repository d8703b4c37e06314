"""One clinic session: three patients rotating through three stations (ADAPT wrist, Pneu-WREX,
Haptic Theradrive), every process separate over real Zenoh; the scheduler is killed with
SIGKILL mid-session and restarted, then a station is: the session resumes each time, and no
trial is lost or run twice."""

from __future__ import annotations

import re
import threading
import time
from collections import Counter
from itertools import pairwise

import pytest

from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.clinic import run_session, write_clinic_file
from gym_core.config import load_config
from gym_core.demo import THERADRIVE_STROKE_ARM
from gym_core.errors import GymError
from protocols import (
    ClinicSessionPlan,
    PatientRecord,
    PatientSchedule,
    SessionEvent,
    TrialResult,
)
from scheduler.task_bank import tasks_named

from .procs import ClinicProcesses, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

STATIONS = [("adapt-1", "adapt_wrist"), ("wrex-1", "pneu_wrex"), ("drive-1", "theradrive")]
PATIENTS = [
    PatientRecord(patient_id="p1", fugl_meyer=25, simulation=THERADRIVE_STROKE_ARM),
    PatientRecord(patient_id="p2", fugl_meyer=40, simulation=THERADRIVE_STROKE_ARM),
    PatientRecord(patient_id="p3", fugl_meyer=55),
]
TASKS = ("adapt_wrist/doorknob", "pneu_wrex/side_to_side", "theradrive/tracking")
PLAN = ClinicSessionPlan(
    session_id="clinic-1",
    patients=tuple(p.patient_id for p in PATIENTS),
    stations=tuple(sid for sid, _ in STATIONS),
    tasks=TASKS,
    practice_trials=3,
    test_trials=1,
    # Simulated seconds: long enough that a trial is still running when the test, having seen
    # one running, kills the scheduler (the compiled Theradrive tick runs 15 s in under 1 s).
    trial_duration_s=45.0,
    seed=5,
)
#: Pre-test (one trial per task), three practice trials, post-test (one per task).
TRIALS_PER_PATIENT = len(TASKS) + PLAN.practice_trials + len(TASKS)


def test_three_patients_three_stations_and_a_scheduler_crash(tmp_path):
    clinic_file = write_clinic_file(tmp_path / "clinic", name="multi", stations=STATIONS)
    # A fast-clock trial lasts 1.3-2.6 s of wall time here: with the default 1 s watchdog, a
    # scheduler killed in a trial's second half let it finish, and the test had no aborted
    # trial to see retried (1 run in 4). 0.3 s puts the kill inside the trial.
    clinic_file.write_text(
        clinic_file.read_text().replace(
            'clock = "fast"', 'clock = "fast"\nscheduler_timeout_s = 0.3'
        )
    )
    clinic = load_config(clinic_file)
    procs = ClinicProcesses(clinic_file, tmp_path / "logs")
    procs.start_clinic(clinic, PATIENTS, [sid for sid, _ in STATIONS])
    results: list[TrialResult] = []
    events: list[SessionEvent] = []
    restarted = threading.Event()
    station_back = threading.Event()
    schedules: list[PatientSchedule] = []

    def crash_and_restart() -> None:
        wait_for(lambda: len(results) >= 6, 240, "six finished trials")
        # Killed between two trials, the scheduler would leave nothing to abort.
        wait_for(
            lambda: any(_running_on(client, sid) for sid, _ in STATIONS), 120, "a running trial"
        )
        procs.kill("scheduler")
        # Longer than the stations' scheduler_timeout_s (0.3 s): running trials go to the safe
        # state and are filed as aborted; the new scheduler must retry them.
        time.sleep(2.5)
        procs.start("scheduler", "scheduler", "run")
        restarted.set()
        # Past p1's pre-test, the restarted scheduler publishes p1's whole plan.
        wait_for(
            lambda: sum(r.patient_id == "p1" and r.status == "completed" for r in results) >= 4,
            240,
            "p1 past the pre-test",
        )
        schedules.append(client.schedule("p1"))
        # Then a station dies: its trial waits for it while the others go on.
        wait_for(lambda: len(results) >= 12, 240, "twelve finished trials")
        wait_for(lambda: _running_on(client, "wrex-1"), 120, "a trial running on wrex-1")
        procs.kill("wrex-1")
        time.sleep(3.0)
        procs.start("wrex-1", "station", "run", "wrex-1")
        station_back.set()

    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            expected = {"history/main", "scheduler/main"} | {f"station/{s}" for s, _ in STATIONS}
            client.wait_until_alive(expected, 120)
            chaos = threading.Thread(target=crash_and_restart, daemon=True)
            chaos.start()
            outcome = run_session(
                client, PLAN, on_trial=results.append, on_event=events.append, timeout_s=500
            )
            chaos.join(timeout=5)
            assert restarted.is_set(), "the scheduler was never killed and restarted"
            assert station_back.is_set(), "the Pneu-WREX station was never killed and restarted"
            assert any(e.event == "interrupted" and "wrex-1" in e.detail for e in events)
            assert outcome.final is not None and outcome.final.event == "completed", events[-5:]
            _check_histories(outcome.histories)
            # The crash hit trials in flight: they are on record as aborted, and each was
            # run again under a retry id.
            every = [t for h in outcome.histories.values() for t in h.trials]
            aborted = {(t.patient_id, t.trial_index) for t in every if t.status == "aborted"}
            retried = {
                (t.patient_id, t.trial_index)
                for t in every
                if t.status == "completed" and re.search(r"-r\d+$", t.trial_id)
            }
            assert aborted and aborted <= retried, (aborted, retried)
            assert any(e.event == "resumed" for e in events)
    finally:
        codes = procs.stop_all()
    assert all(code == 0 for code in codes.values()), codes
    # The schedule the scheduler published mid-session: the whole plan, some of it done.
    (mid,) = schedules
    assert len(mid.entries) == TRIALS_PER_PATIENT
    assert {e.task for e in mid.entries} == set(TASKS)
    assert any(e.status == "done" for e in mid.entries)


def _running_on(client: ClinicClient, station_id: str) -> bool:
    """Whether some patient's published schedule has a trial running on the station."""
    for patient in PATIENTS:
        try:
            entries = client.schedule(patient.patient_id).entries
        except GymError:  # the restarted scheduler has not loaded the session yet
            return False
        if any(e.status == "running" and e.station_id == station_id for e in entries):
            return True
    return False


def _check_histories(histories) -> None:  # type: ignore[no-untyped-def]
    for pid, history in histories.items():
        trials = [t for t in history.trials if t.session_id == PLAN.session_id]
        completed = [t for t in trials if t.status == "completed"]
        # Every planned trial completed exactly once; aborted attempts are on record beside.
        indices = Counter(t.trial_index for t in completed)
        assert sorted(indices) == list(range(TRIALS_PER_PATIENT)), (pid, sorted(indices))
        assert max(indices.values()) == 1, (pid, indices)
        assert len({t.trial_id for t in trials}) == len(trials)
        aborted = [t for t in trials if t.status == "aborted"]
        assert all(t.abort_reason == "scheduler_link_lost" for t in aborted), aborted
        # Every patient practised on every station, and the phases ran in order in time (no
        # practice before the whole pre-test, no post-test before the last practice trial).
        assert {t.station_id for t in completed} == {sid for sid, _ in STATIONS}, pid
        phases = [t.phase for t in sorted(completed, key=lambda t: t.started_at)]
        assert phases == ["pretest"] * 3 + ["practice"] * 3 + ["posttest"] * 3, (pid, phases)
        # One station at a time: this patient's trials never overlap in wall time.
        spans = sorted((t.started_at, t.ended_at) for t in trials)
        assert all(a_end <= b_start for (_, a_end), (b_start, _) in pairwise(spans)), pid
        # The station filed the scheduler's verdict (its task's rule), on every device.
        specs = {spec.name: spec for spec in tasks_named(TASKS)}
        for t in completed:
            assert t.success == specs[f"{t.device_kind}/{t.task}"].succeeded(t.metrics), t
        # The learned state of every device kind the patient used is in the history.
        assert {"adapt_wrist", "pneu_wrex", "theradrive"} <= set(history.learned_state), pid
