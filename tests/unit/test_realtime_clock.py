"""The realtime clock's interrupt (a halt ends the sleep of the wait it falls in, once) and the
fast clock paced to a speed limit."""

from __future__ import annotations

import threading
import time

import pytest

from gym_core.clocks import PACE_SLEEP_S, PacedClock, RealtimeClock, make_clock
from gym_core.config import StationConfig


def test_a_halt_ends_the_wait_it_falls_in() -> None:
    halt = threading.Event()
    clock = RealtimeClock(2.0, interrupt=halt)  # a period far longer than the test waits
    clock.start()
    threading.Timer(0.05, halt.set).start()
    started = time.perf_counter()
    assert clock.wait_for_tick() == 0.0
    assert time.perf_counter() - started < 1.0  # not the 2 s deadline


def test_an_event_left_set_interrupts_one_wait_only() -> None:
    halt = threading.Event()
    halt.set()
    clock = RealtimeClock(0.05, interrupt=halt)
    clock.start()
    assert clock.wait_for_tick() == 0.0  # at once, the deadline kept
    started = time.perf_counter()
    clock.wait_for_tick()  # sleeps to that same deadline: the loop stays paced
    clock.wait_for_tick()  # and a whole period more
    assert time.perf_counter() - started >= 0.05


def test_the_fast_clock_takes_no_interrupt() -> None:
    clock = make_clock("fast", 0.001, interrupt=threading.Event())
    clock.start()
    assert clock.wait_for_tick() == 0.0


def test_a_paced_fast_clock_never_runs_faster_than_its_limit() -> None:
    clock = make_clock("fast", 0.001, speed_limit=20.0)
    assert isinstance(clock, PacedClock)
    clock.start()
    started = time.perf_counter()
    for _ in range(1000):  # one simulated second
        assert clock.wait_for_tick() == 0.0
    assert time.perf_counter() - started >= 1.0 / 20.0 - PACE_SLEEP_S


def test_a_paced_clock_behind_by_a_stop_does_not_burst_to_catch_up() -> None:
    clock = PacedClock(0.001, 10.0)
    clock.start()
    time.sleep(0.3)  # the process stopped (SIGSTOP, a loaded machine): 3 s of ticks missed
    clock.wait_for_tick()  # re-anchored from now
    started = time.perf_counter()
    for _ in range(200):  # 0.2 simulated seconds: 20 ms of wall time at 10x
        clock.wait_for_tick()
    assert time.perf_counter() - started >= 0.02 - PACE_SLEEP_S


def test_a_halt_ends_a_paced_sleep_once() -> None:
    halt = threading.Event()
    clock = PacedClock(1.0, 0.5, interrupt=halt)  # each tick 2 s of wall time
    clock.start()
    halt.set()
    started = time.perf_counter()
    clock.wait_for_tick()  # interrupted at once
    assert time.perf_counter() - started < 1.0


def test_a_speed_limit_is_refused_on_the_realtime_clock() -> None:
    assert StationConfig(id="s", device="theradrive", fast_speed_limit=5.0).fast_speed_limit == 5.0
    with pytest.raises(ValueError, match="paces the fast clock only"):
        StationConfig(id="s", device="theradrive", clock="realtime", fast_speed_limit=5.0)
    with pytest.raises(ValueError, match="greater than 0"):
        StationConfig(id="s", device="theradrive", fast_speed_limit=0.0)
