"""Pydantic models of every control message on the clinic bus.

Each message carries `schema_version` and a `kind` tag, so a receiver can reject a payload
meant for another topic or written by an incompatible release, with a reason it can count.
Batched 1 kHz telemetry is not here: it travels as binary frames (`protocols.telemetry`).
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

__all__ = [
    "SCHEMA_VERSION",
    "AbortTrial",
    "Assessment",
    "ClinicSessionPlan",
    "ClinicSessionRequest",
    "CommandReply",
    "CommandedTrial",
    "EStopAnswer",
    "EStopCommand",
    "EStopState",
    "HistoryPart",
    "HistoryQuery",
    "Message",
    "PatientHistory",
    "PatientRecord",
    "PatientSchedule",
    "PauseRequest",
    "SafetyAck",
    "SafetyEvent",
    "ScheduleEntry",
    "SessionEvent",
    "SessionPlan",
    "SessionReply",
    "SessionRequest",
    "SessionResumeRequest",
    "StartTrial",
    "StationStatus",
    "SuccessRule",
    "TrialAck",
    "TrialResult",
]

SCHEMA_VERSION = 1

#: Identifiers become Zenoh key chunks and file names: no "/", "*", "$" or spaces.
Ident = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")]


#: A trial's part in an adaptive session: "" outside one (a fixed block).
Phase = Literal["", "pretest", "practice", "posttest"]


class Message(BaseModel):
    """Base of every bus message: frozen, strict about unknown fields, versioned."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    schema_version: Literal[1] = SCHEMA_VERSION


StationState = Literal["idle", "running", "safe", "estop"]


class StationStatus(Message):
    """Published by a station a few times a second and on every state change."""

    kind: Literal["station_status"] = "station_status"
    station_id: Ident
    device_kind: str
    state: StationState
    tasks: tuple[str, ...]
    patient_id: str | None = None
    trial_id: str | None = None
    task: str | None = None
    difficulty: float | None = None
    device_time_s: float = 0.0
    loop_overruns: int = 0
    rejected_messages: int = 0
    #: Rejected messages by `"topic: reason"` (`protocols.codec.RejectionCounter.by_reason`).
    rejections: dict[str, int] = Field(default_factory=dict)
    pending_results: int = 0
    #: What the station's own disk refused ("" while it takes every write): its results are
    #: held in memory and sent meanwhile (`gym_core.outbox`).
    storage_fault: str = ""
    #: What the station's device link counted since it opened (`devices.link.wire.LinkStats`:
    #: sent, received, corrupt, unauthenticated, ...); empty for a device in its own process.
    link: dict[str, float] = Field(default_factory=dict)
    #: The station's wall clock when it published this (ISO 8601): a reader compares it with
    #: its own to see a station whose clock is off, whose stamps in the history, reports and
    #: exports (`started_at`, `ended_at`) are off by as much.
    sent_at: str = ""

    def clock_offset_s(self, now: datetime) -> float | None:
        """How far ahead of `now` the station's clock was when it sent this (None: no stamp)."""
        try:
            return (datetime.fromisoformat(self.sent_at) - now).total_seconds()
        except (ValueError, TypeError):
            return None

    def link_faults(self) -> str:
        """The link's fault counters that are not zero, as "lost 3, unauthenticated 1"."""
        faults = ("corrupt", "unauthenticated", "duplicate", "reordered", "lost", "stale")
        return ", ".join(f"{k} {self.link[k]:g}" for k in faults if self.link.get(k))


