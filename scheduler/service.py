"""The scheduler process: takes session requests and runs them on the stations over Zenoh.

Two kinds of session: a fixed block (one patient, one station; `block_session`) and a clinic
session (several patients rotating through several stations under ADAPT's adaptive schedule;
`clinic_session`). Accepted plans are kept in the scheduler's own file, and progress in the
patient history, so a scheduler killed mid-session resumes every running session when it
starts again, without losing a trial or running one twice.

An e-stop engage pauses every running session, and a release restarts none (ISO 13850): each
stays paused until a coordinator asks `session resume` (refused while the e-stop is engaged).
A coordinator may abort a session (`session abort`), and list every session the scheduler
accepted (`session list`, on `scheduler/list`).
A scheduler that starts while the clinic's e-stop is engaged resumes its sessions paused.
Session events are filed in the scheduler's outbox before they are published and resent until
the history acknowledges each (`scheduler.event_outbox`): none is lost while it is down.
"""

from __future__ import annotations

import logging
import threading

import zenoh

from gym_core.bus import open_session
from gym_core.config import ClinicConfig
from gym_core.errors import GymError, ProtocolError, TransportError
from gym_core.processes import stop_on_signals, wait_until_stopped
from gym_core.toml_errors import field_path
from protocols import (
    ClinicKeys,
    ClinicSessionPlan,
    ClinicSessionRequest,
    PatientProgress,
    PauseRequest,
    SessionAbortRequest,
    SessionList,
    SessionPlan,
    SessionReply,
    SessionRequest,
    SessionResumeRequest,
    SessionSummary,
    decode_one_of,
    encode,
)
from protocols.codec import guarded_callback

from .block_session import run_block_session
from .clinic_session import ClinicSessionRunner
from .event_outbox import RESEND_PERIOD_S
from .link import EStopGate, StationLink
from .plan_check import plan_problems
from .session_store import AnyPlan, SessionStore, StorageError

__all__ = ["HEARTBEAT_PERIOD_S", "SchedulerService", "run_scheduler"]

log = logging.getLogger(__name__)

#: How often the scheduler says it is alive (`scheduler/heartbeat`); the stations' watchdog
#: (`scheduler_timeout_s`, 1 s by default) misses 20 beats before it acts.
HEARTBEAT_PERIOD_S = 0.05


