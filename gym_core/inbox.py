"""Zenoh callbacks that queue what arrives, kind by kind, for one thread that serves it: woken
by the arrival itself, not by a polling timer.

The history service serves every kind of message on one thread, in a fixed order (commanded
trials before results), so it cannot block on one Zenoh channel. It used to poll its channels
with a 2 ms sleep between empty rounds: every result waited 1 ms for its acknowledgement on
average, more than the durable write itself (`benchmarks/RESULTS.md`, result to ack). Each
kind here is a bounded queue that a Zenoh callback fills: a full one blocks the callback, as a
full `zenoh.handlers.FifoChannel` would, so a flood slows its sender rather than growing
memory.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["Inbox"]


class Inbox:
    """Queues that wake one serving thread when anything arrives in any of them."""

    def __init__(self) -> None:
        self._arrived = threading.Event()

    def queue(self, capacity: int) -> tuple[Callable[[Any], None], queue.Queue[Any]]:
        """A Zenoh callback and the queue it fills (`capacity` items at most)."""
        items: queue.Queue[Any] = queue.Queue(maxsize=capacity)

        def arrive(item: Any) -> None:
            items.put(item)
            self._arrived.set()

        return arrive, items

    def wait(self, timeout_s: float) -> None:
        """Until something arrives (or `timeout_s`); what arrives from now on wakes the next
        wait, so nothing is left waiting between two drains."""
        self._arrived.wait(timeout_s)
        self._arrived.clear()

    @staticmethod
    def drain(items: queue.Queue[Any]) -> Any | None:
        """The next waiting item of one queue, or None."""
        try:
            return items.get_nowait()
        except queue.Empty:
            return None
