"""The emergency stop across a running clinic (ISO 13850), every process separate over real
Zenoh: three stations and a clinic session of two patients; the e-stop is engaged mid-trial
from the CLI; every station reaches its safe state and says how fast; a station and the
scheduler killed while engaged come back engaged; the release starts nothing; `session resume`
goes on where the session stopped, and no trial is lost or run twice."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections import Counter

import pytest
import zenoh

from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.clinic import write_clinic_file
from gym_core.config import load_config
from gym_core.demo import THERADRIVE_STROKE_ARM
from gym_core.history import HistoryStore
from protocols import (
    ClinicKeys,
    ClinicSessionPlan,
    CommandReply,
    PatientRecord,
    SafetyEvent,
    SessionEvent,
    SessionPlan,
    StartTrial,
    StationStatus,
    TrialResult,
    decode,
    encode,
)

from .procs import ClinicProcesses, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(360)]

STATIONS = [("td1", "theradrive"), ("td2", "theradrive"), ("td3", "theradrive")]
PATIENTS = ("p1", "p2")
PLAN = ClinicSessionPlan(
    session_id="estop-1",
    patients=PATIENTS,
    stations=tuple(sid for sid, _ in STATIONS),
    tasks=("theradrive/tracking",),
    practice_trials=2,
    test_trials=1,
    # Long enough (1-2 s of wall time at the compiled tick's 12-25x) that the CLI's engage,
    # a second after a trial is seen running, still lands in it.
    trial_duration_s=24.0,
    seed=3,
)
#: Pre-test, two practice trials, post-test.
TRIALS_PER_PATIENT = 4
#: How long the test watches for a trial that must not start.
_QUIET_S = 3.0


class _Watch:
    """What the coordinator hears: statuses, safety events, the session's trials and events."""

    def __init__(
        self, session: zenoh.Session, keys: ClinicKeys, *, session_id: str = PLAN.session_id
    ) -> None:
        self._session_id = session_id
        self.status: dict[str, StationStatus] = {}
        self.safety: list[SafetyEvent] = []
        self.trials: dict[str, TrialResult] = {}
        self.events: list[SessionEvent] = []
        #: When a station last said it was running a trial (monotonic).
        self.running_at = 0.0
        self._handles = [
            session.declare_subscriber(keys.station("*", "status"), self._status),
            session.declare_subscriber(keys.station("*", "event"), self._safety),
            session.declare_subscriber(keys.station("*", "trial"), self._trial),
            session.declare_subscriber(keys.session_events, self._event),
        ]

    def _status(self, sample: zenoh.Sample) -> None:
        status = decode(sample.payload.to_bytes(), StationStatus)
        self.status[status.station_id] = status
        if status.state == "running":
            self.running_at = time.monotonic()

    def _safety(self, sample: zenoh.Sample) -> None:
        self.safety.append(decode(sample.payload.to_bytes(), SafetyEvent))

    def _trial(self, sample: zenoh.Sample) -> None:
        result = decode(sample.payload.to_bytes(), TrialResult)
        if result.session_id == self._session_id:
            self.trials[result.trial_id] = result

    def _event(self, sample: zenoh.Sample) -> None:
        event = decode(sample.payload.to_bytes(), SessionEvent)
        if event.session_id == self._session_id:
            self.events.append(event)

    def named(self, name: str) -> list[SessionEvent]:
        return [e for e in self.events if e.event == name]

    def running(self) -> list[str]:
        return [sid for sid, s in self.status.items() if s.state == "running"]


def _cli(clinic_file, *args: str) -> subprocess.CompletedProcess[str]:  # type: ignore[no-untyped-def]
    return subprocess.run(
        [sys.executable, "-m", "gym_core.cli", *args, "-c", str(clinic_file)],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        check=False,
    )


def _command(session: zenoh.Session, keys: ClinicKeys, station_id: str) -> CommandReply:
    command = StartTrial(
        session_id="probe", trial_id="probe-1", trial_index=0, patient_id="p1", task="tracking",
        mode="position_adaptive", duration_s=1.0, seed=1, patient={},
    )  # fmt: skip
    for reply in session.get(keys.station(station_id, "cmd"), payload=encode(command), timeout=5):
        return decode(reply.ok.payload.to_bytes(), CommandReply)
    raise AssertionError(f"station {station_id} did not answer")


