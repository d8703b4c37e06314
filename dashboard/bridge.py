"""Zenoh -> rerun: what the clinic's processes publish, logged for the coordinator's viewer.

Runs in the dashboard's own process, never in a control loop (docs/architecture.md §5.10).
Telemetry publishers drop frames under congestion, so a slow viewer slows nobody but itself.
The bridge drains FIFO channels from its own thread and logs high-rate signals in columns
(`send_columns`), decimated to `signal_hz` of device time. The overview (the board and its
per-quantity plots) is `dashboard.overview`'s.

Timelines: `sim_time` is each station's simulated time, continued across its trials (trial k
starts where trial k-1 ended, as the dashboard saw them); `trial` counts a station's trials.

Every message is checked before it is drawn: a station must be in the clinic file and name
itself in the payload of its own key, a telemetry frame must keep its trial's channels and a
sane period, learned state must hold numbers. Anything else is rejected with a reason and
counted (`rejections`); the bridge never stops on what it hears.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import zenoh

from gym_core.config import ClinicConfig
from gym_core.errors import ProtocolError
from gym_core.exports.records import ENGINE_PREFIX
from protocols import (
    ClinicKeys,
    EStopCommand,
    EStopState,
    RejectionCounter,
    SafetyEvent,
    SessionEvent,
    StationStatus,
    TelemetryHeader,
    TrialResult,
    decode,
    decode_telemetry,
)
from protocols.codec import refusal

from .overview import ClinicOverview
from .scenes import log_device_scene, log_static_scene
from .styles import series_style

__all__ = ["DashboardBridge"]

log = logging.getLogger(__name__)

_OVERVIEW_PERIOD_S = 0.5
#: Decimated rows per `send_columns` chunk (one second of device time at 100 Hz).
_SIGNAL_BATCH_ROWS = 100
#: ... or whatever is buffered, once it is this old in wall time (the live view lags by it).
_SIGNAL_FLUSH_S = 0.3
#: Telemetry periods the timeline can draw (1 MHz to 0.1 Hz), and its span of device time.
_PERIOD_RANGE_S = (1e-6, 10.0)
_MAX_TIME_S = 1e9
#: The device's 3D scene is drawn at most this often per station, in wall time: a viewer
#: shows no more, and building its archetypes was two thirds of the dashboard's CPU when a
#: fast-clock station at 10x sent 200 frames a second (the signals keep every frame).
_SCENE_MAX_HZ = 30.0


@dataclass
class _StationView:
    """What the dashboard remembers of one station."""

    device_kind: str = "?"
    status: StationStatus | None = None
    trial_id: str = ""
    time_offset_s: float = 0.0
    last_time_s: float = 0.0
    trials: int = 0
    last_state: str = ""
    channels: tuple[str, ...] = ()
    pending_times: list[np.ndarray] = field(default_factory=list)
    pending_rows: list[np.ndarray] = field(default_factory=list)
    pending_since_s: float = 0.0
    scene_due_s: float = 0.0


class DashboardBridge:
    """Subscribes to one clinic and logs it into the current rerun recording."""

    def __init__(
        self,
        clinic: ClinicConfig,
        session: zenoh.Session,
        *,
        signal_hz: float = 100.0,
        recording: rr.RecordingStream | None = None,
    ) -> None:
        self._keys = keys = ClinicKeys(clinic.name)
        self._rec = recording
        self._signal_hz = signal_hz
        self.rejections = RejectionCounter("dashboard")
        self._stations: dict[str, _StationView] = {
            s.id: _StationView(device_kind=s.device) for s in clinic.stations
        }
        self.overview = ClinicOverview(recording)
        # A station resends a result until the history acknowledges it, and republishes a
        # finished one when its command is repeated: count and plot each trial once.
        self._trial_ids: set[str] = set()
        # The scheduler resends a session event until the history acknowledges it: log once.
        self._session_event_ids: set[str] = set()
        self._last_overview_s = 0.0
        fifo = zenoh.handlers.FifoChannel
        self._subs = {
            "status": session.declare_subscriber(keys.station("*", "status"), fifo(1024)),
            "telemetry": session.declare_subscriber(keys.station("*", "telemetry"), fifo(4096)),
            "trial": session.declare_subscriber(keys.station("*", "trial"), fifo(1024)),
            "event": session.declare_subscriber(keys.station("*", "event"), fifo(1024)),
            "session": session.declare_subscriber(keys.session_events, fifo(1024)),
            "estop": session.declare_subscriber(keys.estop_commands, fifo(256)),
        }
        # The latch as the history keeps it, asked once without waiting: replies land in a
        # channel `poll` drains (a dashboard started mid-e-stop shows it engaged).
        self._estop_query = session.get(keys.estop_state, handler=fifo(4), timeout=5.0)
        self._handlers = {
            "status": self._on_status,
            "telemetry": self._on_telemetry,
            "trial": self._on_trial,
            "event": self._on_safety,
            "session": self._on_session,
            "estop": self._on_estop,
        }
        self._token = session.liveliness().declare_token(keys.alive("dashboard", "main"))
        self.frames_logged = 0

    def serve(self, stop: threading.Event) -> None:
        """Drain and log until `stop` is set."""
        while not stop.is_set():
            if not self.poll():
                time.sleep(0.005)
        for station_id, view in self._stations.items():
            self._flush_signals(view, station_id)
        self._log_overview(force=True)

    def poll(self) -> bool:
        """Log whatever is waiting; True if anything was."""
        busy = False
        for name, sub in self._subs.items():
            while (sample := sub.try_recv()) is not None:
                busy = True
                try:
                    self._handlers[name](sample)
                except ProtocolError as err:
                    self.rejections.reject(name, err)
                except Exception as err:  # the last line: the dashboard stays up
                    if self.rejections.reject(name, err, internal=True):
                        log.error("internal error drawing a %s message", name, exc_info=err)
        busy |= self._poll_estop_state()
        now = time.monotonic()
        for station_id, view in self._stations.items():
            if view.pending_rows and now - view.pending_since_s > _SIGNAL_FLUSH_S:
                self._flush_signals(view, station_id)
        self._log_overview()
        return busy

    # -- per message kind -------------------------------------------------------------------

    def _view(self, sample: zenoh.Sample, station_id: str) -> _StationView:
        """The view of the station whose key carried `sample`, which must be `station_id`."""
        key_station = ClinicKeys.chunk(str(sample.key_expr), -2)
        if station_id != key_station:
            raise refusal(
                "wrong_sender", f"station_id {station_id!r} on the key of station {key_station!r}"
            )
        view = self._stations.get(station_id)
        if view is None:
            raise refusal("unknown_station", f"station {station_id!r} is not in the clinic file")
        return view

    def _on_status(self, sample: zenoh.Sample) -> None:
        status = decode(sample.payload, StationStatus)
        view = self._view(sample, status.station_id)
        view.status, view.device_kind = status, status.device_kind
        if status.state != view.last_state:
            view.last_state = status.state
            self._set_time(view)
            rr.log(
                f"stations/{status.station_id}/state",
                rr.TextLog(f"{status.state} {status.trial_id or ''}", level=_LEVELS[status.state]),
                recording=self._rec,
            )

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        header, rows = decode_telemetry(sample.payload)
        view = self._view(sample, header.station_id)
        _check_drawable(header, view)
        if header.trial_id != view.trial_id:
            self._flush_signals(view, header.station_id)
            view.trial_id = header.trial_id
            view.time_offset_s = view.last_time_s
            if header.channels != view.channels:
                view.channels = header.channels
                self._log_series_styles(view, header.station_id)
        step = max(1, round(1.0 / (self._signal_hz * header.period_s)))
        first = (-round(header.t0_s / header.period_s)) % step
        picked = rows[first::step]
        view.last_time_s = float(view.time_offset_s + header.t0_s + len(rows) * header.period_s)
        if not len(picked):
            return
        ticks = np.arange(first, len(rows), step)
        if not view.pending_rows:
            view.pending_since_s = time.monotonic()
        view.pending_times.append(view.time_offset_s + header.t0_s + ticks * header.period_s)
        view.pending_rows.append(picked)
        if sum(len(t) for t in view.pending_times) >= _SIGNAL_BATCH_ROWS:
            self._flush_signals(view, header.station_id)
        now = time.monotonic()
        if now >= view.scene_due_s:
            view.scene_due_s = now + 1.0 / _SCENE_MAX_HZ
            log_device_scene(view.device_kind, header, picked[-1], header.station_id, self._rec)
        self.frames_logged += 1

    def _log_series_styles(self, view: _StationView, station_id: str) -> None:
        """Colours and names of each signal (static), and the device's fixed scenery."""
        for channel in view.channels:
            color, name = series_style(channel)
            rr.log(
                f"stations/{station_id}/signals/{channel}",
                rr.SeriesLines(colors=[color], names=[name]),
                static=True,
                recording=self._rec,
            )
        log_static_scene(view.device_kind, station_id, self._rec)

    def _flush_signals(self, view: _StationView, station_id: str) -> None:
        """One `send_columns` per channel for everything buffered (few, large chunks)."""
        if not view.pending_rows:
            return
        times = np.concatenate(view.pending_times)
        rows = np.concatenate(view.pending_rows)
        view.pending_times.clear()
        view.pending_rows.clear()
        index = [rr.TimeColumn("sim_time", duration=times)]
        base = f"stations/{station_id}/signals"
        for column, channel in enumerate(view.channels):
            if channel == "time_s":
                continue  # the timeline already is the time
            rr.send_columns(
                f"{base}/{channel}",
                indexes=index,
                columns=rr.Scalars.columns(scalars=rows[:, column]),
                recording=self._rec,
            )

    @property
    def trials_logged(self) -> int:
        """Distinct trials logged so far."""
        return len(self._trial_ids)

    def _on_trial(self, sample: zenoh.Sample) -> None:
        result = decode(sample.payload, TrialResult)
        view = self._view(sample, result.station_id)
        if result.trial_id in self._trial_ids:
            return
        learned = _drawable_learned_state(result.learned_state)
        self._trial_ids.add(result.trial_id)
        view.trials += 1
        rr.set_time("trial", sequence=view.trials, recording=self._rec)
        self._set_time(view)
        for name, value in result.metrics.items():
            if not name.startswith(ENGINE_PREFIX):
                rr.log(
                    f"stations/{result.station_id}/trials/{name}",
                    rr.Scalars(value),
                    recording=self._rec,
                )
        self.overview.trial(result)
        rr.log(
            f"patients/{result.patient_id}/schedule",
            rr.TextLog(
                f"{result.trial_id} on {result.station_id}: {result.task} ({result.mode}), "
                f"difficulty {result.difficulty:g}, {result.status}",
                level="INFO" if result.status == "completed" else "WARN",
            ),
            recording=self._rec,
        )
        self._log_learned_state(result.station_id, learned)

    def _log_learned_state(self, station_id: str, learned: dict[str, Any]) -> None:
        base = f"stations/{station_id}"
        amplitudes = learned.get("spatial_single")
        if amplitudes is not None and amplitudes.size == _WREX_PARAMETERS:
            # Pneu-WREX: the vertical RBF amplitudes (N) of eq. 2 of seed 002 on the 8 x 5 x 3
            # grid, i.e. the assistance field Y a-hat at the grid nodes.
            vertical = amplitudes.reshape(3, 8, 5, 3)[2]
            rr.log(
                f"{base}/assistance_field_z_n",
                rr.Tensor(vertical, dim_names=["x", "y", "z"]),
                recording=self._rec,
            )
        for task, difficulty in learned.get("difficulty", {}).items():
            rr.log(f"{base}/difficulty/{task}", rr.Scalars(difficulty), recording=self._rec)
        values = learned.get("stiffness_nodes_nm_per_rad")
        if values is not None and values.size:
            # The Theradrive's 17-region assist/resist map (seed 004 §2.4.1), after the trial.
            # Nodes 1/16 revolution apart, centred on the vertical crank (0 rad).
            angles_deg = np.linspace(-180.0, 180.0, values.size)
            rr.log(
                f"{base}/stiffness_map",
                rr.BarChart(values, abscissa=angles_deg, color=[200, 90, 60]),
                recording=self._rec,
            )

    def _on_safety(self, sample: zenoh.Sample) -> None:
        event = decode(sample.payload, SafetyEvent)
        self._set_time(self._view(sample, event.station_id))
        self.overview.estop.heard_answer(event)
        rr.log(
            f"stations/{event.station_id}/safety",
            rr.TextLog(f"{event.reason} (trial {event.trial_id}) {event.detail}", level="WARN"),
            recording=self._rec,
        )
        rr.log(
            "clinic/events",
            rr.TextLog(f"SAFETY {event.station_id}: {event.reason}", level="WARN"),
            recording=self._rec,
        )

    def _on_estop(self, sample: zenoh.Sample) -> None:
        command = decode(sample.payload, EStopCommand)
        sender = ClinicKeys.chunk(str(sample.key_expr), -1)
        if command.by != sender:
            raise refusal("wrong_sender", f"e-stop by {command.by!r} on the key of {sender!r}")
        self.overview.estop.heard_command(command)
        verb = "ENGAGED" if command.engaged else "released"
        rr.log(
            "clinic/events",
            rr.TextLog(
                f"E-STOP {verb} by {command.by} {command.reason}".rstrip(),
                level="ERROR" if command.engaged else "INFO",
            ),
            recording=self._rec,
        )

    def _poll_estop_state(self) -> bool:
        if self._estop_query is None:
            return False
        try:
            reply = self._estop_query.try_recv()
        except zenoh.ZError:  # the query is over (answered or timed out)
            self._estop_query = None
            return False
        if reply is None:
            return False
        if reply.ok is not None:
            self.overview.estop.heard_state(decode(reply.ok.payload, EStopState))
        return True

    def _on_session(self, sample: zenoh.Sample) -> None:
        event = decode(sample.payload, SessionEvent)
        if event.event_id is not None:
            if event.event_id in self._session_event_ids:
                return
            self._session_event_ids.add(event.event_id)
        level = "WARN" if event.event in ("interrupted", "abandoned") else "INFO"
        rr.log(
            "clinic/events",
            rr.TextLog(
                f"session {event.session_id} ({event.patient_id}): {event.event} "
                f"{event.trials_done}/{event.trials_planned} {event.detail}",
                level=level,
            ),
            recording=self._rec,
        )

    def _set_time(self, view: _StationView) -> None:
        rr.set_time("sim_time", duration=view.last_time_s, recording=self._rec)

    def _log_overview(self, *, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_overview_s < _OVERVIEW_PERIOD_S:
            return
        self._last_overview_s = now
        # Static: the board shows the clinic as it is now at any cursor on any timeline (the
        # stations' simulated clocks differ); its history is in the events and schedules.
        rr.log(
            "clinic/overview",
            rr.TextDocument(self.overview_markdown(), media_type=rr.MediaType.MARKDOWN),
            static=True,
            recording=self._rec,
        )

    def overview_markdown(self) -> str:
        """The clinic board: the e-stop, one row per station, then one per patient seen."""
        stations = {sid: (v.device_kind, v.status, v.trials) for sid, v in self._stations.items()}
        return self.overview.markdown(stations)


#: 3 axes x 360 RBFs (8 x 5 x 3 grid) of the Pneu-WREX controller.
_WREX_PARAMETERS = 3 * 360
_LEVELS = {"idle": "INFO", "running": "INFO", "safe": "WARN", "estop": "ERROR"}


def _check_drawable(header: TelemetryHeader, view: _StationView) -> None:
    """Refuse a frame that validates but that the timeline cannot draw."""
    low, high = _PERIOD_RANGE_S
    if not low <= header.period_s <= high:
        raise refusal("unusable", f"telemetry period_s {header.period_s} outside {low}..{high}")
    if abs(header.t0_s) > _MAX_TIME_S:
        raise refusal("unusable", f"telemetry t0_s {header.t0_s} beyond {_MAX_TIME_S:g} s")
    if header.trial_id == view.trial_id and header.channels != view.channels:
        raise refusal(
            "unusable",
            f"channels changed within trial {header.trial_id}: "
            f"{len(view.channels)} {view.channels} -> {len(header.channels)} {header.channels}",
        )


def _drawable_learned_state(state: dict[str, Any]) -> dict[str, Any]:
    """The parts of a trial's learned state the dashboard draws, as numbers, or `unusable`."""
    drawable: dict[str, Any] = {}
    try:
        for name in ("spatial_single", "stiffness_nodes_nm_per_rad"):
            if state.get(name) is not None:
                drawable[name] = np.asarray(state[name], dtype=np.float64)
        if (values := drawable.get("stiffness_nodes_nm_per_rad")) is not None and values.ndim != 1:
            raise ValueError(f"stiffness_nodes_nm_per_rad has shape {values.shape}, not (n,)")
        difficulty = state.get("difficulty", {})
        if not isinstance(difficulty, dict):
            raise TypeError(f"difficulty is a {type(difficulty).__name__}, not a table")
        drawable["difficulty"] = {
            str(task): _number(value, f"difficulty.{task}") for task, value in difficulty.items()
        }
    except (ValueError, TypeError) as err:
        raise refusal("unusable", f"learned_state: {err}") from None
    return drawable


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{what} is {value!r}, not a number")
    return float(value)
