"""The scheduler's side of the bus: station liveliness, trial commands, results, histories.

Every session runner talks to the stations through one `StationLink`. Zenoh callbacks only
record what they hear and wake the runners; runners block in `run_trial`, never a callback.
A trial id names one attempt everywhere: re-sending a command for it is safe (the station
answers "already running" or re-sends its filed result), which is how a restarted scheduler
resumes without running a patient through the same trial twice.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

from gym_core.client import ClinicClient
from gym_core.errors import ProtocolError
from gym_core.runtime import utc_now
from protocols import (
    ClinicKeys,
    CommandReply,
    PatientHistory,
    PatientRecord,
    PatientSchedule,
    RejectionCounter,
    SessionEvent,
    StartTrial,
    TrialResult,
    decode,
    encode,
)

__all__ = ["StationLink", "device_patient"]

_QUERY_TIMEOUT_S = 5.0
_OUTBOX_GRACE_S = 1.5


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


class StationLink:
    """Commands stations and collects what they report, for every runner of one scheduler."""

    def __init__(self, session: zenoh.Session, keys: ClinicKeys) -> None:
        self._session = session
        self._keys = keys
        self._client = ClinicClient(session, keys.clinic)
        self.rejections = RejectionCounter()
        self.changed = threading.Condition()
        self._results: dict[str, TrialResult] = {}
        self._alive: set[str] = set()
        self.stopping = threading.Event()
        self._handles = [
            session.declare_subscriber(keys.station("*", "trial"), self._on_trial),
            session.liveliness().declare_subscriber(
                keys.alive("station", "*"), self._on_liveliness, history=True
            ),
        ]

    def _on_trial(self, sample: zenoh.Sample) -> None:
        try:
            result = decode(sample.payload.to_bytes(), TrialResult)
        except ProtocolError as err:
            self.rejections.reject("trial", err)
            return
        with self.changed:
            self._results[result.trial_id] = result
            self.changed.notify_all()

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
        """The patient's history from the history service."""
        return self._client.history(patient_id, session_id=session_id)

    def publish_event(self, session_id: str, patient_id: str, event: str, **fields) -> None:  # type: ignore[no-untyped-def]
        """A session event for the coordinator, the dashboard and the history."""
        message = SessionEvent(
            session_id=session_id, patient_id=patient_id, event=event, at=utc_now(), **fields
        )
        self._session.put(self._keys.session_events, encode(message))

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
            reply = self._command(station_id, command)
            if reply.accepted:
                on_started()
                return self._wait_for_result(station_id, command.trial_id)
            if reply.reason != "busy":
                raise ProtocolError(
                    f"station {station_id} refused {command.trial_id}: {reply.reason}"
                )
            time.sleep(0.2)
        return None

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

    def _command(self, station_id: str, command: StartTrial) -> CommandReply:
        key = self._keys.station(station_id, "cmd")
        for reply in self._session.get(key, payload=encode(command), timeout=_QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes(), CommandReply)
        return CommandReply(accepted=False, reason="busy")

    def _result_now(self, trial_id: str) -> TrialResult | None:
        with self.changed:
            return self._results.get(trial_id)

    def _wait_for_result(self, station_id: str, trial_id: str) -> TrialResult | None:
        with self.changed:
            while trial_id not in self._results:
                if station_id not in self._alive or self.stopping.is_set():
                    return None
                self.changed.wait(timeout=0.5)
            return self._results[trial_id]
