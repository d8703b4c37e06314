"""What a station files with the clinic's history: trial results and safety events.

Each is written to the station's durable outbox first, then put on the bus, and put again
(`resend_due`) until the history acknowledges it, so a history or a link that was down loses
nothing. A trial's raw rows are saved beside the outbox; its result names the file and its hash.
"""

from __future__ import annotations

import logging
import math
import uuid
from pathlib import Path

import numpy as np
import zenoh

from devices.base import Device, TrialOutcome, TrialProgram
from protocols import SafetyEvent, StartTrial, TrialResult, encode

from .clocks import utc_now
from .outbox import Outbox
from .raw_record import save_raw

__all__ = ["StationFiler"]

log = logging.getLogger(__name__)


class StationFiler:
    """Files one station's trial results and safety events (`outbox`, then the publishers)."""

    def __init__(
        self,
        station_id: str,
        device_kind: str,
        device: Device,
        *,
        raw_dir: Path,
        period_s: float,
        outbox: Outbox,
        pub_trial: zenoh.Publisher,
        pub_event: zenoh.Publisher,
    ) -> None:
        self._station_id = station_id
        self._device_kind = device_kind
        self._device = device
        self._raw_dir = raw_dir
        self._period_s = period_s
        self._outbox = outbox
        self._pub_trial = pub_trial
        self._pub_event = pub_event

    def safety(
        self,
        reason: str,
        trial_id: str | None,
        *,
        detail: str = "",
        estop_id: str | None = None,
        heard_at: str | None = None,
        safe_after_s: float | None = None,
    ) -> None:
        """File a safety event (an e-stop engage answered, a trial's abort)."""
        event = SafetyEvent(
            station_id=self._station_id,
            reason=reason,
            detail=detail,
            trial_id=trial_id,
            device_time_s=self._device.time_s,
            at=utc_now(),
            estop_id=estop_id,
            heard_at=heard_at,
            safe_after_s=safe_after_s,
            event_id=f"{self._station_id}-{uuid.uuid4().hex}",
        )
        log.warning("safety: %s (trial %s)", reason, trial_id)
        payload = encode(event)
        self._outbox.put_event(event.event_id, payload)
        self._pub_event.put(payload)

    def trial(
        self,
        command: StartTrial,
        program: TrialProgram | None,
        rows: np.ndarray,
        *,
        loop_metrics: dict[str, float],
        abort_reason: str,
        started_at: str,
    ) -> None:
        """File a finished trial: its raw rows, then its result (`program` None if it never
        started)."""
        outcome = _outcome(program, command.trial_id)
        metrics = {**outcome.metrics, **loop_metrics}
        metrics = {k: float(v) for k, v in metrics.items() if math.isfinite(v)}
        channels = program.telemetry_channels if program else ()
        raw = save_raw(self._raw_dir, command.trial_id, rows, channels, period_s=self._period_s)
        rule = command.success_rule
        result = TrialResult(
            trial_id=command.trial_id,
            session_id=command.session_id,
            trial_index=command.trial_index,
            phase=command.phase,
            session_index=command.session_index,
            patient_id=command.patient_id,
            station_id=self._station_id,
            device_kind=self._device_kind,
            task=command.task,
            mode=command.mode,
            difficulty=command.difficulty,
            status="aborted" if abort_reason else "completed",
            success=outcome.success and not abort_reason and (rule is None or rule.judge(metrics)),
            abort_reason=abort_reason,
            metrics=metrics,
            learned_state=outcome.learned_state,
            device_duration_s=self._device.time_s,
            started_at=started_at,
            ended_at=utc_now(),
            raw_data_path=raw.path,
            raw_sha256=raw.sha256,
            raw_error=raw.error,
            station_seq=self._outbox.next_seq(),
            order_seq=command.order_seq,
        )
        payload = encode(result)
        self._outbox.put(result.trial_id, payload)
        self._pub_trial.put(payload)

    def resend_result(self, trial_id: str) -> bool:
        """Put the filed result of `trial_id` again (its asker missed it); False if none."""
        if (done := self._outbox.result(trial_id)) is None:
            return False
        self._pub_trial.put(done)
        return True

    def resend_due(self, after_s: float) -> None:
        """Put again what the history has not acknowledged in `after_s`: only what it had a
        fair chance to acknowledge, so no resend storm."""
        self._outbox.flush()  # what a full or read-only disk refused, once it takes it
        for _trial_id, payload in self._outbox.resend_due(after_s):
            self._pub_trial.put(payload)
        for _event_id, payload in self._outbox.events_due(after_s):
            self._pub_event.put(payload)


def _outcome(program: TrialProgram | None, trial_id: str) -> TrialOutcome:
    """The program's outcome; an empty one if there is no program or it cannot say."""
    if program is not None:
        try:
            return program.outcome()
        except Exception:  # the trial is filed whatever the device code does
            log.exception("trial %s: the program's outcome failed", trial_id)
    return TrialOutcome(metrics={}, learned_state={}, success=False)
