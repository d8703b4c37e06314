"""The order of a patient's trials: by each station's sequence number, never by arrival.

A station numbers the results it files (`TrialResult.station_seq`, kept in its outbox across
restarts), so its own trials are in the order it ran them whatever its wall clock did. Trials
of different stations are interleaved by their `order_key`: the history's number for each
trial's command (`order_seq`: the history records every command before the station gets it,
one counter for the clinic and on no clock), each station's trials staying in their own
order. Results without that number (from before it, or from an older station) are placed by
their `ended_at`, before every numbered one: a station whose clock jumped puts those in the
wrong place among the others' but never before its own earlier ones. Results from before
sequence numbers (`station_seq` None) come first in their station's run, by `ended_at`.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable
from itertools import groupby

from protocols import TrialResult

__all__ = ["in_trial_order", "is_later", "order_key"]


def _station_key(result: TrialResult) -> tuple[int, int, str, str]:
    seq = result.station_seq
    return (0 if seq is None else 1, seq or 0, result.ended_at, result.trial_id)


def order_key(result: TrialResult) -> str:
    """Where a trial goes among other stations' trials: its command's number, zero-padded
    after a "~" so that it sorts after every ISO `ended_at` (which starts with a digit) and in
    number order; else its `ended_at`. The history keeps it in a column (`placed_by`)."""
    if result.order_seq is None:
        return result.ended_at
    return f"~{result.order_seq:020d}"


def in_trial_order(results: Iterable[TrialResult]) -> list[TrialResult]:
    """Trials in the order they ran: by sequence within a station, merged by `order_key`."""
    by_station = sorted(results, key=lambda t: t.station_id)
    runs = [
        sorted(group, key=_station_key)
        for _sid, group in groupby(by_station, key=lambda t: t.station_id)
    ]
    # heapq.merge keeps each run's own order even where `order_key` disagrees with it.
    return list(heapq.merge(*runs, key=lambda t: (order_key(t), t.station_id)))


def is_later(result: TrialResult, than: TrialResult | None) -> bool:
    """Whether `result` ran after `than` (True if there is nothing to compare with)."""
    if than is None:
        return True
    if result.station_id == than.station_id:
        return _station_key(result) > _station_key(than)
    return (order_key(result), result.station_id) > (order_key(than), than.station_id)
