"""A patient's stored trials in trial order, read a page at a time from the `trials_in_order`
index: a history is read for the trials it is asked for, never whole to be sorted first.

The order is `gym_core.trial_order`'s, by the same merge (`heapq.merge` of the stations' runs,
each in its sequence order, by `(placed_by, station_id)`: `placed_by` is the trial's
`trial_order.order_key`, kept in a column), each run read from the index as far as the merge
needs it. A later part takes the merge up after a trial X: X's run right after it,
every other run at its first trial the merge had not taken. The merge takes the lowest head;
a trial placed before an earlier one of its run waits for that one, as if it were placed where
the latest trial of its run up to it is (its `ran_by`, which never falls along a run). So the
merge took every trial of another station whose `ran_by` is below X's (or equal to it, for a
station that sorts before X's): its run up to the first trial placed after X's `ran_by` (or
at it). `tests/property/test_history_order_props.py` checks the two orders agree.

A mixin of `HistoryStore` (`gym_core.history`), which gives it `_read`.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from itertools import islice
from typing import Any

from protocols import TrialResult

from .history_rows import valid_rows

__all__ = ["TrialOrder", "run_seq", "trials_where"]

#: A trial's place in its station's run, as the index sorts it (`run_seq` is the station's
#: sequence number, -1 for a result from before them, which comes first).
_RUN = "(run_seq, ended_at, trial_id)"
_RUN_ORDER = "ORDER BY run_seq, ended_at, trial_id"

#: A trial as the merge sees it: placed_by, station, trial id, row.
_Placed = tuple[str, str, str, int]
#: Completed trials of a station read at a time, the latest first, for the learned state.
_LEARNING_PAGE = 8


def trials_where(
    patient_id: str, session_id: str | None, through: int | None
) -> tuple[str, tuple[str | int, ...]]:
    """The SQL condition (and its arguments) on `trials` of a patient's trials, optionally one
    session's, optionally those stored up to row `through`."""
    where, args = "patient_id = ?", (patient_id,)
    if session_id is not None:
        where, args = where + " AND session_id = ?", (*args, session_id)
    if through is not None:
        where, args = where + " AND rowid <= ?", (*args, through)
    return where, args


