"""The history store's trial order, worked out in SQL a page at a time
(`gym_core.history_order`), is `gym_core.trial_order`'s, whatever the stations' clocks did and
in whatever order their results arrived, and so is the learned state it gives; and the parts
of one read put together are those trials, each once, however the parts are cut."""

from __future__ import annotations

import tempfile
from pathlib import Path
from unittest import mock

from hypothesis import given, settings
from hypothesis import strategies as st

from gym_core import history_parts
from gym_core.history import HistoryStore
from gym_core.history_parts import HistoryParts
from gym_core.trial_order import in_trial_order
from protocols import HistoryPart, HistoryQuery, TrialResult
from tests.factories import trial_result

#: Per trial: station, sequence number (None: a release before them), second it ended (few, so
#: that clocks tie and jump back), session, device kind, whether it kept a learned state, and
#: the history's number for its command (None: a release before them; drawn freely, so that
#: numbers tie and disagree with the stations' own order too).
_TRIAL = st.tuples(
    st.sampled_from(("td1", "td2", "wrex")),
    st.none() | st.integers(0, 12),
    st.integers(0, 9),
    st.sampled_from(("s1", "s2")),
    st.sampled_from(("theradrive", "pneu_wrex")),
    st.booleans(),
    st.none() | st.integers(0, 30),
)
_Drawn = tuple[str, int | None, int, str, str, bool, int | None]


def _trials(drawn: list[_Drawn]) -> list[TrialResult]:
    return [
        trial_result(
            f"t{n:02d}", station_id=station, station_seq=seq, session_id=session,
            ended_at=f"2026-01-01T00:00:0{second}+00:00", device_kind=kind,
            learned_state={"n": [float(n)]} if learns else {}, order_seq=order,
        )
        for n, (station, seq, second, session, kind, learns, order) in enumerate(drawn)
    ]  # fmt: skip


def _read(parts: HistoryParts, session_id: str | None) -> list[HistoryPart]:
    got = [parts.answer(HistoryQuery(patient_id="p1", session_id=session_id))]
    while (after := got[-1].next_after) is not None:
        asked = HistoryQuery(
            patient_id="p1", session_id=session_id, after=after, through=got[-1].through
        )
        got.append(parts.answer(asked))
    return got


@settings(max_examples=60, deadline=None)
@given(
    st.lists(_TRIAL, max_size=24),
    st.randoms(use_true_random=False),
    st.integers(1, 4000),
    st.integers(1, 5),
)
def test_the_stored_order_is_the_trial_order_and_the_parts_hold_it_once(
    drawn: list[_Drawn], arrival, part_bytes: int, page: int
) -> None:
    trials = _trials(drawn)
    arrived = list(trials)
    arrival.shuffle(arrived)
    with tempfile.TemporaryDirectory() as folder, HistoryStore(Path(folder) / "h.sqlite") as store:
        for trial in arrived:
            store.store_trial(trial)
        # The latest completed trial's state, by kind, in trial order (whichever came last).
        learned = {
            t.device_kind: t.learned_state for t in in_trial_order(trials) if t.learned_state
        }
        assert store.learned_state("p1") == learned
        for session_id in (None, "s1"):
            mine = [t for t in trials if session_id in (None, t.session_id)]
            assert store.trials("p1", session_id=session_id) == in_trial_order(mine)
            ordered = [t.trial_id for t in in_trial_order(mine)]
            for n, after in enumerate([None, *ordered]):  # from the start, and after each
                rows = store.trial_rows("p1", session_id=session_id, after=after, page=page)
                assert [trial_id for trial_id, _text in rows] == ordered[n:]
            with mock.patch.object(history_parts, "PART_BYTES", part_bytes):
                parts = _read(HistoryParts(store), session_id)
            read = [t for part in parts for t in part.history.trials]
            assert read == in_trial_order(mine)
