"""The fault matrix of issue 12, mid clinic session: three Theradrive stations, two patients,
every process its own `rehab-gym` subprocess over real Zenoh.

1. SIGKILL, in turn, of the router, the history service, the scheduler, a station and the
   dashboard, each restarted (as `up` would) before the next fault.
2. SIGSTOP of each of them for 10 s, then SIGCONT, in turn.
3. A partition between a station and the router, each in its own network namespace (as
   root): the station's veth down for 3 s, then for 60 s.

Time to safe state is measured from the fault (SIGKILL/SIGSTOP of the router or the scheduler,
the veth down) to the stamp of the station's `scheduler_link_lost` safety event (taken at the
tick its loop put the device in its safe state; same host clock), and bounded by
`SAFE_BOUND_S`. Time to recover runs from the restart, SIGCONT or link up to the end of the
first trial that started after it and completed.

One clinic session per kind of fault, the faults applied in turn. Each session ends with every
planned trial completed exactly once per patient (aborted attempts are retried as `-r1`...),
the session completed, and the coordinator seeing what happened: `clinic status` answers after
each fault, and the history holds the safety and session events. What was measured is printed
as one parseable line per case: `FAULT <case> lost=.. dup=.. safe_p50_s=.. safe_p99_s=..
recover_s=..` (`pytest -s` shows them).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from gym_core.bus import open_session
from gym_core.client import ClinicClient
from gym_core.clinic import free_port, run_session, write_clinic_file
from gym_core.config import ClinicConfig, load_config
from gym_core.demo import THERADRIVE_STROKE_ARM
from gym_core.history import HistoryStore
from gym_core.outbox import Outbox
from protocols import (
    ClinicSessionPlan,
    PatientRecord,
    SafetyEvent,
    SessionEvent,
    StationStatus,
    TrialResult,
    decode,
)
from scheduler.schedule import RETRYABLE_ABORTS

from .procs import ClinicProcesses, cli_in, ip, network_namespaces, wait_for

# Each test kills or stops five processes in turn and waits for the session to finish (up to
# 600 s); on a loaded 2-core machine the SIGSTOP round took 312-368 s (113 s on a quiet one).
pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

STATIONS = ("td-1", "td-2", "td-3")
PATIENTS = (
    PatientRecord(patient_id="p1", fugl_meyer=25, simulation=THERADRIVE_STROKE_ARM),
    PatientRecord(patient_id="p2", fugl_meyer=40, simulation=THERADRIVE_STROKE_ARM),
)
#: The stations' fast clock, paced (`fast_speed_limit`): a trial's wall length is then known
#: (TRIAL_S / PACE), whatever else loads the machine, and a running station takes a fraction
#: of a core instead of a whole one (its tick runs 30-35x real time here). Unpaced, the two
#: patients' trials held both cores for the whole session, slowing the tests that ran beside
#: this module as much as themselves.
PACE = 5.0
#: Simulated seconds per trial: 4 s of wall time, long enough for a fault to land in it and
#: for the stations' watchdog (1 s) to fire before it ends.
TRIAL_S = 20.0
#: The partition's trials (6 s of wall time): found running through the history's file, the
#: cut comes 0.3 s later, and the watchdog fires a second after that.
PARTITION_TRIAL_S = 30.0
#: The stations' `scheduler_timeout_s` (the default), the heartbeat's period, one watchdog
#: check, and the bus and scheduling on a loaded 2-core machine (as test_supervision.py).
SAFE_BOUND_S = 1.0 + 0.05 + 0.01 + 0.5
_CLI = [sys.executable, "-m", "gym_core.cli"]
_ARGS = {
    "router": ("router", "run"),
    "history": ("history", "serve"),
    "scheduler": ("scheduler", "run"),
    **{sid: ("station", "run", sid) for sid in STATIONS},
}


def _plan(session_id: str, practice_trials: int) -> ClinicSessionPlan:
    return ClinicSessionPlan(
        session_id=session_id, patients=tuple(p.patient_id for p in PATIENTS), stations=STATIONS,
        tasks=("theradrive/tracking",), practice_trials=practice_trials, test_trials=1,
        trial_duration_s=TRIAL_S, seed=7,
    )  # fmt: skip


def _wall(stamp: str) -> float:
    return datetime.fromisoformat(stamp).timestamp()


@dataclass
class _Case:
    """One fault as applied: when (wall clock, as the stations stamp their records)."""

    name: str
    at: float
    healed: float = 0.0
    #: Times the fault was applied before this one and stopped no trial (`_apply`).
    missed: int = 0
    #: When the next fault was applied (`_one_after_another`): what comes later is its own.
    until: float = math.inf
    notes: dict[str, object] = field(default_factory=dict)


# -- measuring ------------------------------------------------------------------------------


def _settles(trial: TrialResult) -> bool:
    """Completed, or ended for good by the device's own safety (a torque-limiter trip is the
    patient's outcome, not re-run); an abort a fault caused is retried as `-r1`..."""
    return trial.status == "completed" or not trial.abort_reason.startswith(RETRYABLE_ABORTS)


