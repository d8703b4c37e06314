"""The history service over a real in-process Zenoh bus: the checks behind the access control
(a result names its own station and answers a commanded trial), conflicts kept, names kept in."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from gym_core.client import ClinicClient
from gym_core.errors import GymError
from gym_core.history import HistoryStore
from gym_core.history_service import HistoryService
from protocols import (
    ClinicKeys,
    CommandedTrial,
    PatientRecord,
    TrialAck,
    TrialResult,
    decode,
    encode,
)
from tests.factories import commanded_trial, trial_result


@dataclass
class _Bus:
    session: zenoh.Session
    keys: ClinicKeys
    service: HistoryService
    store: HistoryStore
    #: (station id of the ack key, ack), in the order they were heard.
    acks: list[tuple[str, TrialAck]] = field(default_factory=list)

    def command(self, trial_id: str = "t1", **fields: str) -> list[bool]:
        """Ask the service to record a commanded trial; whether each reply was an ok."""
        payload = encode(commanded_trial(trial_id, **fields))
        replies = self.session.get(self.keys.commanded, payload=payload, timeout=2.0)
        self.pump(timeout_s=0.1)
        return [reply.ok is not None for reply in replies]

    def file(self, result: TrialResult, *, on_station: str | None = None) -> None:
        station = on_station or result.station_id
        self.session.put(self.keys.station(station, "trial"), encode(result))

    def pump(self, until: Callable[[], object] = lambda: False, timeout_s: float = 0.3) -> None:
        """Poll the service until `until` holds or `timeout_s` passed, then drain once more."""
        deadline = time.monotonic() + timeout_s
        while not until() and time.monotonic() < deadline:
            self.service.poll()
            time.sleep(0.01)
        time.sleep(0.05)
        self.service.poll()


@pytest.fixture
def bus(clinic, local_session, tmp_path) -> Iterator[_Bus]:
    keys = ClinicKeys(clinic.name)
    with HistoryStore(tmp_path / "h.sqlite") as store:
        found = _Bus(local_session, keys, HistoryService(clinic, local_session, store), store)
        sub = local_session.declare_subscriber(
            keys.station("*", "ack"),
            lambda s: found.acks.append(
                (ClinicKeys.chunk(str(s.key_expr), -2), decode(s.payload.to_bytes(), TrialAck))
            ),
        )
        yield found
        sub.undeclare()


@pytest.fixture
def serving(bus: _Bus) -> Iterator[_Bus]:
    """The bus with the service draining in its own thread, for tests that query it."""
    stop = threading.Event()
    thread = threading.Thread(target=bus.service.serve, args=(stop,))
    thread.start()
    yield bus
    stop.set()
    thread.join(timeout=5)


def _reasons(service: HistoryService) -> str:
    return " | ".join(reason for reason, _ in service.rejections.most_common(20))


def test_a_result_naming_another_station_is_refused_and_never_stored(bus):
    # Station td1 may publish only on station/td1/** (the router's access control); what it
    # writes in the payload is its word alone.
    bus.command("t1")
    bus.file(trial_result("t1", station_id="td2"), on_station="td1")
    bus.pump(lambda: bus.service.rejections.total)
    assert bus.service.rejections.total == 1
    reason = "wrong_sender: TrialResult with station_id 'td2' on the key of station 'td1'"
    assert reason in _reasons(bus.service)
    assert bus.store.trials("p1") == [] and bus.acks == [] and bus.service.stored == 0
    bus.file(trial_result("t1"))
    bus.pump(lambda: bus.acks)
    assert [t.trial_id for t in bus.store.trials("p1")] == ["t1"]


def test_a_second_copy_with_other_content_is_kept_as_a_conflict_and_acknowledged(bus):
    bus.command("t1")
    first = trial_result("t1")
    changed = trial_result("t1", metrics={"rms_error_rad": 0.1}, success=True)
    for heard, result in enumerate((first, first, changed, changed), start=1):
        bus.file(result)
        bus.pump(lambda heard=heard: len(bus.acks) >= heard, timeout_s=5)
    acks = [(ack.duplicate, ack.conflict) for _, ack in bus.acks]
    assert acks == [(False, False), (True, False), (False, True), (False, True)]
    assert (bus.service.stored, bus.service.duplicates, bus.service.conflicts) == (1, 1, 2)
    assert bus.store.trials("p1") == [first]
    # Resent, the conflicting copy is recorded once.
    assert bus.store.conflicts("p1") == [changed]


def test_conflicts_are_in_the_patients_history_answer(serving):
    serving.command("t1")
    serving.file(trial_result("t1"))
    serving.file(trial_result("t1", status="aborted", success=False, abort_reason="estop"))
    time.sleep(0.3)
    history = ClinicClient(serving.session, serving.keys.clinic).history("p1")
    assert [t.status for t in history.trials] == ["completed"]
    assert [c.status for c in history.conflicts] == ["aborted"]


def test_a_result_that_answers_no_commanded_trial_is_refused_and_not_acknowledged(bus):
    bus.file(trial_result("t1"))
    bus.pump(lambda: bus.service.rejections.total)
    assert "trial t1 was not commanded" in _reasons(bus.service)
    assert bus.store.trials("p1") == [] and bus.acks == []


@pytest.mark.parametrize(
    ("commanded", "actual"),
    [
        ({"station_id": "td2"}, "('td2', 'p1', 's1'), result from ('td1', 'p1', 's1')"),
        ({"patient_id": "p2"}, "('td1', 'p2', 's1'), result from ('td1', 'p1', 's1')"),
        ({"session_id": "s9"}, "('td1', 'p1', 's9'), result from ('td1', 'p1', 's1')"),
    ],
)
def test_a_result_for_a_trial_commanded_elsewhere_is_refused(bus, commanded, actual):
    bus.command("t1", **commanded)
    bus.pump()
    bus.file(trial_result("t1"))
    bus.pump(lambda: bus.service.rejections.total)
    assert f"commanded to (station, patient, session) {actual}" in _reasons(bus.service)
    assert bus.store.trials("p1") == [] and bus.acks == []


def test_a_result_that_raced_ahead_of_its_command_is_stored_when_the_station_resends_it(bus):
    result = trial_result("t1")
    bus.file(result)
    bus.pump(lambda: bus.service.rejections.total)
    assert bus.acks == []
    bus.command("t1")
    bus.pump()
    bus.file(result)  # the station's outbox resends what was not acknowledged
    bus.pump(lambda: bus.acks)
    assert [(sid, ack.trial_id, ack.duplicate) for sid, ack in bus.acks] == [("td1", "t1", False)]
    assert bus.store.trials("p1") == [result]


def test_the_first_command_of_a_trial_id_stands(bus):
    bus.command("t1")
    bus.command("t1", station_id="td2")
    bus.pump(lambda: bus.service.rejections.total)
    assert "kept the first command, to ('td1', 'p1', 's1')" in _reasons(bus.service)
    bus.file(trial_result("t1"))
    bus.pump(lambda: bus.acks)
    assert [t.trial_id for t in bus.store.trials("p1")] == ["t1"]


def test_a_history_answer_carries_no_name_and_only_the_record_query_does(serving):
    serving.store.put_patient(PatientRecord(patient_id="p1", name="Ada Lovelace", fugl_meyer=29))
    client = ClinicClient(serving.session, serving.keys.clinic)
    history = client.history("p1")
    assert history.patient is not None
    assert (history.patient.name, history.patient.fugl_meyer) == ("", 29)
    assert b"Ada" not in encode(history)
    assert client.patient_record("p1").name == "Ada Lovelace"
    with pytest.raises(GymError, match="no patient 'ghost'"):
        client.patient_record("ghost")


def test_a_command_is_numbered_and_a_result_must_carry_its_command_s_number(bus):
    # The number orders trials across stations, so a result may claim no number the history
    # did not give its trial.
    payload = encode(commanded_trial("t1"))
    replies = bus.session.get(bus.keys.commanded, payload=payload, timeout=2.0)
    bus.pump(timeout_s=0.1)
    (reply,) = replies
    number = decode(reply.ok.payload.to_bytes(), CommandedTrial).order_seq
    assert number is not None
    bus.file(trial_result("t1", order_seq=number + 1))
    bus.pump(lambda: bus.service.rejections.total)
    assert f"no command of it was numbered {number + 1}" in _reasons(bus.service)
    assert bus.store.trials("p1") == [] and bus.acks == []
    bus.file(trial_result("t1", order_seq=number))
    bus.pump(lambda: bus.acks)
    assert [t.order_seq for t in bus.store.trials("p1")] == [number]