def test_estop_engage_restart_release_and_resume(tmp_path):
    clinic_file = write_clinic_file(tmp_path / "clinic", name="estop", stations=STATIONS)
    clinic = load_config(clinic_file)
    with HistoryStore(clinic.history_path) as store:
        for pid in PATIENTS:
            store.put_patient(
                PatientRecord(patient_id=pid, fugl_meyer=30, simulation=THERADRIVE_STROKE_ARM)
            )
    procs = ClinicProcesses(clinic_file, tmp_path / "logs")
    procs.start_core()
    for sid, _ in STATIONS:
        procs.start(sid, "station", "run", sid)
    keys = ClinicKeys(clinic.name)
    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            watch = _Watch(session, keys)
            expected = {"history/main", "scheduler/main"} | {f"station/{s}" for s, _ in STATIONS}
            client.wait_until_alive(expected, 120)
            follower = client.follow(
                PLAN.session_id, set(PATIENTS), on_trial=lambda _r: None, on_event=lambda _e: None
            )
            assert client.submit(PLAN).accepted

            # -- engage mid-trial, from the CLI ------------------------------------------------
            wait_for(lambda: len(watch.trials) >= 2, 120, "two finished trials")
            wait_for(lambda: len(watch.running()) >= 1, 60, "a running trial")
            engaged = _cli(clinic_file, "estop", "--reason", "patient distress")
            assert engaged.returncode == 0, engaged.stderr
            (estop_id,) = re.findall(r"e-stop (\w+) engaged by coordinator\.local", engaged.stdout)
            answers = wait_for(
                lambda: (
                    (a := [e for e in watch.safety if e.estop_id == estop_id])
                    and len({e.station_id for e in a}) == 3
                    and a
                ),
                30,
                "every station's answer to the engage",
            )
            assert all(e.reason == "estop" and e.safe_after_s is not None for e in answers)
            safe_after = {e.station_id: e.safe_after_s for e in answers}
            print(f"safe_after_s by station: {safe_after}")
            assert all(0 <= s < 0.5 for s in safe_after.values()), safe_after
            assert any(e.trial_id for e in answers), "the engage hit no running trial"
            wait_for(lambda: len(watch.named("paused")) == len(PATIENTS), 30, "both paused")
            wait_for(
                lambda: all(s.state == "estop" for s in watch.status.values()), 10, "estop states"
            )
            settled = len(watch.trials)

            # -- a station and the scheduler killed while engaged come back engaged ------------
            procs.kill("td2")
            procs.start("td2", "station", "run", "td2")
            procs.kill("scheduler")
            procs.start("scheduler", "scheduler", "run")
            client.wait_until_alive(expected, 60)
            refused = _command(session, keys, "td2")
            assert not refused.accepted and refused.reason == "e-stop engaged"
            wait_for(lambda: watch.status["td2"].state == "estop", 10, "td2 back in estop")
            # The restarted scheduler resumes the session paused (it asked the history).
            wait_for(lambda: watch.named("resumed"), 30, "the restarted scheduler's resume")
            wait_for(lambda: len(watch.named("paused")) == 2 * len(PATIENTS), 30, "paused again")

            status = _cli(clinic_file, "estop", "status")
            assert status.returncode == 0 and f"ENGAGED: e-stop {estop_id}" in status.stdout
            early = _cli(clinic_file, "session", "resume", PLAN.session_id)
            assert early.returncode == 5 and "still engaged" in early.stderr, early.stderr

            # -- release starts nothing ----------------------------------------------------------
            released = _cli(clinic_file, "estop", "release")
            assert released.returncode == 0, released.stderr
            wait_for(lambda: all(s.state == "idle" for s in watch.status.values()), 10, "released")
            release_at = time.monotonic()
            time.sleep(_QUIET_S)
            assert watch.running_at < release_at, "a trial started on release"
            assert len(watch.trials) == settled and not watch.named("resumed_by_coordinator")
            # Nor does a scheduler restarted after the release: the pause is on its record.
            resumes = len(watch.named("resumed"))
            procs.kill("scheduler")
            procs.start("scheduler", "scheduler", "run")
            client.wait_until_alive(expected, 60)
            wait_for(lambda: len(watch.named("resumed")) > resumes, 30, "the scheduler back")
            time.sleep(_QUIET_S)
            assert watch.running_at < release_at, "a restarted scheduler ended the pause"

            # -- resume goes on where it stopped -------------------------------------------------
            resumed = _cli(clinic_file, "session", "resume", PLAN.session_id)
            assert resumed.returncode == 0, resumed.stderr
            final = follower.wait(240)
            follower.close()
            assert final is not None and final.event == "completed", watch.events[-5:]
            assert len(watch.named("resumed_by_coordinator")) == len(PATIENTS)
            assert not watch.named("interrupted"), watch.named("interrupted")
            histories = {pid: client.history(pid, session_id=PLAN.session_id) for pid in PATIENTS}
    finally:
        codes = procs.stop_all()
    assert all(code == 0 for code in codes.values()), codes
    aborted = set()
    for pid, history in histories.items():
        completed = Counter(t.trial_index for t in history.trials if t.status == "completed")
        assert sorted(completed) == list(range(TRIALS_PER_PATIENT)), (pid, completed)
        assert max(completed.values()) == 1, (pid, completed)
        for t in history.trials:
            if t.status == "aborted":
                assert t.abort_reason == "estop", t
                aborted.add((pid, t.trial_index))
        retried = {
            (pid, t.trial_index)
            for t in history.trials
            if t.status == "completed" and t.trial_id.endswith("-r1")
        }
        assert {a for a in aborted if a[0] == pid} <= retried, (aborted, retried)
    assert aborted, "no trial was aborted by the e-stop"
    with HistoryStore(clinic.history_path) as store:
        assert [(c.engaged, c.by) for c in store.estop_commands()] == [
            (True, "coordinator.local"),
            (False, "coordinator.local"),
        ]
        assert store.estop_commands()[0].reason == "patient distress"
        assert {e.station_id for e in store.estop_events(estop_id)} == {s for s, _ in STATIONS}
        assert all(e.safe_after_s is not None for e in store.estop_events(estop_id))
        state = store.estop_state()
        assert not state.engaged and state.estop_id == estop_id