def _lost_and_duplicated(
    trials: list[TrialResult], heard: list[TrialResult], per_patient: int
) -> tuple[int, int]:
    """(lost, duplicated) trials of one session: a planned index not settled, settled twice
    (or beyond the plan), or a completed result a station filed that the history lacks."""
    lost = dup = 0
    for patient in PATIENTS:
        mine = [t for t in trials if t.patient_id == patient.patient_id]
        settled = Counter(t.trial_index for t in mine if _settles(t))
        lost += sum(1 for index in range(per_patient) if index not in settled)
        dup += sum(n - 1 for n in settled.values()) + sum(1 for i in settled if i >= per_patient)
    stored = {t.trial_id for t in trials}
    lost += sum(1 for t in heard if t.status == "completed" and t.trial_id not in stored)
    dup += len(trials) - len(stored)
    return lost, dup


def _percentiles(values: list[float]) -> str:
    if not values:
        return "safe_p50_s=n/a safe_p99_s=n/a"
    p50, p99 = np.percentile(values, [50, 99])
    return f"safe_p50_s={p50:.3f} safe_p99_s={p99:.3f} safe_n={len(values)}"


def _safe_after(
    case: _Case, safety: list[SafetyEvent], *, station: str | None = None
) -> list[float]:
    """Fault to safe state of each station whose trial the fault stopped (its safety event's
    stamp, taken at the tick the loop put the device in its safe state)."""
    return [
        _wall(e.at) - case.at
        for e in safety
        if e.reason == "scheduler_link_lost"
        and case.at <= _wall(e.at) <= min(max(case.healed, case.at) + 5.0, case.until)
        and station in (None, e.station_id)
    ]


def _one_after_another(cases: list[_Case]) -> None:
    """Bound each case's window by the next fault: a session that goes on at once (a trial
    on the same station 4 s after the link came back) can bring the next cut inside it."""
    for case, after in itertools.pairwise(cases):
        case.until = after.at


def _recovered_after(
    case: _Case, trials: list[TrialResult], *, station: str | None = None
) -> float | None:
    """Healing (restart, SIGCONT, link up) to the end of the first trial that started after it
    and completed: the session goes on."""
    ends = [
        _wall(t.ended_at)
        for t in trials
        if t.status == "completed" and _wall(t.started_at) >= case.healed
        and station in (None, t.station_id)
    ]  # fmt: skip
    return min(ends) - case.healed if ends else None


def _report(case: _Case, lost: int, dup: int, safe: list[float], recover: float | None) -> str:
    recover_text = "n/a" if recover is None else f"{recover:.2f}"
    extra = "".join(f" {k}={v}" for k, v in case.notes.items())
    line = f"FAULT {case.name} lost={lost} dup={dup} {_percentiles(safe)} recover_s={recover_text}"
    line += f" missed={case.missed}{extra}"
    print(line)
    return line


