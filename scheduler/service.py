"""The scheduler process: takes session requests and runs them on the stations over Zenoh.

A session's progress lives in the patient history, not in this process: on every (re)start of
a session the runner reads which trials of it are already stored and goes on from there, so a
killed station, or a killed and restarted scheduler, loses no trial and runs none twice. A
trial interrupted by a station crash is re-issued under the same trial id (nothing was stored
for it); one that the station aborted and filed is retried under a new id.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from gym_core.bus import open_session
from gym_core.config import ClinicConfig
from gym_core.errors import ProtocolError, TransportError
from gym_core.processes import stop_on_signals
from gym_core.runtime import utc_now
from protocols import (
    ClinicKeys,
    CommandReply,
    HistoryQuery,
    PatientHistory,
    RejectionCounter,
    SessionEvent,
    SessionPlan,
    SessionReply,
    SessionRequest,
    StartTrial,
    TrialResult,
    decode,
    encode,
)

from .schedule import BlockSchedule

__all__ = ["SchedulerService", "run_scheduler"]

log = logging.getLogger(__name__)

_QUERY_TIMEOUT_S = 5.0
_OUTBOX_GRACE_S = 1.5


class SchedulerService:
    """Runs every accepted session in its own thread; one session per station at a time."""

    def __init__(self, clinic: ClinicConfig, session: zenoh.Session) -> None:
        self._clinic = clinic
        self._session = session
        self._keys = keys = ClinicKeys(clinic.name)
        self.rejections = RejectionCounter()
        self._cond = threading.Condition()
        self._results: dict[str, TrialResult] = {}
        self._alive_stations: set[str] = set()
        self._busy_stations: set[str] = set()
        self._busy_patients: set[str] = set()
        self._threads: list[threading.Thread] = []
        self._stopping = threading.Event()
        self._handles = [
            session.declare_subscriber(keys.station("*", "trial"), self._on_trial),
            session.liveliness().declare_subscriber(
                keys.alive("station", "*"), self._on_station_liveliness, history=True
            ),
            session.declare_queryable(keys.sessions, self._on_request),
            session.liveliness().declare_token(keys.alive("scheduler", "main")),
        ]

    # -- callbacks (never block) ------------------------------------------------------------

    def _on_trial(self, sample: zenoh.Sample) -> None:
        try:
            result = decode(sample.payload.to_bytes(), TrialResult)
        except ProtocolError as err:
            self.rejections.reject("trial", err)
            return
        with self._cond:
            self._results[result.trial_id] = result
            self._cond.notify_all()

    def _on_station_liveliness(self, sample: zenoh.Sample) -> None:
        station_id = ClinicKeys.last_chunk(sample.key_expr)
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive_stations.add(station_id)
            else:
                self._alive_stations.discard(station_id)
            self._cond.notify_all()

    def _on_request(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                raise ProtocolError("session request has no payload")
            plan = decode(query.payload.to_bytes(), SessionRequest).plan
            self._clinic.station(plan.station_id)
        except (ProtocolError, ValueError) as err:
            self.rejections.reject("sessions", err)
            query.reply(query.key_expr, encode(SessionReply(accepted=False, reason=str(err))))
            return
        with self._cond:
            if plan.station_id in self._busy_stations or plan.patient_id in self._busy_patients:
                reply = SessionReply(
                    accepted=False, reason="station or patient already in a session"
                )
                query.reply(query.key_expr, encode(reply))
                return
            self._busy_stations.add(plan.station_id)
            self._busy_patients.add(plan.patient_id)
        thread = threading.Thread(target=self._run_session, args=(plan,), daemon=True)
        self._threads.append(thread)
        thread.start()
        query.reply(query.key_expr, encode(SessionReply(accepted=True)))

    # -- sessions ---------------------------------------------------------------------------

    def stop(self) -> None:
        """Stop issuing trials; running trials finish or abort on the stations' side."""
        self._stopping.set()
        with self._cond:
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(timeout=5.0)

    def _publish(self, plan: SessionPlan, event: str, done: int, detail: str = "") -> None:
        message = SessionEvent(
            session_id=plan.session_id,
            patient_id=plan.patient_id,
            event=event,  # type: ignore[arg-type]
            trials_done=done,
            trials_planned=plan.trials,
            detail=detail,
            at=utc_now(),
        )
        self._session.put(self._keys.session_events, encode(message))

    def _history(self, plan: SessionPlan) -> PatientHistory:
        key = self._keys.patient(plan.patient_id, "history")
        payload = encode(HistoryQuery(patient_id=plan.patient_id, session_id=plan.session_id))
        for reply in self._session.get(key, payload=payload, timeout=_QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), PatientHistory)
        raise TransportError(f"history service did not answer for patient {plan.patient_id}")

    def _run_session(self, plan: SessionPlan) -> None:
        try:
            self._run_session_trials(plan)
        except (TransportError, ProtocolError) as err:
            log.error("session %s interrupted: %s", plan.session_id, err)
            self._publish(plan, "abandoned", 0, str(err))
        finally:
            with self._cond:
                self._busy_stations.discard(plan.station_id)
                self._busy_patients.discard(plan.patient_id)

    def _run_session_trials(self, plan: SessionPlan) -> None:
        history = self._history(plan)
        if history.patient is None:
            raise ProtocolError(f"patient {plan.patient_id!r} is not registered")
        patient = history.patient
        schedule = BlockSchedule(plan)
        trials = {t.trial_id: t for t in history.trials}
        self._publish(plan, "resumed" if trials else "started", len(schedule.completed(trials)))
        learned = history.learned_state.get(self._clinic.station(plan.station_id).device)
        while (spec := schedule.next_trial(trials)) is not None:
            command = StartTrial(
                session_id=plan.session_id,
                trial_id=spec.trial_id,
                trial_index=spec.index,
                patient_id=plan.patient_id,
                task=spec.task,
                mode=spec.mode,
                difficulty=spec.difficulty,
                duration_s=spec.duration_s,
                seed=spec.seed,
                patient=patient.simulation,
                learned_state=learned,
            )
            result = self._run_trial(plan, command)
            if result is None:
                return
            trials[result.trial_id] = result
            if result.status == "completed" and result.learned_state:
                learned = result.learned_state
        self._publish(plan, "completed", len(schedule.completed(trials)))

    def _run_trial(self, plan: SessionPlan, command: StartTrial) -> TrialResult | None:
        """Run one trial to a result, across station restarts; None to give up."""
        index = command.trial_index
        while not self._stopping.is_set():
            if not self._wait_for_station(plan):
                self._publish(plan, "abandoned", index, "station did not come back")
                return None
            if (result := self._result_now(command.trial_id)) is None:
                reply = self._command(plan.station_id, command)
                if not reply.accepted and reply.reason != "already running":
                    if reply.reason == "busy":
                        time.sleep(0.2)
                        continue
                    self._publish(plan, "abandoned", index, reply.reason)
                    return None
                self._publish(plan, "trial_started", index, command.trial_id)
                result = self._wait_for_result(plan.station_id, command.trial_id)
            if result is not None:
                return result
            self._publish(plan, "interrupted", index, f"station {plan.station_id} lost")
        return None

    def _command(self, station_id: str, command: StartTrial) -> CommandReply:
        key = self._keys.station(station_id, "cmd")
        for reply in self._session.get(key, payload=encode(command), timeout=_QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), CommandReply)
        return CommandReply(accepted=False, reason="busy")

    def _result_now(self, trial_id: str) -> TrialResult | None:
        with self._cond:
            return self._results.get(trial_id)

    def _wait_for_station(self, plan: SessionPlan) -> bool:
        """Wait until the station is alive; then give its outbox time to resend."""
        deadline = time.monotonic() + self._clinic.scheduler.station_wait_s
        with self._cond:
            was_alive = plan.station_id in self._alive_stations
            while plan.station_id not in self._alive_stations:
                left = deadline - time.monotonic()
                if left <= 0 or self._stopping.is_set():
                    return False
                self._cond.wait(timeout=min(left, 0.5))
        if not was_alive:
            self._publish(plan, "resumed", 0, f"station {plan.station_id} is back")
            time.sleep(_OUTBOX_GRACE_S)
        return True

    def _wait_for_result(self, station_id: str, trial_id: str) -> TrialResult | None:
        """The result of a trial, or None if the station died first."""
        with self._cond:
            while trial_id not in self._results:
                if station_id not in self._alive_stations or self._stopping.is_set():
                    return None
                self._cond.wait(timeout=0.5)
            return self._results[trial_id]


def run_scheduler(clinic: ClinicConfig) -> None:
    """Be the clinic's scheduler until signalled."""
    stop = stop_on_signals()
    with open_session(clinic.bus, wait_s=30.0) as session:
        service = SchedulerService(clinic, session)
        log.info("scheduler ready for clinic %s", clinic.name)
        stop.wait()
        service.stop()
