"""The station's 1 kHz loop: one trial program ticked under the station's clock.

Every row goes into the trial's raw record and, a frame of rows at a time, onto the bus as
telemetry. The loop owns no bus callbacks and no flags: the runtime hands it a `HaltFlag` its
callbacks set, and a `stop_reason` to ask why (`gym_core.runtime`).

In fast mode the loop runs as fast as the tick allows, so whatever the loop does besides the
tick is the station's overhead (issue 13: at most a quarter of the tick). Per tick it reads one
attribute, one clock and the program's `done`, and copies the row into a preallocated frame;
the frame is cast into the record, published and checked for a due status once per frame.
"""

from __future__ import annotations

import functools
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from devices.base import TrialProgram
from protocols import TelemetryHeader, encode_telemetry

from .clocks import RT_SPIN_WINDOW_S, SPIN_WINDOW_S, make_clock
from .config import StationConfig
from .errors import SafetyError

__all__ = ["WATCHDOG_PERIOD_S", "HaltFlag", "LoopRun", "TrialLoop"]

#: The scheduler watchdog is checked this often in wall time during a trial, at any clock.
WATCHDOG_PERIOD_S = 0.01


class HaltFlag:
    """Set by bus callbacks (e-stop, abort, shutdown), read by the loop at every tick without a
    lock (a plain attribute read is atomic). `event` mirrors it for the realtime clock, whose
    sleep a halt ends at once (`gym_core.clocks.RealtimeClock`): the loop then reaches the
    safe state within microseconds of the callback, not at the next period."""

    __slots__ = ("event", "requested")

    def __init__(self) -> None:
        self.requested = False
        self.event = threading.Event()

    def set(self, requested: bool) -> None:
        """Request a halt (True) or take the request back (False, at a trial's start)."""
        self.requested = requested
        if requested:
            self.event.set()
        else:
            self.event.clear()


@dataclass(frozen=True)
class LoopRun:
    """What one trial's loop leaves: its raw rows, why it stopped, its health."""

    rows: np.ndarray
    #: The stop reason ("" if the program ran its course, or a halt found no reason).
    reason: str
    #: When (monotonic) the loop put the device in its safe state on a stop; 0.0 if it did not.
    halted_at: float
    #: The loop's health metrics (pacing error, speed), worked out when called: by the trial's
    #: filing at normal priority, not between a halt and the loop's end, where their
    #: milliseconds for a long trial would keep another station's I/O thread off a core. Call
    #: it before the loop's next trial, which reuses the buffer it reads.
    health: Callable[[], dict[str, float]]