class SuccessRule(BaseModel):
    """When a trial counts as a success: `minimum <= metrics[metric] <= maximum`.

    The scheduler sends its task's rule with each trial, so the `success` a station files is
    the verdict eq. 14 of seed 000 counts, on every device (a missing metric is a failure).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    metric: str
    minimum: float | None = None
    maximum: float | None = None

    def judge(self, metrics: Mapping[str, float]) -> bool:
        """Whether these metrics meet the rule."""
        value = metrics.get(self.metric)
        if value is None:
            return False
        low_ok = self.minimum is None or value >= self.minimum
        return low_ok and (self.maximum is None or value <= self.maximum)


class StartTrial(Message):
    """Scheduler -> station: run one trial (the station's `cmd` queryable)."""

    kind: Literal["start_trial"] = "start_trial"
    session_id: Ident
    trial_id: Ident
    #: Position of the trial in its session; retries of one trial share it.
    trial_index: int = Field(ge=0)
    patient_id: Ident
    task: str
    mode: str
    difficulty: float = Field(default=1.0, gt=0.0, le=10.0)
    duration_s: float = Field(gt=0.0, le=3600.0)
    seed: int = Field(ge=0)
    patient: dict[str, float] = Field(default_factory=dict)
    learned_state: dict[str, Any] | None = None
    #: Where the trial sits in an adaptive schedule (seed 000 §IV); carried into the result.
    phase: Phase = ""
    session_index: int = Field(default=0, ge=0)
    #: None: the device's own verdict (e.g. the trial ran to its end).
    success_rule: SuccessRule | None = None
    #: The history's number for this command (`CommandedTrial.order_seq`), carried into the
    #: result; None from a scheduler of an older release.
    order_seq: int | None = Field(default=None, ge=0, le=2**63 - 1)


class AbortTrial(Message):
    """Scheduler -> station: stop the running trial and go to the safe state."""

    kind: Literal["abort_trial"] = "abort_trial"
    trial_id: Ident
    reason: str


class CommandReply(Message):
    """Station -> scheduler: whether a command was taken, and why not."""

    kind: Literal["command_reply"] = "command_reply"
    accepted: bool
    reason: str = ""


TrialStatus = Literal["completed", "aborted"]


class TrialResult(Message):
    """Station -> all: one finished trial. Stored idempotently by `trial_id`."""

    kind: Literal["trial_result"] = "trial_result"
    trial_id: Ident
    session_id: Ident
    trial_index: int = Field(ge=0)
    phase: Phase = ""
    session_index: int = Field(default=0, ge=0)
    patient_id: Ident
    station_id: Ident
    device_kind: str
    task: str
    mode: str
    difficulty: float
    status: TrialStatus
    success: bool
    abort_reason: str = ""
    metrics: dict[str, float]
    learned_state: dict[str, Any] = Field(default_factory=dict)
    device_duration_s: float
    started_at: str
    ended_at: str
    raw_data_path: str = ""
    #: sha256 (hex) of the raw file at `raw_data_path`, as written and fsync'd.
    raw_sha256: str | None = None
    #: Why there is no raw file ("" when there is one): the trial is filed all the same.
    raw_error: str = ""
    #: The station's own count of the results it filed (kept in its outbox, across restarts):
    #: the order of a station's trials, whatever its wall clock said (`ended_at` is for people).
    station_seq: int | None = Field(default=None, ge=0)
    #: The history's number for the command of this trial (`StartTrial.order_seq`): its place
    #: among every station's trials, whatever any clock said (`gym_core.trial_order`); None
    #: from a station or scheduler of an older release (then placed by `ended_at`).
    order_seq: int | None = Field(default=None, ge=0, le=2**63 - 1)


class TrialAck(Message):
    """History -> station: the result is durable; the outbox may forget it."""

    kind: Literal["trial_ack"] = "trial_ack"
    trial_id: Ident
    duplicate: bool = False
    #: The trial was stored before with other content: this copy is kept as a conflict.
    conflict: bool = False


#: `interrupted` is transient (the scheduler waits and resumes); `abandoned` is final.
#: `paused` (by an e-stop engage) holds the whole session until `resumed_by_coordinator`.
SessionEventName = Literal[
    "started",
    "trial_started",
    "completed",
    "interrupted",
    "resumed",
    "abandoned",
    "paused",
    "resumed_by_coordinator",
]


class SessionEvent(Message):
    """Scheduler -> all: progress of a patient session."""

    kind: Literal["session_event"] = "session_event"
    session_id: Ident
    patient_id: Ident
    event: SessionEventName
    trials_done: int = 0
    trials_planned: int = 0
    detail: str = ""
    at: str
    #: Unique per event: the history stores it once, however often the scheduler resends it
    #: until acknowledged (`SessionAck`). None only in events of older releases.
    event_id: Ident | None = None


class SafetyEvent(Message):
    """Station -> all: a safety trigger put the device in its safe state."""

    kind: Literal["safety_event"] = "safety_event"
    station_id: Ident
    reason: str
    detail: str = ""
    trial_id: str | None = None
    device_time_s: float = 0.0
    at: str
    #: For an e-stop: which engage it answers, when the station heard it (wall clock: with
    #: the command's `at`, the bus hop), and how long after hearing it the device was in its
    #: safe state (station monotonic clock).
    estop_id: str | None = None
    heard_at: str | None = None
    safe_after_s: float | None = None
    #: Unique per event: the history stores it once, however often the station resends it
    #: until acknowledged (`SafetyAck`). None only in events of older releases.
    event_id: Ident | None = None


class SafetyAck(Message):
    """History -> station (on `station/<id>/ack`, like `TrialAck`): the event is durable."""

    kind: Literal["safety_ack"] = "safety_ack"
    event_id: Ident


class EStopCommand(Message):
    """Any enrolled identity engages, a coordinator releases, the emergency stop.

    Published on `safety/estop/engage/<by>` or `safety/estop/release/<by>`: a receiver
    refuses a command whose `by` is not the identity in its key (the router's access control
    lets each certificate put only under its own name). Releasing resets the latch of every
    engaged e-stop; it starts nothing (ISO 13850).
    """

    kind: Literal["estop_command"] = "estop_command"
    engaged: bool
    #: One id per engage (a hex token), so stations can say which e-stop they saw.
    estop_id: Ident
    by: Ident
    at: str
    reason: str = ""


class EStopState(Message):
    """History -> whoever asks on `safety/estop/state`: the latched e-stop, durable."""

    kind: Literal["estop_state"] = "estop_state"
    engaged: bool
    #: The last engage (engaged) or the engage the last release reset (released).
    estop_id: str | None = None
    engaged_by: str | None = None
    engaged_at: str | None = None
    released_by: str | None = None
    released_at: str | None = None
    #: Each station's answer to that engage: when it heard it, how soon it was safe.
    answers: tuple[EStopAnswer, ...] = ()


class EStopAnswer(BaseModel):
    """One station's answer to an engage (from its safety event)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    station_id: str
    heard_at: str | None = None
    safe_after_s: float | None = None


class CommandedTrial(Message):
    """Scheduler -> history (`scheduler/commanded`), before the command: a trial it asked a
    station to run. A result that answers no commanded trial is refused."""

    kind: Literal["commanded_trial"] = "commanded_trial"
    trial_id: Ident
    session_id: Ident
    patient_id: Ident
    station_id: Ident
    at: str
    #: Set by the history in its answer: the order in which it recorded the commands (one
    #: counter for the whole clinic, on no clock), which orders trials across stations.
    order_seq: int | None = Field(default=None, ge=0, le=2**63 - 1)


class PatientRecord(Message):
    """A patient and the parameters of their simulated arm (ignored by real devices).

    `fugl_meyer` is the score of the latest-dated assessment; an `archived` patient keeps
    their history but is listed only on request, and no session takes them.
    """

    kind: Literal["patient"] = "patient"
    patient_id: Ident
    name: str = ""
    fugl_meyer: int | None = Field(default=None, ge=0, le=66)
    simulation: dict[str, float] = Field(default_factory=dict)
    archived: bool = False


class Assessment(Message):
    """A clinical assessment of a patient at one time (kept as a series in the history)."""

    kind: Literal["assessment"] = "assessment"
    patient_id: Ident
    scale: Literal["fugl_meyer_upper_extremity"] = "fugl_meyer_upper_extremity"
    score: int = Field(ge=0, le=66)
    at: str
    note: str = ""


class HistoryQuery(Message):
    """Anyone -> history service: the history of one patient, from its first part (`after`
    None) or from the part after trial `after` of the snapshot `through` (`HistoryPart`)."""

    kind: Literal["history_query"] = "history_query"
    patient_id: Ident
    session_id: str | None = None
    after: Ident | None = None
    through: int | None = Field(default=None, ge=0)

    @model_validator(mode="after")
    def _cursor_whole(self) -> HistoryQuery:
        if (self.after is None) != (self.through is None):
            raise ValueError("after and through go together (both from the previous part)")
        return self


class PatientHistory(Message):
    """History service -> asker: the patient, their trials, and the learned controller state.

    On the bus the patient's `name` is blank: only `patient/<pid>/record` carries it.
    """

    kind: Literal["patient_history"] = "patient_history"
    patient: PatientRecord | None
    trials: tuple[TrialResult, ...]
    learned_state: dict[str, dict[str, Any]]
    assessments: tuple[Assessment, ...] = ()
    #: Copies of stored trials that arrived with other content, in the order they arrived.
    conflicts: tuple[TrialResult, ...] = ()
    #: Stored rows that no longer validate, left out of this answer: "<table> <row>: <why>".
    damaged: tuple[str, ...] = ()


class HistoryPart(Message):
    """History service -> asker: one part of a patient's history, so that no answer comes
    near the bus's message limit however long the patient has trained.

    The first part is the whole history but for the trials past its byte budget; a later
    part holds trials only (and the damaged rows among them). Every part of one read is cut
    from one snapshot, the trials stored up to row `through`: a trial stored meanwhile waits
    for the next read. While `next_after` is set, ask for the part after it.
    """

    kind: Literal["history_part"] = "history_part"
    history: PatientHistory
    through: int = Field(ge=0)
    next_after: Ident | None = None


class SessionPlan(Message):
    """What a coordinator asks for: one patient, one station, one block of trials.

    `task` is named as in a clinic session's `tasks`: DEVICE/TASK (a bare TASK, as older
    plans wrote it, is read as a task of the station's device).
    """

    kind: Literal["session_plan"] = "session_plan"
    session_id: Ident
    patient_id: Ident
    station_id: Ident
    task: str = Field(
        pattern=r"^([a-z_]+/)?[a-z_]+$",
        description="DEVICE/TASK, e.g. theradrive/tracking, of the station's device",
    )
    mode: str = Field(description="a trial mode of the station's device, e.g. position_adaptive")
    trials: int = Field(ge=1, le=1000)
    trial_duration_s: float = Field(gt=0.0, le=3600.0)
    difficulty: float = Field(default=1.0, gt=0.0, le=10.0)
    seed: int = Field(default=0, ge=0)


class SessionRequest(Message):
    """Coordinator -> scheduler: start (or resume) a session."""

    kind: Literal["session_request"] = "session_request"
    plan: SessionPlan


class SessionReply(Message):
    """Scheduler -> coordinator: the session was taken (or why not)."""

    kind: Literal["session_reply"] = "session_reply"
    accepted: bool
    reason: str = ""
    trials_already_done: int = 0


class ClinicSessionPlan(Message):
    """Several patients on several stations, scheduled adaptively (seed 000 §III-A, §IV).

    `tasks` names entries of the scheduler's task bank ("adapt_wrist/jar", ...; empty: every
    task the listed stations offer). A session is a pre-test, practice allocated by eq. 14 and
    a post-test; `overrides` are the therapist's (pinned or excluded tasks, difficulty caps),
    validated by the scheduler. The scheduler numbers each patient's sessions from their
    history, so eq. 14 finds the post-test of the patient's previous session.
    """

    kind: Literal["clinic_session_plan"] = "clinic_session_plan"
    session_id: Ident
    patients: tuple[Ident, ...] = Field(min_length=1)
    stations: tuple[Ident, ...] = Field(min_length=1)
    tasks: tuple[str, ...] = ()
    practice_trials: int = Field(default=12, ge=1, le=1000)
    test_trials: int = Field(default=2, ge=0, le=50)
    interleave: Literal["random", "blocked"] = "random"
    trial_duration_s: float | None = Field(default=None, gt=0.0, le=3600.0)
    overrides: dict[str, Any] = Field(default_factory=dict)
    seed: int = Field(default=0, ge=0)


class ClinicSessionRequest(Message):
    """Coordinator -> scheduler: start (or resume) a clinic session."""

    kind: Literal["clinic_session_request"] = "clinic_session_request"
    plan: ClinicSessionPlan


class PauseRequest(Message):
    """Coordinator -> scheduler: pause or resume one patient of a running clinic session."""

    kind: Literal["pause_request"] = "pause_request"
    session_id: Ident
    patient_id: Ident
    paused: bool


class SessionResumeRequest(Message):
    """Coordinator -> scheduler: resume a session the e-stop paused (refused while engaged).

    A release of the e-stop starts nothing (ISO 13850): a paused session goes on only when a
    coordinator asks for it by name.
    """

    kind: Literal["session_resume_request"] = "session_resume_request"
    session_id: Ident


ScheduleStatus = Literal["planned", "running", "done", "aborted"]


class ScheduleEntry(BaseModel):
    """One trial of a patient's schedule and how far it got."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    index: int
    task: str
    phase: Phase
    status: ScheduleStatus
    station_id: str | None = None
    difficulty: float | None = None
    trial_id: str | None = None


class PatientSchedule(Message):
    """Scheduler -> all (`patient/<pid>/schedule`): a patient's current schedule."""

    kind: Literal["patient_schedule"] = "patient_schedule"
    session_id: Ident
    patient_id: Ident
    paused: bool = False
    entries: tuple[ScheduleEntry, ...]
    at: str
