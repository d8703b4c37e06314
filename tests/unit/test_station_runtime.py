"""The station runtime's command gate, in one process over a real (local) Zenoh session."""

from __future__ import annotations

from devices.adapt_wrist.driver import AdaptWristDriver
from gym_core.config import StationConfig
from gym_core.runtime import StationRuntime
from protocols import ClinicKeys, CommandReply, StartTrial, decode, encode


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