class TrialLoop:
    """Ticks trial programs for one station; `run` is one trial."""

    def __init__(
        self,
        station: StationConfig,
        period_s: float,
        ticks_per_frame: int,
        *,
        halt: HaltFlag,
        stop_reason: Callable[[float], str],
        enter_safe_state: Callable[[], None],
        publish_frame: Callable[[bytes], None],
        between_frames: Callable[[], None],
    ) -> None:
        """`stop_reason(armed_at)` says why the trial must stop now ("" to go on);
        `between_frames` runs after each telemetry frame (the runtime's status, when due)."""
        self._station = station
        self._period_s = period_s
        self._ticks_per_frame = ticks_per_frame
        self._halt = halt
        self._stop_reason = stop_reason
        self._enter_safe_state = enter_safe_state
        self._publish_frame = publish_frame
        self._between_frames = between_frames
        # Each wake-up's lateness, kept between trials: a list as long as a 600 s trial takes
        # half a millisecond to make and as long to free, and its free fell between a halt and
        # the end of the loop, at the loop's priority, where it kept another station's I/O
        # thread off the core that would hear the same e-stop (benchmarks/RESULTS.md).
        self._lateness: list[float] = []

    def run(self, trial_id: str, program: TrialProgram, duration_s: float) -> LoopRun:
        """Tick `program` until it is done, `duration_s` has run, a halt or a `SafetyError`.

        E-stop, abort and shutdown are seen at the next tick (callbacks set the halt flag); the
        scheduler watchdog is checked every `WATCHDOG_PERIOD_S` of wall time (one monotonic
        read a tick), whatever the clock and the telemetry rate.
        """
        period_s, frame = self._period_s, self._ticks_per_frame
        channels = program.telemetry_channels
        n_max = math.ceil(duration_s / period_s) + 1
        rows = np.empty((n_max, len(channels)), dtype=np.float32)
        # The frame being filled, in the rows' own float64, with one view per row made here:
        # a tick's copy is then one call with no cast, and the frame is cast into `rows` at once.
        staging = np.empty((frame, len(channels)))
        staged = list(staging)
        if len(self._lateness) < n_max:
            self._lateness = [0.0] * n_max  # a list's store costs a third of an array's
        lateness_s = self._lateness
        header = TelemetryHeader(
            station_id=self._station.id, trial_id=trial_id, seq=0, t0_s=0.0,
            period_s=period_s, channels=channels,
        )  # fmt: skip
        spin = RT_SPIN_WINDOW_S if os.sched_getscheduler(0) != os.SCHED_OTHER else SPIN_WINDOW_S
        clock = make_clock(
            self._station.clock, period_s, spin_s=spin, interrupt=self._halt.event,
            speed_limit=self._station.fast_speed_limit,
        )  # fmt: skip
        # Locals: the loop body looks each up once a tick.
        halt, tick, wait, monotonic = self._halt, program.tick, clock.wait_for_tick, time.monotonic
        n, seq, sent, reason, halted_at = 0, 0, 0, "", 0.0
        wall_start = time.perf_counter()
        armed_at = next_check_at = monotonic()
        clock.start()
        while not program.done and n < n_max:
            if halt.requested:
                # The safe state at the very tick the loop stops (what `safe_after_s` measures).
                self._enter_safe_state()
                halted_at = monotonic()
                reason = self._stop_reason(armed_at)
                break
            if (now := monotonic()) >= next_check_at:
                next_check_at = now + WATCHDOG_PERIOD_S
                if reason := self._stop_reason(armed_at):
                    self._enter_safe_state()
                    halted_at = monotonic()
                    break
            try:
                staged[n - sent][...] = tick()
            except SafetyError as err:
                reason = err.reason
                break
            n += 1
            if n - sent == frame:
                rows[sent:n] = staging
                self._publish(header, rows[sent:n], seq, sent)
                sent, seq = n, seq + 1
                self._between_frames()
            lateness_s[n - 1] = wait()
        wall_s = time.perf_counter() - wall_start
        if n > sent:
            rows[sent:n] = staging[: n - sent]
            self._publish(header, rows[sent:n], seq, sent)
        health = functools.partial(self._loop_metrics, lateness_s, n, wall_s)
        return LoopRun(rows[:n], reason, halted_at, health)

    def _publish(self, header: TelemetryHeader, block: np.ndarray, seq: int, first: int) -> None:
        # A copy of the trial's header, validated once: a frame's fields are ours and valid.
        frame = header.model_copy(update={"seq": seq, "t0_s": first * self._period_s})
        self._publish_frame(encode_telemetry(frame, block))

    def _loop_metrics(self, lateness: list[float], ticks: int, wall_s: float) -> dict[str, float]:
        """Station health of one trial (its first `ticks` of `lateness`): pacing error
        (realtime) and speed (both clocks)."""
        lateness_s = np.array(lateness[:ticks])
        overruns = int(np.count_nonzero(lateness_s > self._period_s))
        metrics = {
            "loop_ticks": float(ticks),
            "loop_wall_s": wall_s,
            "loop_realtime_factor": ticks * self._period_s / wall_s if wall_s > 0 else 0.0,
            "loop_overruns": float(overruns),
        }
        if self._station.clock == "realtime" and ticks:
            p50, p99 = np.percentile(lateness_s, [50, 99])
            metrics |= {
                "loop_lateness_p50_us": p50 * 1e6,
                "loop_lateness_p99_us": p99 * 1e6,
                "loop_lateness_max_us": float(lateness_s.max()) * 1e6,
            }
        return metrics
