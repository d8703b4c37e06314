"""The history service process: stores what the bus reports, answers what it is asked.

Subscriptions are drained by this process's own thread (FIFO channels, not callbacks), so a
slow disk never stalls a Zenoh thread. A trial result is acknowledged only after it is stored;
a result stored before is acknowledged again as a duplicate (same content) or as a conflict
(other content, kept apart), so a station's outbox always empties.

A result is stored only if it answers a trial the scheduler commanded (`scheduler/commanded`),
to that station, for that patient: the router's access control checks who may publish on a
key, not what a payload claims. A refused result is not acknowledged, so one that raced ahead
of its commanded trial is stored when the station resends it. Patient names leave this
process only on `patient/<pid>/record` and `patients` (the registry: add, update, archive,
look up, assess), which only coordinators may query.

Safety events are stored once by `event_id` and acknowledged (`SafetyAck` on the station's
`ack` key), so a station resends each from its outbox until it is durable here; session
events likewise (`SessionAck` on `scheduler/ack`, resent from the scheduler's outbox).
Histories go in parts (`gym_core.history_parts`), each well under the bus's message limit;
exports and reports read safety events and raw files on `records` (coordinators only,
`gym_core.history_records`), page by page, from any coordinator's computer.

A storage fault (disk full, read-only, locked past the busy timeout, corrupt, unopenable)
never ends this process: nothing is acknowledged while it lasts (results and events wait in
the stations' outboxes), queries that need the database are answered with an error saying
why, the fault is logged once when it starts and once when it clears, and the store reopens
its database by itself (`HistoryStore`), so the first resend after the fault clears is stored.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from protocols import (
    RECORDS_REQUESTS,
    ClinicKeys,
    CommandedTrial,
    EStopState,
    HistoryQuery,
    RejectionCounter,
    SafetyAck,
    SafetyEvent,
    SessionAck,
    SessionEvent,
    TrialAck,
    TrialResult,
    decode,
    decode_from_station,
    decode_one_of,
    encode,
)
from protocols.codec import MAX_PAYLOAD_BYTES, guarded_callback

from .client import STORAGE_FAULT
from .config import ClinicConfig
from .errors import HistoryError, ProtocolError, RefusedError
from .estop import checked_estop_command
from .history import HistoryStore, UnreadableRecordError
from .history_health import StorageHealth
from .history_parts import HistoryParts
from .history_records import answer_records
from .inbox import Inbox
from .patient_registry import REGISTRY_REQUESTS, answer

__all__ = ["HistoryService"]

log = logging.getLogger(__name__)


class HistoryService:
    """Bus front of a `HistoryStore`."""

    def __init__(self, clinic: ClinicConfig, session: zenoh.Session, store: HistoryStore) -> None:
        self._keys = keys = ClinicKeys(clinic.name)
        self._session = session
        self._store = store
        self._parts = HistoryParts(store)
        #: Where the raw files of stations on this computer are (`records` serves them).
        self._data_dir = clinic.data_dir
        self.rejections = RejectionCounter("history")
        self._inbox = Inbox()
        subscriber, queryable = session.declare_subscriber, session.declare_queryable
        # Each kind, its queue's capacity and its handler, in the order `poll` drains them.
        # Commanded trials first: a result published right after its command finds it here.
        kinds = (
            (queryable, keys.commanded, 4096, self._on_commanded),
            (subscriber, keys.station("*", "trial"), 4096, self._on_trial),
            (subscriber, keys.station("*", "event"), 1024, self._on_safety),
            (subscriber, keys.session_events, 1024, self._on_session),
            (queryable, keys.patient("*", "history"), 256, self._on_query),
            (queryable, keys.patient("*", "record"), 256, self._on_record),
            (queryable, keys.patients, 256, self._on_registry),
            (queryable, keys.records, 256, self._on_records),
            (subscriber, keys.estop_commands, 256, self._on_estop),
            (queryable, keys.estop_state, 256, self._on_estop_query),
        )
        self._declared: list[object] = []  # kept: a dropped handle is undeclared
        self._drains: list[tuple[queue.Queue[Any], Callable[[Any], None]]] = []
        for declare, key, capacity, handle in kinds:
            arrive, items = self._inbox.queue(capacity)
            self._declared.append(declare(key, arrive))
            self._drains.append((items, handle))
        self._token = session.liveliness().declare_token(keys.alive("history", "main"))
        self.stored = 0
        self.duplicates = 0
        #: Copies of stored trials received with other content (each kept and acknowledged).
        self.conflicts = 0
        self.storage = StorageHealth()
        if store.fault:
            self.storage.failed(HistoryError(store.fault))

    def serve(self, stop: threading.Event) -> None:
        """Handle what arrives, as it arrives, until `stop` is set (seen within 0.1 s)."""
        while not stop.is_set():
            self._inbox.wait(0.1)
            self.poll()

    def poll(self) -> bool:
        """Handle whatever is waiting; True if anything was."""
        busy = False
        for items, handle in self._drains:
            while (item := self._inbox.drain(items)) is not None:
                handle(item)
                busy = True
        return busy

    @guarded_callback("trial")
    def _on_trial(self, sample: zenoh.Sample) -> None:
        try:
            result = decode_from_station(sample.key_expr, sample.payload, TrialResult)
        except ProtocolError as err:
            self.rejections.reject("trial", err)  # logged by the counter, not per message
            return
        try:
            refusal = self._refusal(result)
            if refusal is None:
                outcome = self._store.store_trial(result)
        except UnreadableRecordError as err:
            refusal = ProtocolError(str(err))
        except HistoryError as err:
            self.storage.failed(err)
            return
        if refusal is not None:
            self.rejections.reject("trial", refusal)
            log.warning("refused trial result on %s: %s", sample.key_expr, refusal)
            return
        self.storage.cleared()
        if outcome == "stored":
            self.stored += 1
        elif outcome == "duplicate":
            self.duplicates += 1
        else:
            self.conflicts += 1
            log.warning(
                "trial %s from station %s arrived again with other content: kept as a conflict",
                result.trial_id,
                result.station_id,
            )
        ack = TrialAck(
            trial_id=result.trial_id,
            duplicate=outcome == "duplicate",
            conflict=outcome == "conflict",
        )
        self._session.put(self._keys.station(result.station_id, "ack"), encode(ack))

    def _refusal(self, result: TrialResult) -> ProtocolError | None:
        """Why a result may not be stored, or None: a check the access control cannot make
        (the result's station is its key's: `decode_from_station`)."""
        commanded = self._store.commanded(result.trial_id)
        if commanded is None:
            return ProtocolError(f"trial {result.trial_id} was not commanded (not yet, or never)")
        expected = (commanded.station_id, commanded.patient_id, commanded.session_id)
        actual = (result.station_id, result.patient_id, result.session_id)
        if actual != expected:
            return ProtocolError(
                f"trial {result.trial_id}: commanded to (station, patient, session) {expected}, "
                f"result from {actual}"
            )
        if result.order_seq is not None and not self._store.was_numbered(
            result.trial_id, result.order_seq
        ):
            # Its place among the other stations' trials would be none the history gave.
            return ProtocolError(
                f"trial {result.trial_id}: no command of it was numbered {result.order_seq}"
            )
        return None

    @guarded_callback("commanded")
    def _on_commanded(self, query: zenoh.Query) -> None:
        """Record a commanded trial, then answer: the scheduler commands the station only
        once the history has it (an announcement cannot be lost with the history down)."""
        try:
            if query.payload is None:
                raise ProtocolError("commanded-trial query has no payload")
            trial = decode(query.payload, CommandedTrial)
        except ProtocolError as err:
            self.rejections.reject("commanded", err)
            query.reply_err(str(err).encode())
            return
        try:
            kept = self._store.record_commanded(trial)
        except UnreadableRecordError as err:
            self.rejections.reject("commanded", err)
            query.reply_err(str(err).encode())
            return
        except HistoryError as err:
            # No answer, not an error: the scheduler takes a refusal as final (it abandons
            # the session) but waits and asks again while the history does not answer.
            self.storage.failed(err)
            return
        self.storage.cleared()
        expected = (kept.station_id, kept.patient_id, kept.session_id)
        actual = (trial.station_id, trial.patient_id, trial.session_id)
        if actual != expected:
            err = ProtocolError(
                f"trial {trial.trial_id} commanded again to (station, patient, session) "
                f"{actual}; kept the first command, to {expected}"
            )
            self.rejections.reject("commanded", err)
            log.warning("%s", err)
        # The command on record: a scheduler that asks again for another station (restarted
        # while the first station was lost) learns where the trial belongs.
        query.reply(query.key_expr, encode(kept))

    @guarded_callback("event")
    def _on_safety(self, sample: zenoh.Sample) -> None:
        try:
            event = decode(sample.payload, SafetyEvent)
        except ProtocolError as err:
            self.rejections.reject("event", err)
            return
        try:
            self._store.record_safety_event(event)
        except UnreadableRecordError as err:
            self.rejections.reject("event", err)
            return
        except HistoryError as err:
            self.storage.failed(err)
            return
        self.storage.cleared()
        if event.event_id is not None:
            # To the station of the key: a payload naming another station cannot ack its events.
            station_id = ClinicKeys.chunk(str(sample.key_expr), -2)
            ack = SafetyAck(event_id=event.event_id)
            self._session.put(self._keys.station(station_id, "ack"), encode(ack))

    @guarded_callback("session")
    def _on_session(self, sample: zenoh.Sample) -> None:
        try:
            event = decode(sample.payload, SessionEvent)
        except ProtocolError as err:
            self.rejections.reject("session", err)
            return
        try:
            self._store.record_session_event(event)
        except UnreadableRecordError as err:
            self.rejections.reject("session", err)
            return
        except HistoryError as err:
            self.storage.failed(err)
            return
        self.storage.cleared()
        if event.event_id is not None:  # stored now or before: either way the resends may stop
            ack = SessionAck(event_id=event.event_id)
            self._session.put(self._keys.session_acks, encode(ack))

    @guarded_callback("history")
    def _on_query(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:  # the whole history of the key's patient
                asked = HistoryQuery(patient_id=ClinicKeys.chunk(str(query.key_expr), -2))
            else:
                asked = decode(query.payload, HistoryQuery)
        except (ProtocolError, ValueError) as err:  # a key chunk no patient id can be
            self.rejections.reject("history", err)
            query.reply_err(str(err).encode())
            return
        try:
            reply = encode(self._parts.answer(asked))
        except RefusedError as err:
            query.reply_err(str(err).encode())
            return
        except HistoryError as err:
            self.storage.failed(err)
            query.reply_err(f"{STORAGE_FAULT} {err}".encode())
            return
        self._reply_fitting(query, reply)

    @guarded_callback("record")
    def _on_record(self, query: zenoh.Query) -> None:
        patient_id = ClinicKeys.chunk(str(query.key_expr), -2)
        try:
            record = self._store.patient(patient_id)
        except HistoryError as err:
            self.storage.failed(err)
            query.reply_err(f"{STORAGE_FAULT} {err}".encode())
            return
        if record is None:
            query.reply_err(f"no patient {patient_id!r} in the history".encode())
            return
        query.reply(query.key_expr, encode(record))

    @guarded_callback("patients")
    def _on_registry(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                raise ProtocolError("patient registry query has no payload")
            request = decode_one_of(query.payload, REGISTRY_REQUESTS)
        except ProtocolError as err:
            self.rejections.reject("patients", err)
            query.reply_err(str(err).encode())
            return
        try:
            reply = answer(self._store, request)
        except HistoryError as err:
            self.storage.failed(err)
            query.reply_err(f"{STORAGE_FAULT} {err}".encode())
            return
        self.storage.cleared()
        query.reply(query.key_expr, encode(reply))

    @guarded_callback("records")
    def _on_records(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                raise ProtocolError("records query has no payload")
            request = decode_one_of(query.payload, RECORDS_REQUESTS)
        except ProtocolError as err:
            self.rejections.reject("records", err)
            query.reply_err(str(err).encode())
            return
        try:
            reply = encode(answer_records(self._store, self._data_dir, request))
        except RefusedError as err:
            query.reply_err(str(err).encode())
            return
        except HistoryError as err:
            self.storage.failed(err)
            query.reply_err(f"{STORAGE_FAULT} {err}".encode())
            return
        self._reply_fitting(query, reply)

    @staticmethod
    def _reply_fitting(query: zenoh.Query, reply: bytes) -> None:
        if len(reply) > MAX_PAYLOAD_BYTES:  # say so: the bus would drop it without a word
            query.reply_err(f"the answer ({len(reply)} bytes) exceeds the bus's limit".encode())
            return
        query.reply(query.key_expr, reply)

    @guarded_callback("estop")
    def _on_estop(self, sample: zenoh.Sample) -> None:
        try:
            command = checked_estop_command(str(sample.key_expr), sample.payload)
        except ProtocolError as err:
            self.rejections.reject("estop", err)  # logged by the counter, not per message
            return
        try:
            self._store.record_estop(command)
        except HistoryError as err:
            # The stations latch it all the same (each keeps its own latch on its disk).
            self.storage.failed(err)
        verb = "engaged" if command.engaged else "released"
        log.warning("e-stop %s %s by %s", command.estop_id, verb, command.by)

    @guarded_callback("estop_state")
    def _on_estop_query(self, query: zenoh.Query) -> None:
        try:
            state: EStopState = self._store.estop_state()
        except HistoryError as err:
            self.storage.failed(err)
            query.reply_err(f"{STORAGE_FAULT} {err}".encode())
            return
        query.reply(query.key_expr, encode(state))
