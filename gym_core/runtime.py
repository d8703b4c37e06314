"""The station runtime: one device, one control loop, one Zenoh session.

`StationRuntime` hears the bus (commands, acknowledgements, e-stops) and runs one trial at a
time. Its parts: `trial_loop` ticks the driver's `TrialProgram` at the control rate under the
configured clock, into the raw record and batched telemetry frames; `station_filing` files each
finished trial and safety event in the durable outbox before publishing it; `scheduler_watchdog`
says when the scheduler is gone; `station_estop` hears, latches and answers the bus e-stop. Zenoh
callbacks never touch the device: they only set flags and queue commands that the loop reads
between ticks, so a malformed or hostile message can at worst be rejected and counted.

Safe state (docs/architecture.md §4) is entered after every trial, on a `SafetyError` from the
program, on e-stop (running or idle), on an abort command, on shutdown, and when, during a
trial, the scheduler has had no liveliness token or sent no heartbeat for
`scheduler_timeout_s` (armed from the trial's start, so a trial started with no scheduler
stops too): the last actuator command is never left applied.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from devices.base import StationDriver, TrialProgram
from protocols import (
    AbortTrial,
    ClinicKeys,
    CommandReply,
    RejectionCounter,
    SafetyAck,
    StartTrial,
    StationStatus,
    TrialAck,
    decode_one_of,
    encode,
)
from protocols.codec import guarded_callback

from .clocks import utc_now
from .config import ClinicConfig, StationConfig
from .errors import GymError, PhysicsError, ProtocolError
from .estop import EStopLatch
from .outbox import Outbox
from .raw_serve import declare_raw_files
from .realtime import collector_paused, enter_realtime, normal_priority
from .scheduler_watchdog import SchedulerWatchdog
from .station_estop import StationEStop
from .station_filing import StationFiler
from .trial_loop import HaltFlag, LoopRun, TrialLoop

__all__ = ["StationRuntime", "utc_now"]

log = logging.getLogger(__name__)

_RESEND_PERIOD_S = 1.0
_STATUS_PERIOD_S = 0.25
# The idle loop's poll for housekeeping (status, resends); work wakes it sooner.
_IDLE_POLL_S = 0.005


@dataclass
class _Flags:
    """What callbacks tell the loop; each field is written under `StationRuntime._lock` (as is
    `StationEStop.engaged`)."""

    abort_reason: str = ""
    stopping: bool = False


class StationRuntime:
    """Runs one station process until `stop()` (or SIGTERM via the caller)."""

    def __init__(
        self,
        clinic: ClinicConfig,
        station: StationConfig,
        driver: StationDriver,
        session: zenoh.Session,
    ) -> None:
        self._clinic = clinic
        self._station = station
        self._driver = driver
        self._session = session
        self._keys = ClinicKeys(clinic.name)
        self._period_s = driver.device.control_period_s
        ticks_per_frame = 1.0 / (station.telemetry_hz * self._period_s)
        if ticks_per_frame < 1 or not math.isclose(ticks_per_frame, round(ticks_per_frame)):
            raise ValueError(
                f"telemetry_hz {station.telemetry_hz} must divide the control rate "
                f"{1 / self._period_s:g} Hz into whole ticks per frame, got {ticks_per_frame:g}"
            )
        station_dir = clinic.data_dir / "stations" / station.id
        self._raw_dir = raw_dir = station_dir / "raw"
        raw_dir.mkdir(parents=True, exist_ok=True)
        self._outbox = Outbox(station_dir / "outbox.sqlite")
        self.rejections = RejectionCounter(f"station {station.id}")
        self._lock = threading.Lock()
        self._flags = _Flags()
        self._halt = HaltFlag()
        self._watchdog = SchedulerWatchdog(station.scheduler_timeout_s, self.rejections)
        self._commands: list[StartTrial] = []
        # Set by a callback that gives the idle loop work (a command, an e-stop), so the loop
        # answers at once instead of at its next poll.
        self._wake = threading.Event()
        self._estop = StationEStop(
            EStopLatch(station_dir / "estop.json"), driver.device,
            lock=self._lock, halt=self._halt, wake=self._wake, rejections=self.rejections,
        )  # fmt: skip
        self._current: StartTrial | None = None
        self._state = "idle"
        self._overruns = 0
        self._last_status_s = 0.0
        self._last_resend_s = 0.0
        self._declare()
        self._filer = StationFiler(
            station.id, driver.device_kind, driver.device,
            raw_dir=raw_dir, period_s=self._period_s, outbox=self._outbox,
            pub_trial=self._pub_trial, pub_event=self._pub_event,
        )  # fmt: skip
        self._loop = TrialLoop(
            station, self._period_s, round(ticks_per_frame),
            halt=self._halt,
            stop_reason=self._stop_reason,
            enter_safe_state=driver.device.enter_safe_state,
            publish_frame=self._pub_telemetry.put,
            between_frames=self._publish_status_if_due,
        )  # fmt: skip
        if self._estop.restore(session, self._keys):
            with self._lock:
                self._state = "estop"

    # -- bus wiring -------------------------------------------------------------------------

    def _declare(self) -> None:
        keys, sid = self._keys, self._station.id
        s = self._session
        self._pub_status = s.declare_publisher(keys.station(sid, "status"))
        self._pub_telemetry = s.declare_publisher(
            keys.station(sid, "telemetry"), congestion_control=zenoh.CongestionControl.DROP
        )
        self._pub_trial = s.declare_publisher(keys.station(sid, "trial"))
        self._pub_event = s.declare_publisher(keys.station(sid, "event"))
        self._handles = [
            s.declare_queryable(keys.station(sid, "cmd"), self._on_command),
            # Its own raw files, chunk by chunk, for a coordinator's export (BIDS).
            declare_raw_files(s, keys.station(sid, "raw"), self._raw_dir, self.rejections),
            s.declare_subscriber(keys.station(sid, "ack"), self._on_ack),
            s.declare_subscriber(keys.estop_commands, self._estop.on_command),
            s.liveliness().declare_subscriber(
                keys.alive("scheduler", "*"), self._watchdog.on_liveliness, history=True
            ),
            s.declare_subscriber(keys.scheduler_heartbeat, self._watchdog.on_heartbeat),
            s.liveliness().declare_token(keys.alive("station", sid)),
        ]

    def _reject(self, topic: str, err: Exception) -> None:
        # The counter logs each new reason and a periodic summary: a flood is not logged.
        self.rejections.reject(topic, err)

    @guarded_callback("cmd")
    def _on_command(self, query: zenoh.Query) -> None:
        try:
            if query.payload is None:
                raise ProtocolError("command query has no payload")
            command = decode_one_of(query.payload, (StartTrial, AbortTrial))
        except ProtocolError as err:
            self._reject("cmd", err)
            query.reply(query.key_expr, encode(CommandReply(accepted=False, reason=str(err))))
            return
        reply = self._take(command)
        query.reply(query.key_expr, encode(reply))

    def _take(self, command: StartTrial | AbortTrial) -> CommandReply:
        with self._lock:
            if isinstance(command, AbortTrial):
                running = self._current is not None and self._current.trial_id == command.trial_id
                if running:
                    self._flags.abort_reason = f"aborted by scheduler: {command.reason}"
                    self._halt.set(True)
                return CommandReply(accepted=running, reason="" if running else "not running")
            if self._current is not None and self._current.trial_id == command.trial_id:
                return CommandReply(accepted=True, reason="already running")
            if self._filer.resend_result(command.trial_id):
                # Ran before (the asker missed the result): sent again, never rerun; under an
                # e-stop too, since it moves nothing.
                return CommandReply(accepted=True, reason="already done")
            if self._estop.engaged:
                return CommandReply(accepted=False, reason="e-stop engaged")
            if self._current is None and (button := self._driver.device.pressed_estop()):
                # Refused, not filed: a plan would otherwise use up its trials on the button.
                return CommandReply(accepted=False, reason=f"e-stop engaged ({button} pressed)")
            if self._current is not None or self._commands:
                return CommandReply(accepted=False, reason="busy")
            # Refused, not run: a plan with a typo would otherwise file an aborted trial per
            # planned trial (the runtime files every trial it takes).
            for name, value, offered in (
                ("task", command.task, self._driver.tasks()),
                ("mode", command.mode, self._driver.modes()),
            ):
                if value not in offered:
                    return CommandReply(
                        accepted=False, reason=f"{name} {value!r} not offered; {name}s: {offered}"
                    )
            self._commands.append(command)
            self._wake.set()
            return CommandReply(accepted=True)

    @guarded_callback("ack")
    def _on_ack(self, sample: zenoh.Sample) -> None:
        try:
            ack = decode_one_of(sample.payload, (TrialAck, SafetyAck))
        except ProtocolError as err:
            self._reject("ack", err)
            return
        if isinstance(ack, SafetyAck):
            self._outbox.acknowledge_event(ack.event_id)
        else:
            self._outbox.acknowledge(ack.trial_id)

    # -- loop -------------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask the loop to finish: a running trial is aborted into the safe state."""
        with self._lock:
            self._flags.stopping = True
            self._halt.set(True)
        self._wake.set()

    def run(self) -> None:
        """Serve commands until `stop()`; resend unacknowledged results meanwhile."""
        self._driver.device.enter_safe_state()
        if self._station.clock == "realtime":
            enter_realtime(self._station.realtime)
        try:
            while True:
                self._wake.clear()  # before looking: work that comes after wakes the wait
                with self._lock:
                    if self._flags.stopping:
                        break
                    command = self._commands.pop(0) if self._commands else None
                    if command is not None:
                        # Current from the moment it leaves the queue: a repeat of its command
                        # (a scheduler asking again) is "already running", never queued twice.
                        self._current = command
                    estops = self._estop.heard_any()
                    # "safe" (after an abort) stays until the next trial; "estop" until released.
                    if self._estop.engaged:
                        self._state = "estop"
                    elif self._state == "estop":
                        self._state = "idle"
                if estops:
                    self._estop.answer(self._filer)
                if command is not None:
                    self._run_trial(command)
                self._housekeeping(force_status=command is not None)
                self._wake.wait(_IDLE_POLL_S)
        finally:
            self._driver.device.enter_safe_state()
            # An engage heard while stopping is latched all the same.
            self._estop.answer(self._filer)
            self._publish_status()
            self._outbox.close()

    def _housekeeping(self, *, force_status: bool = False) -> None:
        now = time.monotonic()
        if force_status or now - self._last_status_s >= _STATUS_PERIOD_S:
            self._publish_status()
        if now - self._last_resend_s >= _RESEND_PERIOD_S:
            self._last_resend_s = now
            self._filer.resend_due(_RESEND_PERIOD_S)

    def _publish_status_if_due(self) -> None:
        if time.monotonic() - self._last_status_s >= _STATUS_PERIOD_S:
            self._publish_status()

    def _publish_status(self) -> None:
        self._last_status_s = time.monotonic()
        current = self._current
        status = StationStatus(
            station_id=self._station.id,
            device_kind=self._driver.device_kind,
            state=self._state,  # type: ignore[arg-type]
            tasks=self._driver.tasks(),
            patient_id=current.patient_id if current else None,
            trial_id=current.trial_id if current else None,
            task=current.task if current else None,
            difficulty=current.difficulty if current else None,
            device_time_s=self._driver.device.time_s,
            loop_overruns=self._overruns,
            rejected_messages=self.rejections.total,
            rejections=self.rejections.by_reason(),
            pending_results=len(self._outbox),
            storage_fault=self._outbox.fault,
            link=self._driver.device.link_counters(),
            sent_at=utc_now(),
        )
        self._pub_status.put(encode(status))

    def _stop_reason(self, armed_at: float) -> str:
        """Why the running trial must stop now, or "" to go on (read between ticks).

        `armed_at` (monotonic) is the trial's start, from which the scheduler watchdog is armed.
        """
        with self._lock:
            flags = self._flags
            if flags.stopping:
                return "station_shutdown"
            if self._estop.engaged:
                return "estop"
            if flags.abort_reason:
                return flags.abort_reason
        return "scheduler_link_lost" if self._watchdog.lost(armed_at) else ""

    def _drive(self, command: StartTrial) -> tuple[TrialProgram | None, LoopRun | None, str]:
        """Start the trial's program and run its loop: the program, the loop's run (None if
        either did not start or failed) and why it stopped ("" if it ran to its end)."""
        try:
            program = self._driver.start_trial(
                task=command.task,
                mode=command.mode,
                difficulty=command.difficulty,
                duration_s=command.duration_s,
                seed=command.seed,
                patient=command.patient,
                learned_state=command.learned_state,
            )
        except (ValueError, GymError) as err:
            # A bad trial command (unknown mode, invalid patient) is refused as an aborted trial.
            return None, None, f"invalid_command: {err}"
        except Exception as err:  # a fault in the driver must not end the station's loop
            log.exception("trial %s: the driver could not start it", command.trial_id)
            return None, None, f"internal_error: {type(err).__name__}: {err}"
        try:
            realtime = self._station.clock == "realtime"
            with collector_paused(realtime and self._station.realtime.pause_collector):
                run = self._loop.run(command.trial_id, program, command.duration_s)
        except PhysicsError as err:
            return program, None, f"physics_error: {err}"
        except Exception as err:  # a fault in the device code must still end in the safe state
            log.exception("trial %s: the device code failed", command.trial_id)
            return program, None, f"internal_error: {type(err).__name__}: {err}"
        return program, run, run.reason

    def _run_trial(self, command: StartTrial) -> None:
        started_at = utc_now()
        with self._lock:
            self._flags.abort_reason = ""
            self._halt.set(self._flags.stopping or self._estop.engaged)
            self._state = "running"
        self._publish_status()
        program, run, abort_reason = self._drive(command)
        # After every trial, not only an aborted one: no actuator command is left applied.
        self._driver.device.enter_safe_state()
        # Filed at normal priority: it takes no core from another station's loop or I/O.
        with normal_priority():
            self._file(command, program, run, abort_reason, started_at)

    def _file(
        self,
        command: StartTrial,
        program: TrialProgram | None,
        run: LoopRun | None,
        abort_reason: str,
        started_at: str,
    ) -> None:
        """File a trial that ended (its safety event first), and go idle."""
        rows = run.rows if run else np.zeros((0, 0), dtype=np.float32)
        loop_metrics, halted_at = (run.health(), run.halted_at) if run else ({}, 0.0)
        self._overruns += int(loop_metrics.get("loop_overruns", 0))
        if abort_reason == "estop":
            if not self._estop.answer(self._filer, trial_id=command.trial_id, halted_at=halted_at):
                # Stopped by the latch this station started with: no engage heard to time.
                self._filer.safety("estop", command.trial_id, estop_id=self._estop.latched_id)
        elif abort_reason:
            self._filer.safety(abort_reason, command.trial_id)
        self._filer.trial(
            command, program, rows,
            loop_metrics=loop_metrics, abort_reason=abort_reason, started_at=started_at,
        )  # fmt: skip
        with self._lock:
            self._current = None
            self._state = "safe" if abort_reason else "idle"
