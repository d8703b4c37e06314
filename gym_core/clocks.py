"""The two clocks (docs/architecture.md §1): `realtime` paces ticks to the wall clock, `fast`
does not.

The station loop calls `wait_for_tick()` once per control period; the same loop code runs
under both.

Every wall-clock stamp of the clinic (`ended_at`, `at`, ...) is read through `wall_now()` /
`utc_now()`, and nothing orders or times anything by it: order is by sequence numbers and
timeouts are monotonic. A test makes a host's clock jump by injection, in the environment of
one process: `REHAB_GYM_CLOCK_OFFSET_S` shifts every stamp from the start, and
`REHAB_GYM_CLOCK_JUMP_S` / `REHAB_GYM_CLOCK_JUMP_AFTER_S` shift them once the process has run
that long (an NTP step, a coordinator setting the clock by hand).
"""

from __future__ import annotations

import os
import threading
import time
from datetime import UTC, datetime, timedelta
from typing import Literal, Protocol

__all__ = [
    "CLOCK_JUMP_AFTER_ENV",
    "CLOCK_JUMP_ENV",
    "CLOCK_OFFSET_ENV",
    "PACE_SLEEP_S",
    "RT_SPIN_WINDOW_S",
    "SPIN_WINDOW_S",
    "Clock",
    "FastClock",
    "PacedClock",
    "RealtimeClock",
    "WallClock",
    "make_clock",
    "utc_now",
    "wall_now",
]

#: Seconds added to every wall-clock reading of this process (a host whose clock is off).
CLOCK_OFFSET_ENV = "REHAB_GYM_CLOCK_OFFSET_S"
#: Seconds the wall clock jumps by, once, `CLOCK_JUMP_AFTER_ENV` seconds after the start.
CLOCK_JUMP_ENV = "REHAB_GYM_CLOCK_JUMP_S"
CLOCK_JUMP_AFTER_ENV = "REHAB_GYM_CLOCK_JUMP_AFTER_S"

# Sleep until this close to the deadline, then spin: measured on this kind of machine,
# sleep-then-spin gives a p99 lateness near 100 us against 240 us for sleep alone. A thread at
# a real-time priority has no timer slack and wakes within tens of us, so it spins less, which
# leaves the CPU to the normal threads it shares the GIL with (benchmarks/RESULTS.md).
SPIN_WINDOW_S = 0.0004
RT_SPIN_WINDOW_S = 0.0001
# A paced loop sleeps once it is this far ahead of its due time: a few ms per sleep keeps the
# number of sleeps (and their ~60 us overshoot each) small against the ticks run between them.
PACE_SLEEP_S = 0.002
# A paced loop this far behind (a loaded machine, a stopped process) starts pacing from now
# instead of running the missed ticks back to back.
PACE_RESYNC_S = 0.1


class Clock(Protocol):
    """Paces the control loop."""

    period_s: float

    def start(self) -> None:
        """Mark tick zero as now."""

    def wait_for_tick(self) -> float:
        """Block until the next tick is due; return how late this wake-up was, in seconds."""


class FastClock:
    """Simulated time only: every tick is due at once."""

    def __init__(self, period_s: float) -> None:
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.period_s = period_s

    def start(self) -> None:
        """Nothing to mark: fast time has no wall-clock origin."""

    def wait_for_tick(self) -> float:
        """Return immediately, never late."""
        return 0.0


class _HaltableSleep:
    """A sleep that `interrupt` (an event a halt sets: e-stop, abort, shutdown) ends at once.
    A set event interrupts one sleep only (the next ones sleep as usual), so an event left set
    never unpaces the loop."""

    def __init__(self, interrupt: threading.Event | None) -> None:
        self._interrupt = interrupt
        self._interrupted = False

    def __call__(self, seconds: float) -> bool:
        """Sleep `seconds`; True if the interrupt ended the sleep."""
        if self._interrupt is None or self._interrupted:
            time.sleep(seconds)
            return False
        self._interrupted = self._interrupt.wait(seconds)
        return self._interrupted


