"""The two clocks of DESIGN.md §1: `realtime` paces ticks to the wall clock, `fast` does not.

The station loop calls `wait_for_tick()` once per control period; the same loop code runs
under both.
"""

from __future__ import annotations

import time
from typing import Literal, Protocol

__all__ = ["Clock", "FastClock", "RealtimeClock", "make_clock"]

# Sleep until this close to the deadline, then spin: measured on this kind of machine,
# sleep-then-spin gives a p99 lateness near 100 us against 240 us for sleep alone (DESIGN.md §6).
_SPIN_WINDOW_S = 0.0004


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


class RealtimeClock:
    """Absolute-deadline pacing (no drift): tick n is due at start + n * period."""

    def __init__(self, period_s: float) -> None:
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.period_s = period_s
        self._next_s = 0.0

    def start(self) -> None:
        """Mark tick zero as now."""
        self._next_s = time.perf_counter() + self.period_s

    def wait_for_tick(self) -> float:
        """Sleep, then spin for the last stretch; skip missed deadlines instead of bursting."""
        deadline = self._next_s
        remaining = deadline - time.perf_counter()
        if remaining > _SPIN_WINDOW_S:
            time.sleep(remaining - _SPIN_WINDOW_S)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        lateness = now - deadline
        self._next_s = deadline + self.period_s
        if lateness > self.period_s:
            # Overrun: re-anchor rather than run the missed ticks back to back.
            self._next_s = now + self.period_s
        return lateness


def make_clock(kind: Literal["fast", "realtime"], period_s: float) -> Clock:
    """The clock a station's configuration names."""
    return FastClock(period_s) if kind == "fast" else RealtimeClock(period_s)