class TrialOrder:
    """Stored trials in trial order, through the store's `_read` (thread-safe under its lock)."""

    def trial_rows(
        self,
        patient_id: str,
        *,
        session_id: str | None = None,
        through: int | None = None,
        after: str | None = None,
        page: int = 64,
    ) -> Iterator[tuple[str, str]]:
        """A patient's stored trials (id, result JSON) in trial order, as `trials` has them but
        unread, `page` at a time as the caller goes on: from the first, or from the one after
        trial `after` (`KeyError` at once if it is not among them).

        Rows that no longer load keep the place they were stored with.
        """
        where, args = trials_where(patient_id, session_id, through)
        stations = self._stations(patient_id)
        if after is None:
            runs = [self._run(where, args, s, (), ">", page) for s in stations]
        else:
            runs = self._runs_after(where, args, stations, after, page)
        merged = heapq.merge(*runs, key=lambda placed: placed[:2])
        return self._results(merged, page)

    def _stations(self, patient_id: str) -> list[str]:
        """The stations a patient trained on: an index seek each, not a pass over the trials
        (some may have no trial in the part of the history asked for)."""
        rows = self._read(
            "WITH RECURSIVE station(id) AS (SELECT min(station_id) FROM trials "
            "WHERE patient_id = ?1 UNION ALL SELECT (SELECT min(station_id) FROM trials "
            "WHERE patient_id = ?1 AND station_id > station.id) FROM station "
            "WHERE station.id IS NOT NULL) SELECT id FROM station WHERE id IS NOT NULL",
            (patient_id,),
        )
        return [station for (station,) in rows]

    def _runs_after(
        self,
        where: str,
        args: tuple[str | int, ...],
        stations: list[str],
        after: str,
        page: int,
    ) -> list[Iterator[_Placed]]:
        """Each station's run from where the merge is once it has taken trial `after`."""
        found = self._read(
            f"SELECT station_id, run_seq, ended_at, trial_id FROM trials WHERE {where} "
            "AND trial_id = ?",
            (*args, after),
        )
        if not found:
            raise KeyError(after)
        station, *place = found[0]
        ran_by = self._ran_by(where, args, station, tuple(place))
        runs = []
        for other in stations:
            if other == station:
                runs.append(self._run(where, args, other, tuple(place), ">", page))
                continue
            # The merge took every trial of `other` placed before X's (ran_by, station).
            past = ">" if other < station else ">="
            first = self._read(
                f"SELECT run_seq, ended_at, trial_id FROM trials WHERE {where} "
                f"AND station_id = ? AND placed_by {past} ? {_RUN_ORDER} LIMIT 1",
                (*args, other, ran_by),
            )
            if first:
                runs.append(self._run(where, args, other, tuple(first[0]), ">=", page))
        return runs

    def _ran_by(
        self, where: str, args: tuple[str | int, ...], station: str, place: tuple[Any, ...]
    ) -> str:
        """The latest `placed_by` of a station's trials up to `place` in its run: a pass over
        that much of the index (its smallest entries), reading no result."""
        ((ran_by,),) = self._read(
            f"SELECT max(placed_by) FROM trials WHERE {where} AND station_id = ? "
            f"AND {_RUN} <= (?, ?, ?)",
            (*args, station, *place),
        )
        return ran_by

    def _run(
        self,
        where: str,
        args: tuple[str | int, ...],
        station: str,
        start: tuple[Any, ...],
        compare: str,
        page: int,
    ) -> Iterator[_Placed]:
        """One station's trials in run order from `start` (`compare`: ">" after it, ">=" from
        it; () from the first)."""
        while True:
            since = f" AND {_RUN} {compare} (?, ?, ?)" if start else ""
            rows = self._read(
                f"SELECT rowid, trial_id, run_seq, ended_at, placed_by FROM trials WHERE {where} "
                f"AND station_id = ?{since} {_RUN_ORDER} LIMIT ?",
                (*args, station, *start, page),
            )
            yield from ((placed, station, trial_id, row) for row, trial_id, *_r, placed in rows)
            if len(rows) < page:
                return
            start, compare = (rows[-1][2], rows[-1][3], rows[-1][1]), ">"

    def _results(self, merged: Iterator[_Placed], page: int) -> Iterator[tuple[str, str]]:
        """The results of the merged trials, read `page` at a time."""
        while batch := list(islice(merged, page)):
            marks = ", ".join("?" * len(batch))
            results = dict(
                self._read(
                    f"SELECT rowid, result FROM trials WHERE rowid IN ({marks})",
                    tuple(row for *_place, row in batch),
                )
            )
            yield from ((trial_id, results[row]) for _r, _s, trial_id, row in batch)

    def _latest_learning(self, patient_id: str, device_kind: str) -> TrialResult | None:
        """A patient's latest completed trial of a device kind that kept a learned state, in
        trial order: the latest of each station's run, by its `ran_by` and station."""
        where, args = trials_where(patient_id, None, None)
        latest: tuple[tuple[str, str], TrialResult] | None = None
        for station in self._stations(patient_id):
            trial = next(self._learning_back(where, args, device_kind, station), None)
            if trial is None:
                continue
            ran_by = self._ran_by(
                where, args, station, (run_seq(trial), trial.ended_at, trial.trial_id)
            )
            if latest is None or (ran_by, station) > latest[0]:
                latest = ((ran_by, station), trial)
        return None if latest is None else latest[1]

    def _learning_back(
        self, where: str, args: tuple[str | int, ...], device_kind: str, station: str
    ) -> Iterator[TrialResult]:
        """One station's completed trials of a kind that kept a learned state (and still
        load), the latest in its run first, read a few at a time."""
        before: tuple[Any, ...] = ()
        while True:
            since = f" AND {_RUN} < (?, ?, ?)" if before else ""
            rows = self._read(
                f"SELECT trial_id, result, run_seq, ended_at FROM trials WHERE {where} "
                f"AND station_id = ? AND device_kind = ? AND status = 'completed'{since} "
                "ORDER BY run_seq DESC, ended_at DESC, trial_id DESC LIMIT ?",
                (*args, station, device_kind, *before, _LEARNING_PAGE),
            )
            loaded = valid_rows([row[:2] for row in rows], TrialResult, "trials", [])
            yield from (t for t in loaded if t.learned_state)
            if len(rows) < _LEARNING_PAGE:
                return
            before = (rows[-1][2], rows[-1][3], rows[-1][0])


def run_seq(trial: TrialResult) -> int:
    """The `run_seq` column of a trial: its station sequence number, -1 without one."""
    return -1 if trial.station_seq is None else trial.station_seq
