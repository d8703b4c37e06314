"""The history's inbox: an arrival wakes the serving thread (no polling timer), nothing that
arrives between two drains is left waiting, and a full queue holds its sender back."""

from __future__ import annotations

import threading
import time

from gym_core.inbox import Inbox


def test_an_arrival_wakes_a_waiting_thread_at_once() -> None:
    inbox = Inbox()
    arrive, items = inbox.queue(8)
    woken = threading.Event()

    def serve() -> None:
        inbox.wait(10.0)
        woken.set()

    thread = threading.Thread(target=serve)
    thread.start()
    time.sleep(0.05)
    assert not woken.is_set()
    arrive("result")
    assert woken.wait(5.0)  # not the 10 s timeout
    thread.join()
    assert inbox.drain(items) == "result" and inbox.drain(items) is None


def test_what_arrives_between_two_drains_wakes_the_next_wait() -> None:
    inbox = Inbox()
    arrive, items = inbox.queue(8)
    arrive(1)
    inbox.wait(1.0)
    arrive(2)  # after the wait, before the drain: the next wait must not sleep on it
    assert [inbox.drain(items), inbox.drain(items)] == [1, 2]
    started = time.monotonic()
    inbox.wait(5.0)
    assert time.monotonic() - started < 1.0


def test_a_full_queue_holds_its_sender_until_it_is_drained() -> None:
    inbox = Inbox()
    arrive, items = inbox.queue(2)
    arrive("a")
    arrive("b")
    sender = threading.Thread(target=arrive, args=("c",))
    sender.start()
    sender.join(0.2)
    assert sender.is_alive()  # blocked, not dropped
    assert inbox.drain(items) == "a"
    sender.join(5.0)
    assert not sender.is_alive()
    assert [inbox.drain(items), inbox.drain(items), inbox.drain(items)] == ["b", "c", None]