# -- the clinic on loopback -----------------------------------------------------------------


class _Clinic:
    """Router, history, scheduler, three stations and a dashboard, each a process."""

    def __init__(self, tmp_path: Path) -> None:
        self.file = write_clinic_file(
            tmp_path / "clinic",
            name="matrix",
            stations=[(sid, "theradrive") for sid in STATIONS],
            fast_speed_limit=PACE,
        )
        self.config: ClinicConfig = load_config(self.file)
        with HistoryStore(self.config.history_path) as store:
            for patient in PATIENTS:
                store.put_patient(patient)
        self.recording = tmp_path / "session.rrd"
        self.args = {**_ARGS, "dashboard": ("dashboard", "--save", str(self.recording))}
        self.procs = ClinicProcesses(self.file, tmp_path / "logs")
        for name, args in self.args.items():
            self.procs.start(name, *args)
        self.statuses: dict[str, tuple[float, StationStatus]] = {}
        self.started: dict[str, float] = {}
        self.heard: list[TrialResult] = []
        self.events: list[SessionEvent] = []

    def on_status(self, sample) -> None:  # type: ignore[no-untyped-def]
        status = decode(sample.payload.to_bytes(), StationStatus)
        _, before = self.statuses.get(status.station_id, (0.0, None))
        started = before is None or (before.trial_id, before.state) != (status.trial_id, "running")
        if status.state == "running" and started:
            self.started[status.station_id] = time.monotonic()
        self.statuses[status.station_id] = (time.monotonic(), status)

    def just_started(self, station: str | None = None) -> bool:
        """Whether a station (any, if None) started a trial in the last 0.3 s, still running."""
        now = time.monotonic()
        return any(
            status.state == "running" and now - at < 0.3 and now - self.started.get(sid, 0) < 0.3
            for sid, (at, status) in list(self.statuses.items())
            if station in (None, sid)
        )

    def restart(self, name: str) -> None:
        self.procs.start(name, *self.args[name])

    def status_cli(self) -> dict:  # type: ignore[type-arg]
        """`rehab-gym clinic status --json`, as a coordinator would run it."""
        done = subprocess.run(
            [*_CLI, "clinic", "status", "-c", str(self.file), "--json"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    def every_process(self) -> set[str]:
        return {"history/main", "scheduler/main", "dashboard/main"} | {
            f"station/{s}" for s in STATIONS
        }


def _run_matrix(
    tmp_path: Path,
    session_id: str,
    practice: int,
    faults: Callable[[_Clinic, ClinicClient], list[_Case]],
) -> tuple[_Clinic, list[_Case], list[TrialResult], list[SafetyEvent]]:
    """Run one clinic session with `faults` applied in a thread; the histories at its end."""
    clinic = _Clinic(tmp_path)
    plan = _plan(session_id, practice)
    cases: list[_Case] = []
    failures: list[BaseException] = []
    try:
        with open_session(clinic.config, "coordinator.test", wait_s=30) as session:
            client = ClinicClient(session, clinic.config.name)
            status_sub = session.declare_subscriber(
                client.keys.station("*", "status"), clinic.on_status
            )
            client.wait_until_alive(clinic.every_process(), 180)

            def chaos() -> None:
                try:
                    cases.extend(faults(clinic, client))
                except BaseException as err:  # reported by the test thread
                    failures.append(err)

            thread = threading.Thread(target=chaos, daemon=True)
            thread.start()
            outcome = run_session(
                client,
                plan,
                on_trial=clinic.heard.append,
                on_event=clinic.events.append,
                timeout_s=600,
            )
            thread.join(timeout=120)
            status_sub.undeclare()
            if failures:
                raise failures[0]
            final = outcome.final
            assert final is not None and final.event == "completed", clinic.events[-4:]
            after = clinic.status_cli()
            assert clinic.every_process() <= set(after["alive"]), after["alive"]
    finally:
        codes = clinic.procs.stop_all()
    assert all(code == 0 for code in codes.values()), codes
    with HistoryStore(clinic.config.history_path) as store:
        safety = store.safety_events()
    return clinic, cases, list(outcome.trials), safety


def _session_events(config: ClinicConfig, session_id: str) -> list[SessionEvent]:
    with sqlite3.connect(config.history_path) as db:
        rows = db.execute(
            "SELECT event FROM session_events WHERE session_id = ? ORDER BY seq", (session_id,)
        )
        return [SessionEvent.model_validate_json(row[0]) for row in rows]


def _check_and_report(
    clinic: _Clinic, cases: list[_Case], trials, safety, per_patient: int, *, safe_for: set[str]
) -> None:  # type: ignore[no-untyped-def]
    _one_after_another(cases)
    lost, dup = _lost_and_duplicated(trials, clinic.heard, per_patient)
    trips = sorted(t.trial_id for t in trials if t.status == "aborted" and _settles(t))
    for case in cases:
        safe = _safe_after(case, safety) if case.name.split("-")[-1] in safe_for else []
        if case.name == "sigstop-td-2":
            # A stopped process cannot act: its watchdog fires at the first tick after SIGCONT.
            held = [x + case.at - case.healed for x in _safe_after(case, safety, station="td-2")]
            case.notes["safe_after_sigcont_s"] = [round(x, 3) for x in held]
        _report(case, lost, dup, safe, _recovered_after(case, trials))
    walls = [_wall(t.ended_at) - _wall(t.started_at) for t in trials if t.status == "completed"]
    print(
        f"FAULT-SESSION {trials[0].session_id} trials={len(trials)} device_safety_trips={trips}"
        f" trial_wall_s_min={min(walls):.2f} trial_wall_s_p50={np.median(walls):.2f}"
    )
    assert (lost, dup) == (0, 0), (lost, dup)
    # Every attempt a fault aborted was run again under a retry id.
    faulted = {(t.patient_id, t.trial_index) for t in trials if not _settles(t)}
    retried = {
        (t.patient_id, t.trial_index) for t in trials if _settles(t) and "-r" in t.trial_id[-4:]
    }
    assert faulted <= retried, (faulted, retried)
    for case in cases:
        if case.name.split("-")[-1] in safe_for:
            safe = _safe_after(case, safety)
            assert safe, f"{case.name}: no station reached its safe state (no trial was running?)"
            assert max(safe) <= SAFE_BOUND_S, (case.name, safe)
        assert _recovered_after(case, trials) is not None, f"{case.name}: no trial after it"


def _check_interruptions(config: ClinicConfig, session_id: str, faults: int) -> None:
    """The coordinator is told what happened, once: a fault can cost each patient at most
    one interrupted attempt (the trial it was running), each reported by one event."""
    events = _session_events(config, session_id)
    named = Counter(e.detail for e in events if e.event == "interrupted")
    print(f"FAULT-EVENTS {session_id} interrupted={dict(named)}")
    assert named, "no fault interrupted a trial"
    assert sum(named.values()) <= len(PATIENTS) * faults, named


# -- 1. SIGKILL -----------------------------------------------------------------------------

#: How long each killed process stays dead: past the stations' watchdog (1 s) and the lease.
_DEAD_S = {"router": 2.5, "history": 2.5, "scheduler": 2.5, "td-2": 3.0, "dashboard": 1.0}


def _wait_for_next_trial(clinic: _Clinic, since: float, timeout_s: float = 120) -> None:
    wait_for(
        lambda: any(t.status == "completed" and _wall(t.started_at) >= since for t in clinic.heard),
        timeout_s,
        "a trial started after the fault to complete",
    )


def _all_back(clinic: _Clinic, client: ClinicClient, case: _Case) -> None:
    """Every process's liveliness token is seen again, and `clinic status` shows them all."""
    every, seen = clinic.every_process(), [set()]

    def back() -> bool:
        seen[0] = client.alive()
        return every <= seen[0]

    try:
        wait_for(back, 30, "every process alive again")
    except AssertionError:
        raise AssertionError(f"{case.name}: not alive 30 s later: {every - seen[0]}") from None
    case.notes["all_alive_s"] = round(time.time() - case.healed, 2)
    status = clinic.status_cli()
    assert every <= set(status["alive"]), (case.name, status["alive"])


#: The faults each running trial's scheduler watchdog must answer with its safe state.
_WATCHED = ("router", "scheduler")
#: Times a watched fault is applied, at most, to land it on a trial the watchdog can stop.
_ATTEMPTS = 3


def _stopped_a_trial(clinic: _Clinic, case: _Case) -> bool:
    """Whether a trial's result says the fault stopped it (`scheduler_link_lost`)."""
    return any(
        t.abort_reason == "scheduler_link_lost"
        and case.at <= _wall(t.ended_at) <= max(case.healed, case.at) + 5.0
        for t in list(clinic.heard)
    )


def _apply(
    clinic: _Clinic, client: ClinicClient, name: str, label: str, fault: Callable[[_Case], None]
) -> _Case:
    """Apply `fault` to process `name` as a trial starts; wait until the session goes on.

    A watched fault that stopped no trial is applied again: the simulated stroke arm trips
    the crank's speed cap within the first second of some trials (the device's own safety,
    before the 1 s watchdog), and a fault that landed on such a trial, while the other
    patient's ended by itself, showed nothing (a local run and a CI run both did). How often
    that happened is in the case's `missed` note.
    """
    station = name if name in STATIONS else None
    missed = 0
    while True:
        wait_for(lambda: clinic.just_started(station), 120, f"a trial starting ({name})")
        case = _Case(label, at=time.time(), missed=missed)
        fault(case)
        _wait_for_next_trial(clinic, case.healed)
        _all_back(clinic, client, case)
        if name not in _WATCHED or _stopped_a_trial(clinic, case) or missed + 1 == _ATTEMPTS:
            return case
        missed += 1


def _applied(cases: list[_Case]) -> int:
    """How many faults were applied, those applied again included."""
    return sum(1 + case.missed for case in cases)


def _kill_each(clinic: _Clinic, client: ClinicClient) -> list[_Case]:
    cases = []
    wait_for(lambda: len(clinic.heard) >= 2, 180, "two finished trials")
    for name, dead_s in _DEAD_S.items():

        def kill(case: _Case, name: str = name, dead_s: float = dead_s) -> None:
            clinic.procs.kill(name)
            time.sleep(dead_s)
            clinic.restart(name)
            case.healed = time.time()
            if name == "dashboard":
                client.wait_until_alive({"dashboard/main"}, 60)
                case.notes["dashboard_back_s"] = round(time.time() - case.healed, 2)

        case = _apply(clinic, client, name, f"sigkill-{name}", kill)
        cases.append(case)
    return cases


def test_sigkill_of_each_process_in_turn_mid_session(tmp_path: Path) -> None:
    practice = 16
    clinic, cases, trials, safety = _run_matrix(tmp_path, "kill-1", practice, _kill_each)
    per_patient = practice + 2
    _check_and_report(clinic, cases, trials, safety, per_patient, safe_for={"router", "scheduler"})
    events = _session_events(clinic.config, "kill-1")
    assert any(e.event == "interrupted" and "td-2" in e.detail for e in events), events
    assert any(e.event == "resumed" for e in events)  # the restarted scheduler took it up
    assert clinic.recording.stat().st_size > 0
    _check_interruptions(clinic.config, "kill-1", _applied(cases))


# -- 2. SIGSTOP -----------------------------------------------------------------------------

_STOPPED_S = 10.0


def _stop_each(clinic: _Clinic, client: ClinicClient) -> list[_Case]:
    cases = []
    wait_for(lambda: len(clinic.heard) >= 2, 180, "two finished trials")
    for name in ("router", "history", "scheduler", "td-2", "dashboard"):
        proc = clinic.procs.procs[name]

        def stop(case: _Case, proc: subprocess.Popen[bytes] = proc) -> None:
            proc.send_signal(signal.SIGSTOP)
            time.sleep(_STOPPED_S)
            proc.send_signal(signal.SIGCONT)
            case.healed = time.time()

        case = _apply(clinic, client, name, f"sigstop-{name}", stop)
        assert proc.poll() is None, f"{name} exited after SIGCONT"
        cases.append(case)
    return cases


def test_sigstop_of_each_process_for_10_s_mid_session(tmp_path: Path) -> None:
    # Enough trials to outlast the five stops: with 20, a loaded clean-clone run finished the
    # session before the station's turn came, and waited for a trial that never started.
    practice = 30
    clinic, cases, trials, safety = _run_matrix(tmp_path, "stop-1", practice, _stop_each)
    _check_and_report(clinic, cases, trials, safety, practice + 2, safe_for={"router", "scheduler"})
    _check_interruptions(clinic.config, "stop-1", _applied(cases))


# -- 3. a network partition -----------------------------------------------------------------

_HUB = "10.78.0.1"


@pytest.fixture
def hosts() -> Iterator[dict[str, str]]:
    """A hub namespace and one per station, each station's veth on the hub's bridge."""
    with network_namespaces(STATIONS, subnet="10.78.0") as names:
        yield names


class _Split:
    """The enrolled clinic across namespaces, seen only through files and the hub's CLI."""

    def __init__(self, hosts: dict[str, str], tmp_path: Path) -> None:
        self.hosts = hosts
        endpoint = f"tcp/{_HUB}:{free_port()}"
        self.file = tmp_path / "clinic.toml"
        stations = "".join(
            f'[[stations]]\nid = "{s}"\ndevice = "theradrive"\nclock = "fast"\n'
            f"fast_speed_limit = {PACE}\n"
            for s in STATIONS
        )
        self.file.write_text(
            f'name = "split"\ndata_dir = "data"\n[bus]\nrouter_listen = ["{endpoint}"]\n'
            f'connect = ["{endpoint}"]\n{stations}'
        )
        self.config = load_config(self.file)
        self.cfg = ["-c", str(self.file)]
        subprocess.run([*_CLI, "security", "init", *self.cfg], check=True, capture_output=True)
        with HistoryStore(self.config.history_path) as store:
            for patient in PATIENTS:
                store.put_patient(patient)
        self.logs = tmp_path / "logs"
        self.logs.mkdir()
        hub = hosts["hub"]
        self.procs = [
            cli_in(hub, *_ARGS[n], *self.cfg, log=self.logs / f"{n}.log")
            for n in ("router", "history", "scheduler")
        ]
        self.procs += [
            cli_in(hosts[s], *_ARGS[s], *self.cfg, log=self.logs / f"{s}.log") for s in STATIONS
        ]

    def hub_cli(self, *args: str, timeout_s: float = 60) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["ip", "netns", "exec", self.hosts["hub"], *_CLI, *args, *self.cfg],
            capture_output=True, text=True, timeout=timeout_s,
        )  # fmt: skip

    def status(self) -> dict | None:  # type: ignore[type-arg]
        done = self.hub_cli("clinic", "status", "--json")
        return json.loads(done.stdout) if done.returncode == 0 else None

    def db(self, sql: str, *params: object) -> list[tuple]:  # type: ignore[type-arg]
        uri = f"file:{self.config.history_path}?mode=ro"
        with sqlite3.connect(uri, uri=True, timeout=10) as db:
            return db.execute(sql, params).fetchall()

    def running_on(self, station: str) -> str | None:
        """A trial commanded to `station` that has no result yet (it is running)."""
        rows = self.db(
            "SELECT trial_id FROM commanded_trials WHERE station_id = ? "
            "AND trial_id NOT IN (SELECT trial_id FROM trials)", station,
        )  # fmt: skip
        return rows[0][0] if rows else None

    def pending(self, station: str) -> tuple[int, int]:
        box = Outbox(self.config.data_dir / "stations" / station / "outbox.sqlite")
        try:
            return len(box), box.pending_events()
        finally:
            box.close()

    def stop(self) -> None:
        for proc in self.procs:
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def _partition(split: _Split, station: str, down_s: float, case: _Case) -> None:
    """Cut the station's veth for `down_s` in the middle of one of its trials."""
    ns, dev = split.hosts[station], split.hosts[f"dev:{station}"]
    trial = wait_for(lambda: split.running_on(station), 180, f"a trial running on {station}")
    time.sleep(0.3)
    case.at = time.time()
    ip("-n", ns, "link", "set", dev, "down")
    time.sleep(down_s)
    ip("-n", ns, "link", "set", dev, "up")
    case.healed = time.time()
    # The station's aborted result waited in its outbox: delivered once the link is back.
    wait_for(
        lambda: split.db("SELECT 1 FROM trials WHERE trial_id = ?", trial),
        120,
        f"{trial} delivered",
    )
    case.notes["delivered_s"] = round(time.time() - case.healed, 2)
    wait_for(lambda: split.pending(station) == (0, 0), 60, f"{station}'s outbox to drain")
    case.notes["drained_s"] = round(time.time() - case.healed, 2)
    status = wait_for(
        lambda: (s := split.status()) and f"station/{station}" in s["alive"] and s, 90, "status"
    )
    case.notes["state_after"] = status["stations"][station]["state"]  # type: ignore[index]


@pytest.mark.timeout(480)
@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None,
    reason="network namespaces need root and iproute2",
)
def test_a_station_partitioned_from_the_router_for_3_s_then_60_s(hosts, tmp_path: Path) -> None:
    split = _Split(hosts, tmp_path)
    practice = 14
    plan = tmp_path / "plan.toml"
    plan.write_text(
        'session_id = "split-1"\npatients = ["p1", "p2"]\n'
        f"stations = {json.dumps(list(STATIONS))}\n"
        f'tasks = ["theradrive/tracking"]\npractice_trials = {practice}\ntest_trials = 1\n'
        f"trial_duration_s = {PARTITION_TRIAL_S}\nseed = 7\n"
    )
    cases = [_Case("partition-3s", at=0.0), _Case("partition-60s", at=0.0)]
    every = {"history/main", "scheduler/main", *(f"station/{s}" for s in STATIONS)}
    run = None
    try:
        wait_for(lambda: (s := split.status()) and every <= set(s["alive"]), 180, "the clinic up")
        run = subprocess.Popen(
            ["ip", "netns", "exec", hosts["hub"], *_CLI, "session", "run", str(plan),
             *split.cfg, "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        _partition(split, "td-1", 3.0, cases[0])
        _partition(split, "td-1", 60.0, cases[1])
        out, err = run.communicate(timeout=300)
        assert run.returncode == 0, err[-2000:]
        trials = [TrialResult.model_validate(t) for t in json.loads(out)]
    finally:
        if run is not None and run.poll() is None:
            run.kill()
        split.stop()
    with HistoryStore(split.config.history_path) as store:
        safety = store.safety_events()
    lost, dup = _lost_and_duplicated(trials, [], practice + 2)
    _one_after_another(cases)
    for case in cases:
        safe = _safe_after(case, safety, station="td-1")
        _report(case, lost, dup, safe, _recovered_after(case, trials, station="td-1"))
    assert (lost, dup) == (0, 0)
    for case in cases:
        safe = _safe_after(case, safety, station="td-1")
        assert len(safe) == 1 and safe[0] <= SAFE_BOUND_S, (case.name, safe)
        assert case.notes["state_after"] in ("safe", "idle", "running"), case.notes
    events = _session_events(split.config, "split-1")
    assert any(e.event == "interrupted" and "td-1" in e.detail for e in events), events
    _check_interruptions(split.config, "split-1", len(cases))
