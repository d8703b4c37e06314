"""The scheduler's side of the bus: station liveliness, trial commands, results, histories.

Every session runner talks to the stations through one `StationLink`. Zenoh callbacks only
record what they hear and wake the runners; runners block in `run_trial`, never a callback.
A trial id names one attempt everywhere: re-sending a command for it is safe (the station
answers "already running" or re-sends its filed result), which is how a restarted scheduler
resumes without running a patient through the same trial twice. Before each command the link
announces the trial on `scheduler/commanded`: the history stores only results that answer one.
Session events go out through the link's durable outbox (`scheduler.event_outbox`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from gym_core.client import ClinicClient
from gym_core.errors import GymError, ProtocolError, TransportError
from gym_core.estop import checked_estop_command
from gym_core.runtime import utc_now
from protocols import (
    AbortTrial,
    ClinicKeys,
    CommandedTrial,
    CommandReply,
    PatientHistory,
    PatientRecord,
    PatientSchedule,
    RejectionCounter,
    SessionEvent,
    StartTrial,
    TrialResult,
    decode,
    decode_from_station,
    encode,
)
from protocols.codec import guarded_callback

from .event_outbox import SessionEventOutbox, new_event_id

__all__ = ["EStopGate", "StationLink", "TrialElsewhere", "device_patient", "untakeable"]

_QUERY_TIMEOUT_S = 5.0
_OUTBOX_GRACE_S = 1.5
#: While a trial's result is awaited, its station is asked again this often: a result put
#: while this scheduler's own link was down (a stopped process, an expired lease) never
#: reaches it, and the station puts it again when asked ("already done").
_RESULT_ASK_S = 2.0
#: How long a starting scheduler waits for the history's e-stop state.
_ESTOP_STATE_TIMEOUT_S = 1.0
#: What a station answers a trial command with while the bus e-stop is engaged (a device's
#: own button adds which one is pressed: that one stops the session, as before).
_ESTOP_REFUSAL = "e-stop engaged"


class TrialElsewhere(GymError):
    """The history has this trial id commanded to another station (its attempt is that
    station's: its result waits in that station's outbox), so no other station may run it."""

    def __init__(self, trial_id: str, station_id: str) -> None:
        super().__init__(f"trial {trial_id} belongs to station {station_id}")
        self.station_id = station_id


def device_patient(record: PatientRecord, device_kind: str) -> dict[str, float]:
    """The simulated-patient parameters one device kind takes from a patient record.

    Keys of `record.simulation` are "<device_kind>.<parameter>" (a patient has one arm but a
    model per device); the Fugl-Meyer score goes to every device.
    """
    prefix = f"{device_kind}."
    params = {k[len(prefix) :]: v for k, v in record.simulation.items() if k.startswith(prefix)}
    if record.fugl_meyer is not None:
        params.setdefault("fugl_meyer", float(record.fugl_meyer))
    return params


def untakeable(patient_id: str, record: PatientRecord | None) -> str | None:
    """Why no session may take this patient (not registered, archived), or None."""
    if record is None:
        return f"patient {patient_id!r} is not registered"
    if record.archived:
        return f"patient {patient_id!r} is archived (`rehab-gym patients archive --restore`)"
    return None


class StationLink:
    """Commands stations and collects what they report, for every runner of one scheduler."""

    def __init__(self, session: zenoh.Session, keys: ClinicKeys, events_path: Path) -> None:
        self._session = session
        self._keys = keys
        self._client = ClinicClient(session, keys.clinic)
        self.rejections = RejectionCounter("scheduler")
        #: Session events until the history has them (the scheduler resends them meanwhile).
        self.events = SessionEventOutbox(session, keys, events_path, self.rejections)
        self.changed = threading.Condition()
        self._results: dict[str, TrialResult] = {}
        #: The trial each station runs now (commanded and accepted, no result yet).
        self._running: dict[str, StartTrial] = {}
        #: The latest event published for each (session, patient), for `session list`.
        self.last_events: dict[tuple[str, str], SessionEvent] = {}
        self._alive: set[str] = set()
        self.stopping = threading.Event()
        #: The clinic's e-stop as heard; every engage heard adds one to `estop_generation`.
        self.estop_engaged = False
        self.estop_generation = 0
        self.estop_detail = ""
        self._handles = [
            session.declare_subscriber(keys.estop_commands, self._on_estop),
            session.declare_subscriber(keys.station("*", "trial"), self._on_trial),
            session.liveliness().declare_subscriber(
                keys.alive("station", "*"), self._on_liveliness, history=True
            ),
        ]
        state = self._client.estop_state(timeout_s=_ESTOP_STATE_TIMEOUT_S)
        if state is not None and state.engaged:
            with self.changed:
                if not self.estop_generation:  # no command heard meanwhile (it is newer)
                    self._engaged(f"e-stop {state.estop_id} engaged by {state.engaged_by}")

    @guarded_callback("trial")
    def _on_trial(self, sample: zenoh.Sample) -> None:
        try:
            result = decode_from_station(sample.key_expr, sample.payload, TrialResult)
        except ProtocolError as err:
            self.rejections.reject("trial", err)
            return
        with self.changed:
            self._results[result.trial_id] = result
            self.changed.notify_all()

    @guarded_callback("estop")
    def _on_estop(self, sample: zenoh.Sample) -> None:
        try:
            command = checked_estop_command(str(sample.key_expr), sample.payload)
        except ProtocolError as err:
            self.rejections.reject("estop", err)
            return
        with self.changed:
            if command.engaged:
                self._engaged(f"e-stop {command.estop_id} engaged by {command.by}")
            else:
                self.estop_engaged = False
            self.changed.notify_all()

    def _engaged(self, detail: str) -> None:
        """Note an engage (lock held): every session's gate pauses at its next look."""
        self.estop_engaged = True
        self.estop_generation += 1
        self.estop_detail = detail
        self.changed.notify_all()

    @guarded_callback("station_liveliness")
    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        station_id = ClinicKeys.last_chunk(sample.key_expr)
        with self.changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(station_id)
            else:
                self._alive.discard(station_id)
            self.changed.notify_all()

    def stop(self) -> None:
        """Wake every waiting runner and make it give up."""
        self.stopping.set()
        with self.changed:
            self.changed.notify_all()

    def alive(self, station_id: str) -> bool:
        """Whether the station's liveliness token is up."""
        with self.changed:
            return station_id in self._alive

    # -- queries and publications -----------------------------------------------------------

    def history(self, patient_id: str, *, session_id: str | None = None) -> PatientHistory:
        """The patient's whole history from the history service (in parts: a patient who
        trained for years is read as one who did not, `gym_core.history_parts`)."""
        return self._client.history(patient_id, session_id=session_id)

    def publish_event(self, session_id: str, patient_id: str, event: str, **fields) -> None:  # type: ignore[no-untyped-def]
        """A session event for the coordinator, the dashboard and the history (durable: it
        is resent until the history has it)."""
        message = SessionEvent(
            session_id=session_id,
            patient_id=patient_id,
            event=event,
            at=utc_now(),
            event_id=new_event_id(),
            **fields,
        )
        with self.changed:
            self.last_events[(session_id, patient_id)] = message
        self.events.publish(message)

    def publish_schedule(self, schedule: PatientSchedule) -> None:
        """A patient's current schedule on `patient/<pid>/schedule`."""
        self._session.put(self._keys.patient(schedule.patient_id, "schedule"), encode(schedule))

    # -- trials -----------------------------------------------------------------------------

    def run_trial(
        self,
        station_id: str,
        command: StartTrial,
        *,
        on_started: Callable[[], None] = lambda: None,
    ) -> TrialResult | None:
        """Run one trial attempt to its result; None if the station died or we are stopping.

        Waits while the station is busy; gives up (None) if it is not alive.
        """
        while not self.stopping.is_set():
            if not self.alive(station_id):
                return None
            if (result := self._result_now(command.trial_id)) is not None:
                return result
            command = command.model_copy(update={"order_seq": self._announce(station_id, command)})
            reply = self._command(station_id, command)
            if reply.accepted:
                on_started()
                with self.changed:
                    self._running[station_id] = command
                try:
                    return self._wait_for_result(station_id, command)
                finally:
                    with self.changed:
                        self._running.pop(station_id, None)
            if reply.reason == _ESTOP_REFUSAL:
                # The station is latched: an engage this scheduler missed (or heard first).
                with self.changed:
                    if not self.estop_engaged:
                        self._engaged(f"e-stop engaged at station {station_id}")
                return None
            if reply.reason != "busy":
                raise ProtocolError(
                    f"station {station_id} refused {command.trial_id}: {reply.reason}"
                )
            time.sleep(0.2)
        return None

    def abort_trials(self, session_id: str, reason: str) -> list[str]:
        """Ask each station running a trial of the session to abort it (it files the aborted
        result); the trial ids asked. Blocks on the stations' answers: not in a callback."""
        with self.changed:
            running = [(sid, c.trial_id) for sid, c in self._running.items()
                       if c.session_id == session_id]  # fmt: skip
        for station_id, trial_id in running:
            key = self._keys.station(station_id, "cmd")
            abort = encode(AbortTrial(trial_id=trial_id, reason=reason))
            for _reply in self._session.get(key, payload=abort, timeout=_QUERY_TIMEOUT_S):
                pass  # "not running": it ended meanwhile, and its result is on its way
        return [trial_id for _station, trial_id in running]

    def wait_for_station(self, station_id: str, timeout_s: float) -> bool:
        """Block until the station is alive (then let its outbox resend); False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            was_alive = station_id in self._alive
            while station_id not in self._alive:
                left = deadline - time.monotonic()
                if left <= 0 or self.stopping.is_set():
                    return False
                self.changed.wait(timeout=min(left, 0.5))
        if not was_alive:
            time.sleep(_OUTBOX_GRACE_S)
        return True

    def _announce(self, station_id: str, command: StartTrial) -> int | None:
        """Have the history record this trial as commanded, before the station can answer it;
        the history's number for the command (the trial's place among every station's).

        A query, not a put: the station is commanded only once the history has the record,
        so a result can never find its command missing (`TransportError` while the history
        is down: the session waits for it, as it does for the history itself).
        """
        commanded = CommandedTrial(
            trial_id=command.trial_id,
            session_id=command.session_id,
            patient_id=command.patient_id,
            station_id=station_id,
            at=utc_now(),
        )
        replies = self._session.get(
            self._keys.commanded, payload=encode(commanded), timeout=_QUERY_TIMEOUT_S
        )
        for reply in replies:
            if reply.ok is not None:
                kept = decode(reply.ok.payload, CommandedTrial)
                if kept.station_id != station_id:
                    raise TrialElsewhere(command.trial_id, kept.station_id)
                return kept.order_seq
            raise ProtocolError(
                f"the history refused {command.trial_id}: {reply.err.payload.to_string()}"
            )
        raise TransportError(f"the history service did not record {command.trial_id} as commanded")

    def _command(self, station_id: str, command: StartTrial) -> CommandReply:
        key = self._keys.station(station_id, "cmd")
        for reply in self._session.get(key, payload=encode(command), timeout=_QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), CommandReply)
        return CommandReply(accepted=False, reason="busy")

    def _result_now(self, trial_id: str) -> TrialResult | None:
        with self.changed:
            return self._results.get(trial_id)

    def _wait_for_result(self, station_id: str, command: StartTrial) -> TrialResult | None:
        trial_id = command.trial_id
        while True:
            ask_at = time.monotonic() + _RESULT_ASK_S
            with self.changed:
                while trial_id not in self._results:
                    if station_id not in self._alive or self.stopping.is_set():
                        return None
                    if time.monotonic() >= ask_at:
                        break
                    self.changed.wait(timeout=0.5)
                else:
                    return self._results[trial_id]
            self._command(station_id, command)  # "already running", or its result put again


class EStopGate:
    """One session's e-stop pause (ISO 13850).

    Every engage the link hears pauses the whole session (every patient); a release does not
    end the pause, only `resume` (a coordinator's `session resume`) does. A session that
    starts while the e-stop is engaged starts paused. Read and changed under `link.changed`.
    """

    def __init__(
        self,
        link: StationLink,
        session_id: str,
        patients: tuple[str, ...],
        *,
        paused: bool = False,
        on_change: Callable[[bool], None] = lambda _paused: None,
    ) -> None:
        self._link = link
        self.session_id = session_id
        self._patients = patients
        #: Told of every pause and resume, to keep them on record across a restart.
        self._on_change = on_change
        with link.changed:
            self._seen = link.estop_generation
            self.paused = paused or link.estop_engaged
        self._announced = False
        #: The e-stop-aborted trials that paused the session (`pause`).
        self._paused_for: set[str] = set()
        #: Why a coordinator aborted the session ("" while not): it issues no trial again.
        self.aborted = ""

    def abort(self, detail: str) -> None:
        """End the session: no trial is issued from now on, and a paused one stops waiting."""
        with self._link.changed:
            self.aborted = detail
            self._link.changed.notify_all()

    def holds(self) -> bool:
        """Whether the session may issue no trial now (lock held); announces each new pause."""
        link = self._link
        if self.aborted:
            return True
        if self._seen != link.estop_generation:
            self._seen = link.estop_generation
            self.paused = True
        if self.paused and not self._announced:
            self._announced = True
            self._on_change(True)
            for pid in self._patients:
                link.publish_event(self.session_id, pid, "paused", detail=link.estop_detail)
        return self.paused

    def pause(self, trial_id: str) -> None:
        """Pause on a trial the e-stop aborted (lock held), even if the engage went unheard.

        Once per trial: its result seen again (a session run again after the history was
        down, which had not stored it yet) must not pause a session a coordinator resumed.
        """
        if trial_id not in self._paused_for:
            self._paused_for.add(trial_id)
            self.paused = True

    def wait(self) -> None:
        """Block while the session is paused (until it is aborted, or the link stops)."""
        with self._link.changed:
            while self.holds() and not self.aborted and not self._link.stopping.is_set():
                self._link.changed.wait(timeout=0.5)

    def resume(self) -> bool:
        """End the pause; False if the session was not paused. The caller checks the e-stop."""
        link = self._link
        with link.changed:
            if self.aborted or not self.holds():
                return False
            self.paused, self._announced = False, False
            self._seen = link.estop_generation
            self._on_change(False)
            link.changed.notify_all()
        for pid in self._patients:
            link.publish_event(self.session_id, pid, "resumed_by_coordinator")
        return True