def test_a_block_session_waits_for_resume_instead_of_failing(tmp_path):
    clinic_file = write_clinic_file(tmp_path / "clinic", name="block", stations=[STATIONS[0]])
    clinic = load_config(clinic_file)
    with HistoryStore(clinic.history_path) as store:
        store.put_patient(
            PatientRecord(patient_id="p1", fugl_meyer=30, simulation=THERADRIVE_STROKE_ARM)
        )
    plan = SessionPlan(
        session_id="block-1", patient_id="p1", station_id="td1", task="tracking",
        mode="position_adaptive", trials=3, trial_duration_s=8.0, seed=2,
    )  # fmt: skip
    procs = ClinicProcesses(clinic_file, tmp_path / "logs")
    procs.start_core()
    procs.start("td1", "station", "run", "td1")
    keys = ClinicKeys(clinic.name)
    try:
        with open_session(clinic, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.name)
            watch = _Watch(session, keys, session_id=plan.session_id)
            client.wait_until_alive({"history/main", "scheduler/main", "station/td1"}, 120)
            follower = client.follow(
                plan.session_id, {"p1"}, on_trial=lambda _r: None, on_event=lambda _e: None
            )
            assert client.submit(plan).accepted
            wait_for(lambda: watch.running(), 60, "the first trial to run")
            engage = client.engage_estop("coordinator.test", reason="test")
            wait_for(lambda: watch.named("paused"), 30, "the pause")
            wait_for(lambda: any(t.abort_reason == "estop" for t in watch.trials.values()), 30,
                     "the aborted trial")  # fmt: skip
            client.release_estop("coordinator.test")
            wait_for(lambda: watch.status["td1"].state == "idle", 10, "the release")
            release_at = time.monotonic()
            time.sleep(_QUIET_S)
            assert watch.running_at < release_at, "a trial started on release"
            assert not watch.named("abandoned") and follower.wait(0) is None
            assert client.resume(plan.session_id).accepted
            final = follower.wait(120)
            follower.close()
            assert final is not None and final.event == "completed", watch.events[-5:]

            # The scheduler hears each result from its station, the history on its own
            # arrival: the last one may be stored a few ms after "completed" (a CI run read
            # the history first and missed it).
            def completed() -> Counter[int]:
                trials = client.history("p1", session_id=plan.session_id).trials
                return Counter(t.trial_index for t in trials if t.status == "completed")

            wait_for(lambda: len(completed()) == plan.trials, 10, "every trial in the history")
            history = client.history("p1", session_id=plan.session_id)
    finally:
        codes = procs.stop_all()
    assert all(code == 0 for code in codes.values()), codes
    done = Counter(t.trial_index for t in history.trials if t.status == "completed")
    assert done == Counter(range(plan.trials)), done
    aborted = [t for t in history.trials if t.status == "aborted"]
    assert aborted and all(t.abort_reason == "estop" for t in aborted), aborted
    assert engage.estop_id in {e.estop_id for e in watch.safety}
