"""The station runtime's command gate and its e-stop latch, in one process over a real (local)
Zenoh session."""

from __future__ import annotations

import stat
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from devices.adapt_wrist.driver import AdaptWristDriver
from devices.registry import make_driver
from gym_core.config import StationConfig
from gym_core.estop import EStopLatch
from gym_core.runtime import StationRuntime, utc_now
from protocols import (
    ClinicKeys,
    CommandReply,
    EStopCommand,
    EStopState,
    SafetyEvent,
    StartTrial,
    StationStatus,
    TrialResult,
    decode,
    encode,
)


def _ask(session, key: str, command: StartTrial) -> CommandReply:
    for reply in session.get(key, payload=encode(command), timeout=5.0):
        return decode(reply.ok.payload.to_bytes(), CommandReply)
    raise AssertionError("the station did not answer")


def test_a_pressed_device_estop_button_refuses_trials_instead_of_filing_them(
    clinic, local_session
) -> None:
    # Filed as aborted, each refused trial would use up one of the plan's trials (and count as a
    # failed test); refused, the scheduler stops the session with the reason instead.
    driver = AdaptWristDriver()
    station = StationConfig(id="adapt-1", device="adapt_wrist")
    StationRuntime(clinic, station, driver, local_session)
    key = ClinicKeys(clinic.name).station("adapt-1", "cmd")
    command = StartTrial(
        session_id="s1", trial_id="t1", trial_index=0, patient_id="p1", task="jar",
        mode="practice", duration_s=30.0, seed=0, patient={},
    )  # fmt: skip
    driver.device.press_estop("patient")
    reply = _ask(local_session, key, command)
    assert not reply.accepted and reply.reason == "e-stop engaged (patient_estop pressed)"
    driver.device.release_estop("patient")
    assert _ask(local_session, key, command).accepted


# -- the bus e-stop (ISO 13850) -----------------------------------------------------------------


class _Station:
    """A Theradrive station running in a thread over the local bus, and what it publishes."""

    def __init__(self, clinic, session) -> None:  # type: ignore[no-untyped-def]
        self.keys = ClinicKeys(clinic.name)
        self.session = session
        self.driver = make_driver("theradrive")
        self.safe_calls = 0
        real = self.driver.device.enter_safe_state

        def counted() -> None:
            self.safe_calls += 1
            real()

        self.driver.device.enter_safe_state = counted  # type: ignore[method-assign]
        self.events: list[SafetyEvent] = []
        self.results: dict[str, TrialResult] = {}
        self.status: StationStatus | None = None
        self._handles = [
            session.declare_subscriber(self.keys.station("td1", "event"), self._event),
            session.declare_subscriber(self.keys.station("td1", "trial"), self._trial),
            session.declare_subscriber(self.keys.station("td1", "status"), self._status),
        ]
        station = StationConfig(id="td1", device="theradrive")
        self.runtime = StationRuntime(clinic, station, self.driver, session)
        self._thread = threading.Thread(target=self.runtime.run, daemon=True)
        self._thread.start()
        _wait(lambda: self.status is not None, "the first status")

    def _event(self, sample) -> None:  # type: ignore[no-untyped-def]
        self.events.append(decode(sample.payload.to_bytes(), SafetyEvent))

    def _trial(self, sample) -> None:  # type: ignore[no-untyped-def]
        result = decode(sample.payload.to_bytes(), TrialResult)
        self.results[result.trial_id] = result

    def _status(self, sample) -> None:  # type: ignore[no-untyped-def]
        self.status = decode(sample.payload.to_bytes(), StationStatus)

    def ask(self, trial_id: str, duration_s: float = 600.0) -> CommandReply:
        return _ask(self.session, self.keys.station("td1", "cmd"), _drive(trial_id, duration_s))

    def estop(self, engaged: bool, estop_id: str = "e1", by: str = "coordinator.alice") -> None:
        key = (self.keys.estop_engage if engaged else self.keys.estop_release)(by)
        command = EStopCommand(engaged=engaged, estop_id=estop_id, by=by, at=utc_now())
        self.session.put(key, encode(command))

    def stop(self) -> None:
        self.runtime.stop()
        self._thread.join(timeout=10)
        for handle in self._handles:
            handle.undeclare()


def _drive(trial_id: str, duration_s: float) -> StartTrial:
    return StartTrial(
        session_id="s1", trial_id=trial_id, trial_index=0, patient_id="p1", task="tracking",
        mode="position_adaptive", duration_s=duration_s, seed=1,
        patient={"impairment_a": 0.3, "impairment_b": 2.0, "phase_rad": 1.0},
    )  # fmt: skip


def _wait(predicate, what: str, timeout_s: float = 20.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)
    return value


@pytest.fixture
def station(clinic, local_session) -> Iterator[_Station]:
    running = _Station(clinic, local_session)
    yield running
    running.stop()


def _latch(clinic) -> Path:  # type: ignore[no-untyped-def]
    return clinic.data_dir / "stations" / "td1" / "estop.json"


def test_every_trial_ends_in_the_safe_state_not_only_an_aborted_one(station) -> None:
    assert station.ask("t-ok", duration_s=1.0).accepted
    result = _wait(lambda: station.results.get("t-ok"), "the trial result")
    assert result.status == "completed"
    # Once when the loop started, once after the trial: no actuator command left applied.
    assert station.safe_calls == 2


