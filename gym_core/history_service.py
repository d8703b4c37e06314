"""The history service process: stores what the bus reports, answers what it is asked.

Subscriptions are drained by this process's own thread (FIFO channels, not callbacks), so a
slow disk never stalls a Zenoh thread. A trial result is acknowledged only after it is stored;
a result stored before is acknowledged again as a duplicate, so a station's outbox always
empties.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from protocols import (
    ClinicKeys,
    HistoryQuery,
    RejectionCounter,
    SafetyEvent,
    SessionEvent,
    TrialAck,
    TrialResult,
    decode,
    encode,
)

from .config import ClinicConfig
from .errors import ProtocolError
from .history import HistoryStore

__all__ = ["HistoryService"]

log = logging.getLogger(__name__)


class HistoryService:
    """Bus front of a `HistoryStore`."""

    def __init__(self, clinic: ClinicConfig, session: zenoh.Session, store: HistoryStore) -> None:
        self._keys = keys = ClinicKeys(clinic.name)
        self._session = session
        self._store = store
        self.rejections = RejectionCounter()
        fifo = zenoh.handlers.FifoChannel
        self._trials = session.declare_subscriber(keys.station("*", "trial"), fifo(4096))
        self._events = session.declare_subscriber(keys.station("*", "event"), fifo(1024))
        self._sessions = session.declare_subscriber(keys.session_events, fifo(1024))
        self._queries = session.declare_queryable(keys.patient("*", "history"), fifo(256))
        self._token = session.liveliness().declare_token(keys.alive("history", "main"))
        self.stored = 0
        self.duplicates = 0

    def serve(self, stop: threading.Event) -> None:
        """Drain the subscriptions until `stop` is set."""
        while not stop.is_set():
            if not self.poll():
                time.sleep(0.002)

    def poll(self) -> bool:
        """Handle whatever is waiting; True if anything was."""
        busy = False
        while (sample := self._trials.try_recv()) is not None:
            self._on_trial(sample)
            busy = True
        while (sample := self._events.try_recv()) is not None:
            self._on_safety(sample)
            busy = True
        while (sample := self._sessions.try_recv()) is not None:
            self._on_session(sample)
            busy = True
        while (query := self._queries.try_recv()) is not None:
            self._on_query(query)
            busy = True
        return busy

    def _on_trial(self, sample: zenoh.Sample) -> None:
        try:
            result = decode(sample.payload.to_bytes(), TrialResult)
        except ProtocolError as err:
            self.rejections.reject("trial", err)
            log.warning("rejected trial result on %s: %s", sample.key_expr, err)
            return
        fresh = self._store.store_trial(result)
        if fresh:
            self.stored += 1
        else:
            self.duplicates += 1
        ack = TrialAck(trial_id=result.trial_id, duplicate=not fresh)
        self._session.put(self._keys.station(result.station_id, "ack"), encode(ack))

    def _on_safety(self, sample: zenoh.Sample) -> None:
        try:
            event = decode(sample.payload.to_bytes(), SafetyEvent)
        except ProtocolError as err:
            self.rejections.reject("event", err)
            return
        self._store.record_safety_event(event)

    def _on_session(self, sample: zenoh.Sample) -> None:
        try:
            event = decode(sample.payload.to_bytes(), SessionEvent)
        except ProtocolError as err:
            self.rejections.reject("session", err)
            return
        self._store.record_session_event(event)

    def _on_query(self, query: zenoh.Query) -> None:
        patient_id = ClinicKeys.chunk(str(query.key_expr), -2)
        session_id = None
        if query.payload is not None:
            try:
                asked = decode(query.payload.to_bytes(), HistoryQuery)
            except ProtocolError as err:
                self.rejections.reject("history", err)
                query.reply_err(str(err).encode())
                return
            patient_id, session_id = asked.patient_id, asked.session_id
        history = self._store.history(patient_id, session_id=session_id)
        query.reply(query.key_expr, encode(history))