class SchedulerService:
    """Runs every accepted session in its own thread; a station or patient is in one at a time."""

    def __init__(self, clinic: ClinicConfig, session: zenoh.Session) -> None:
        self._clinic = clinic
        self._keys = keys = ClinicKeys(clinic.name)
        folder = clinic.data_dir / "scheduler"
        self._link = StationLink(session, keys, folder / "outbox.sqlite")
        self._store = SessionStore(folder / "sessions.sqlite")
        self._lock = threading.Lock()
        self._claims: dict[str, tuple[set[str], set[str]]] = {}
        self._runners: dict[str, ClinicSessionRunner] = {}
        self._gates: dict[str, EStopGate] = {}
        self._threads: list[threading.Thread] = []
        self._handles = [
            session.declare_queryable(keys.sessions, self._on_request),
            session.declare_queryable(keys.patient("*", "schedule"), self._on_schedule_query),
            session.declare_queryable(keys.session_list, self._on_list),
            session.liveliness().declare_token(keys.alive("scheduler", "main")),
        ]
        self._heartbeat = session.declare_publisher(
            keys.scheduler_heartbeat, congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        # Its own thread: a session thread stuck on the history must not silence it; a hung
        # (SIGSTOPped) process silences it, which is what the stations' watchdog is for.
        self._beating = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
        self._beating.start()
        # Session events the history has not acknowledged (it was down, or the bus was):
        # resent from the outbox, those of an earlier run of this scheduler first.
        self._resending = threading.Thread(target=self._resend, name="event-resend", daemon=True)
        self._resending.start()
        for plan, paused in self._store.running():
            log.info("resuming session %s%s", plan.session_id, " (paused)" if paused else "")
            self._start(plan, paused=paused)

    def _beat(self) -> None:
        while not self._link.stopping.wait(HEARTBEAT_PERIOD_S):
            try:
                self._heartbeat.put(b"")
            except zenoh.ZError as err:  # the bus is going away: the stations' watchdog says so
                log.warning("heartbeat not sent: %s", err)

    def _resend(self) -> None:
        while not self._link.stopping.wait(RESEND_PERIOD_S):
            self._store.retry()  # what a refusing disk held: written once it takes it
            try:
                self._link.events.resend_due()
            except zenoh.ZError as err:  # the bus is going away: the events stay on file
                log.warning("session events not resent: %s", err)

    @property
    def rejections(self):  # type: ignore[no-untyped-def]
        """Messages this scheduler rejected, by reason."""
        return self._link.rejections

    # -- requests (Zenoh callbacks: decide and reply, never block) --------------------------

    @guarded_callback("sessions")
    def _on_request(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                raise ProtocolError("session request has no payload")
            request = decode_one_of(
                query.payload,
                (
                    SessionRequest,
                    ClinicSessionRequest,
                    PauseRequest,
                    SessionResumeRequest,
                    SessionAbortRequest,
                ),
            )
            if isinstance(request, PauseRequest):
                reply = self._pause(request)
            elif isinstance(request, SessionAbortRequest):
                reply = self._abort(request)
            elif isinstance(request, SessionResumeRequest):
                reply = self._resume(request.session_id)
            else:
                reply = self._accept(request.plan)
        except (ProtocolError, ValueError) as err:
            self._link.rejections.reject("sessions", err)
            reply = SessionReply(accepted=False, reason=str(err))
        query.reply(query.key_expr, encode(reply))

    def _accept(self, plan: AnyPlan) -> SessionReply:
        stations, patients = _claims(plan)
        # What `rehab-gym plan check` tells a coordinator first; a plan sent another way is
        # refused here, at once, rather than abandoned after its first trial.
        table = plan.model_dump(mode="json")
        if problems := plan_problems(table, self._clinic):
            reason = "; ".join(f"{field_path(loc, table)}: {message}" for loc, message in problems)
            return SessionReply(accepted=False, reason=reason)
        # The check and the claim in one lock section: two concurrent requests for one
        # station or patient must not both pass the check before either claims.
        with self._lock:
            if plan.session_id in self._claims:
                return SessionReply(accepted=True, reason="already running")
            taken = [c for c in self._claims.values() if c[0] & stations or c[1] & patients]
            if taken:
                return SessionReply(
                    accepted=False, reason="a station or patient is already in a session"
                )
            try:
                self._store.accept(plan)
            except StorageError as err:
                return SessionReply(accepted=False, reason=str(err))
            self._claim(plan, paused=False)
        self._launch(plan)
        return SessionReply(accepted=True)

    def _pause(self, request: PauseRequest) -> SessionReply:
        runner = self._runners.get(request.session_id)
        if runner is None or not runner.set_paused(request.patient_id, request.paused):
            return SessionReply(
                accepted=False, reason="no such patient in a running clinic session"
            )
        return SessionReply(accepted=True)

    def _resume(self, session_id: str) -> SessionReply:
        """Resume a session the e-stop paused, once the e-stop is released."""
        with self._link.changed:
            if self._link.estop_engaged:
                return SessionReply(
                    accepted=False,
                    reason=f"the e-stop is still engaged ({self._link.estop_detail}): "
                    "release it first (rehab-gym estop release)",
                )
            gate = self._gates.get(session_id)
        if gate is None:
            return SessionReply(accepted=False, reason=f"no running session {session_id!r}")
        if not gate.resume():
            return SessionReply(
                accepted=False, reason=f"session {session_id} is not paused by the e-stop"
            )
        log.warning("session %s resumed by a coordinator", session_id)
        return SessionReply(accepted=True)

    def _abort(self, request: SessionAbortRequest) -> SessionReply:
        """End a running or paused session; its running trials are aborted meanwhile."""
        with self._lock:
            gate = self._gates.get(request.session_id)
        if gate is None or gate.aborted:
            return SessionReply(
                accepted=False, reason=f"no running or paused session {request.session_id!r}"
            )
        detail = "aborted by a coordinator" + (f": {request.reason}" if request.reason else "")
        gate.abort(detail)
        log.warning("session %s %s", request.session_id, detail)
        # Asking the stations blocks on their answers: not in this Zenoh callback.
        threading.Thread(
            target=self._link.abort_trials, args=(request.session_id, detail), daemon=True
        ).start()
        return SessionReply(accepted=True)

    @guarded_callback("list")
    def _on_list(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, encode(SessionList(sessions=tuple(self._summaries()))))

    def _summaries(self) -> list[SessionSummary]:
        """Every session on record, with what this process knows of its progress."""
        summaries = []
        for plan, running, paused, outcome in self._store.every():
            gate = self._gates.get(plan.session_id)
            runner = self._runners.get(plan.session_id)
            patients = []
            for pid in sorted(_claims(plan)[1], key=_plan_order(plan)):
                event = self._link.last_events.get((plan.session_id, pid))
                progress = runner.progress(pid) if runner is not None else {}
                if not progress and event is not None:
                    progress = {"trials_done": event.trials_done,
                                "trials_planned": event.trials_planned}  # fmt: skip
                patients.append(
                    PatientProgress(
                        patient_id=pid,
                        paused=runner is not None and runner.paused(pid),
                        last_event=event.event if event else "",
                        detail=event.detail if event else "",
                        **progress,
                    )
                )
            held = gate.paused if gate is not None else paused
            state = "done" if not running else "paused" if held else "running"
            summaries.append(
                SessionSummary(
                    session_id=plan.session_id,
                    plan_kind="clinic" if isinstance(plan, ClinicSessionPlan) else "block",
                    state=state,
                    stations=tuple(sorted(_claims(plan)[0])),
                    patients=tuple(patients),
                    outcome=outcome,
                )
            )
        return summaries

    @guarded_callback("schedule")
    def _on_schedule_query(self, query: zenoh.Query) -> None:
        patient_id = ClinicKeys.chunk(str(query.key_expr), -2)
        for runner in list(self._runners.values()):
            if (schedule := runner.schedule(patient_id)) is not None:
                query.reply(query.key_expr, encode(schedule))
                return
        query.reply_err(f"patient {patient_id} is in no running clinic session".encode())

    # -- sessions ---------------------------------------------------------------------------

    def _start(self, plan: AnyPlan, *, paused: bool = False) -> None:
        with self._lock:
            self._claim(plan, paused=paused)
        self._launch(plan)

    def _claim(self, plan: AnyPlan, *, paused: bool) -> None:
        """Occupy the plan's stations and patients (the caller holds `_lock`)."""
        patients = _claims(plan)[1]
        ordered = plan.patients if isinstance(plan, ClinicSessionPlan) else tuple(patients)
        self._claims[plan.session_id] = _claims(plan)
        self._gates[plan.session_id] = EStopGate(
            self._link,
            plan.session_id,
            ordered,
            paused=paused,
            on_change=lambda now: self._store.set_paused(plan.session_id, now),
        )

    def _launch(self, plan: AnyPlan) -> None:
        thread = threading.Thread(target=self._run, args=(plan,), daemon=True)
        self._threads.append(thread)
        thread.start()

    def _run(self, plan: AnyPlan) -> None:
        """Run a session to its end; it stays on record to resume only if we were stopped."""
        try:
            while not self._run_once(plan) and not self._link.stopping.wait(1.0):
                log.warning("session %s waits for the history service", plan.session_id)
            if not self._link.stopping.is_set():
                self._store.finish(plan.session_id, self._outcome(plan))
        finally:
            with self._lock:
                self._claims.pop(plan.session_id, None)
                self._runners.pop(plan.session_id, None)
                self._gates.pop(plan.session_id, None)

    def _run_once(self, plan: AnyPlan) -> bool:
        """False if the history service could not be reached (try again)."""
        try:
            gate = self._gates[plan.session_id]
            if isinstance(plan, SessionPlan):
                run_block_session(self._link, self._clinic, plan, gate=gate)
            else:
                runner = ClinicSessionRunner(self._link, self._clinic, plan, gate=gate)
                self._runners[plan.session_id] = runner
                runner.run()
        except TransportError:
            return False
        except GymError as err:
            log.error("session %s abandoned: %s", plan.session_id, err)
            for patient_id in _claims(plan)[1]:
                self._link.publish_event(plan.session_id, patient_id, "abandoned", detail=str(err))
        return True

    def _outcome(self, plan: AnyPlan) -> str:
        """How a session ended, from its patients' final events: "completed" if all did."""
        events = [self._link.last_events.get((plan.session_id, p)) for p in _claims(plan)[1]]
        abandoned = [e for e in events if e is not None and e.event == "abandoned"]
        if abandoned:
            return f"abandoned: {abandoned[0].detail}"
        return "completed" if all(e and e.event == "completed" for e in events) else "ended"

    def stop(self) -> None:
        """Stop issuing trials (running sessions stay on record and resume at next start)."""
        self._link.stop()
        self._beating.join(timeout=1.0)
        self._resending.join(timeout=1.0)
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._store.close()
        self._link.events.close()


def _claims(plan: AnyPlan) -> tuple[set[str], set[str]]:
    """The stations and patients a plan occupies."""
    if isinstance(plan, ClinicSessionPlan):
        return set(plan.stations), set(plan.patients)
    return {plan.station_id}, {plan.patient_id}


def _plan_order(plan: AnyPlan):  # type: ignore[no-untyped-def]
    """Sort key of a plan's patients: the order the plan lists them in."""
    order = plan.patients if isinstance(plan, ClinicSessionPlan) else (plan.patient_id,)
    return order.index


def run_scheduler(clinic: ClinicConfig) -> None:
    """Be the clinic's scheduler until signalled."""
    stop = stop_on_signals()
    with open_session(clinic, "scheduler.main", wait_s=30.0, stop=stop) as session:
        service = SchedulerService(clinic, session)
        log.info("scheduler ready for clinic %s", clinic.name)
        wait_until_stopped(stop)
        service.stop()