class PacedClock:
    """Simulated time at most `speed` times the wall clock: ticks run back to back until they
    are `PACE_SLEEP_S` ahead of the wall clock, then the loop sleeps. Not a real-time clock
    (a tick's lateness is not measured): a simulated trial watched live at 10x, or one whose
    wall length is known without burning a core.

    `interrupt` ends a sleep at once, once (`_HaltableSleep`).
    """

    def __init__(
        self, period_s: float, speed: float, *, interrupt: threading.Event | None = None
    ) -> None:
        if period_s <= 0 or speed <= 0:
            raise ValueError(f"period_s and speed must be positive, got {period_s}, {speed}")
        self.period_s = period_s
        self._wall_period_s = period_s / speed
        self._next_s = 0.0
        self._sleep = _HaltableSleep(interrupt)

    def start(self) -> None:
        """Mark tick zero as now."""
        self._next_s = time.perf_counter() + self._wall_period_s

    def wait_for_tick(self) -> float:
        """Sleep when far enough ahead; never late (0.0)."""
        ahead = self._next_s - time.perf_counter()
        self._next_s += self._wall_period_s
        if ahead > PACE_SLEEP_S:
            self._sleep(ahead)
        elif ahead < -PACE_RESYNC_S:
            self._next_s = time.perf_counter() + self._wall_period_s
        return 0.0


class RealtimeClock:
    """Absolute-deadline pacing (no drift): tick n is due at start + n * period.

    `interrupt`, an event a halt (e-stop, abort, shutdown) sets, ends the sleep part of a wait
    at once (`_HaltableSleep`): the loop sleeps most of each period, so it otherwise heard a
    halt up to a period late. An interrupted wait returns 0.0 and keeps its deadline.
    """

    def __init__(
        self,
        period_s: float,
        spin_s: float = SPIN_WINDOW_S,
        *,
        interrupt: threading.Event | None = None,
    ) -> None:
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.period_s = period_s
        self._spin_s = spin_s
        self._next_s = 0.0
        self._sleep = _HaltableSleep(interrupt)

    def start(self) -> None:
        """Mark tick zero as now."""
        self._next_s = time.perf_counter() + self.period_s

    def wait_for_tick(self) -> float:
        """Sleep, then spin for the last stretch; skip missed deadlines instead of bursting."""
        deadline = self._next_s
        remaining = deadline - time.perf_counter()
        if remaining > self._spin_s and self._sleep(remaining - self._spin_s):
            return 0.0
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        lateness = now - deadline
        self._next_s = deadline + self.period_s
        if lateness > self.period_s:
            # Overrun: re-anchor rather than run the missed ticks back to back.
            self._next_s = now + self.period_s
        return lateness


class WallClock:
    """The wall clock, shifted by `offset_s`, and by `jump_s` more once `jump_after_s` of
    monotonic time has passed since it was made (both 0: the host's clock as it is)."""

    def __init__(
        self, *, offset_s: float = 0.0, jump_s: float = 0.0, jump_after_s: float = 0.0
    ) -> None:
        self.offset_s, self.jump_s = offset_s, jump_s
        self._jump_at_s = time.monotonic() + jump_after_s

    @classmethod
    def from_env(cls, environ: dict[str, str] | os._Environ[str] = os.environ) -> WallClock:
        """The clock the process's environment injects (no hidden jumps: docs/architecture.md
        §5.6)."""
        try:
            return cls(
                offset_s=float(environ.get(CLOCK_OFFSET_ENV, 0.0)),
                jump_s=float(environ.get(CLOCK_JUMP_ENV, 0.0)),
                jump_after_s=float(environ.get(CLOCK_JUMP_AFTER_ENV, 0.0)),
            )
        except ValueError as err:
            raise ValueError(f"clock injection: expected seconds as numbers, got {err}") from None

    def now(self) -> datetime:
        """The (shifted) wall-clock time, in UTC."""
        shift_s = self.offset_s
        if self.jump_s and time.monotonic() >= self._jump_at_s:
            shift_s += self.jump_s
        now = datetime.now(UTC)
        return now + timedelta(seconds=shift_s) if shift_s else now


_wall = WallClock.from_env()


def wall_now() -> datetime:
    """The process's wall-clock time in UTC: the one place every stamp is read from."""
    return _wall.now()


def utc_now() -> str:
    """Wall-clock time stamp, ISO 8601 in UTC with microseconds, for people (never order)."""
    return wall_now().isoformat(timespec="microseconds")


def make_clock(
    kind: Literal["fast", "realtime"],
    period_s: float,
    *,
    spin_s: float = SPIN_WINDOW_S,
    interrupt: threading.Event | None = None,
    speed_limit: float | None = None,
) -> Clock:
    """The clock a station's configuration names (`spin_s`, `interrupt`: see `RealtimeClock`;
    `speed_limit`: the `fast` clock paced, see `PacedClock`)."""
    if kind == "fast":
        if speed_limit is not None:
            return PacedClock(period_s, speed_limit, interrupt=interrupt)
        return FastClock(period_s)
    return RealtimeClock(period_s, spin_s, interrupt=interrupt)