def test_an_engage_while_idle_latches_on_disk_and_is_answered_in_the_safe_state(
    station, clinic
) -> None:
    station.estop(True)
    (event,) = _wait(lambda: station.events, "the e-stop's safety event")
    assert (event.reason, event.estop_id, event.trial_id) == ("estop", "e1", None)
    assert 0.0 <= event.safe_after_s < 0.5
    assert "coordinator.alice" in event.detail
    assert station.safe_calls == 2
    latched = EStopLatch(_latch(clinic)).load()
    assert latched is not None and latched.estop_id == "e1"
    assert stat.S_IMODE(_latch(clinic).stat().st_mode) == 0o600
    refused = station.ask("t-refused")
    assert not refused.accepted and refused.reason == "e-stop engaged"
    _wait(lambda: station.status.state == "estop", "the estop state")
    # The same engage heard again is not a second event; a forged release changes nothing.
    station.estop(True)
    forged = EStopCommand(engaged=False, estop_id="e1", by="coordinator.mallory", at=utc_now())
    station.session.put(station.keys.estop_release("coordinator.bob"), encode(forged))
    _wait(lambda: station.runtime.rejections.total == 1, "the forged release to be rejected")
    time.sleep(0.2)
    assert len(station.events) == 1 and _latch(clinic).exists()
    assert not station.ask("t-still-refused").accepted


def test_a_release_clears_the_latch_and_starts_nothing(station, clinic) -> None:
    station.estop(True)
    _wait(lambda: _latch(clinic).exists(), "the latch")
    station.estop(False)
    _wait(lambda: not _latch(clinic).exists(), "the latch to clear")
    _wait(lambda: station.status.state == "idle", "the idle state")
    time.sleep(0.5)
    assert station.results == {} and station.status.trial_id is None
    assert station.ask("t-after", duration_s=0.5).accepted


def test_a_finished_trial_asked_again_under_an_engaged_estop_puts_its_result_again(
    station,
) -> None:
    # A scheduler that missed the result (its link was down) asks again; the e-stop refuses
    # new trials, not an answer about one that already ended (it moves nothing).
    assert station.ask("t-done", duration_s=0.5).accepted
    first = _wait(lambda: station.results.get("t-done"), "the trial result")
    station.results.clear()
    station.estop(True)
    _wait(lambda: station.status.state == "estop", "the estop state")
    again = station.ask("t-done", duration_s=0.5)
    assert again.accepted and again.reason == "already done"
    assert _wait(lambda: station.results.get("t-done"), "the result again") == first
    assert not station.ask("t-new").accepted


def test_an_engage_mid_trial_stops_the_loop_at_the_next_tick(station, clinic) -> None:
    assert station.ask("t-run").accepted
    _wait(lambda: station.status.state == "running", "the trial to run")
    station.estop(True, estop_id="e7")
    result = _wait(lambda: station.results.get("t-run"), "the aborted trial")
    assert (result.status, result.abort_reason) == ("aborted", "estop")
    (event,) = _wait(lambda: station.events, "the e-stop's safety event")
    assert (event.estop_id, event.trial_id) == ("e7", "t-run")
    # Hearing to safe: one control period and a callback hop, not a telemetry frame.
    assert 0.0 <= event.safe_after_s < 0.05, event.safe_after_s
    assert EStopLatch(_latch(clinic)).load().estop_id == "e7"


def test_a_station_restarted_with_a_latch_comes_up_engaged(clinic, local_session) -> None:
    latched = EStopCommand(engaged=True, estop_id="e3", by="coordinator.alice", at=utc_now())
    EStopLatch(_latch(clinic)).engage(latched)
    station = StationConfig(id="td1", device="theradrive")
    StationRuntime(clinic, station, make_driver("theradrive"), local_session)
    reply = _ask(local_session, ClinicKeys(clinic.name).station("td1", "cmd"), _drive("t", 1.0))
    assert not reply.accepted and reply.reason == "e-stop engaged"


def _serve_state(session, clinic, state: EStopState):  # type: ignore[no-untyped-def]
    def answer(query) -> None:  # type: ignore[no-untyped-def]
        query.reply(query.key_expr, encode(state))

    return session.declare_queryable(ClinicKeys(clinic.name).estop_state, answer)


def test_a_station_without_a_latch_comes_up_engaged_if_the_clinic_is(clinic, local_session) -> None:
    engaged = EStopState(engaged=True, estop_id="e4", engaged_by="coordinator.alice")
    history = _serve_state(local_session, clinic, engaged)
    station = StationConfig(id="td1", device="theradrive")
    StationRuntime(clinic, station, make_driver("theradrive"), local_session)
    history.undeclare()
    reply = _ask(local_session, ClinicKeys(clinic.name).station("td1", "cmd"), _drive("t", 1.0))
    assert not reply.accepted and reply.reason == "e-stop engaged"
    assert EStopLatch(_latch(clinic)).load().estop_id == "e4"


def test_a_latch_the_clinic_released_meanwhile_clears_on_start(clinic, local_session) -> None:
    latched = EStopCommand(engaged=True, estop_id="e5", by="coordinator.alice", at=utc_now())
    EStopLatch(_latch(clinic)).engage(latched)
    released = EStopState(engaged=False, estop_id="e5", released_by="coordinator.bob")
    history = _serve_state(local_session, clinic, released)
    station = StationConfig(id="td1", device="theradrive")
    StationRuntime(clinic, station, make_driver("theradrive"), local_session)
    history.undeclare()
    assert not _latch(clinic).exists()
    reply = _ask(local_session, ClinicKeys(clinic.name).station("td1", "cmd"), _drive("t", 1.0))
    assert reply.accepted
