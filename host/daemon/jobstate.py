"""A job's states and the one table of the changes allowed between them.

The store refuses a change that is not in TRANSITIONS (IllegalTransition), so a worker, the
API and a restart can race without ever producing a job that is, say, printing after it was
cancelled. The in-between states exist because a farm's tools show them (OctoPrint's
Pausing, Resuming, Finishing, Cancelling): a job is `cancelling` from the moment the cancel
is asked until the printer has stopped and parked, `finishing` once every line has been
acknowledged until the session reports the job over.
"""
from __future__ import annotations

from enum import StrEnum


class JobState(StrEnum):
    QUEUED = "queued"
    SLICING = "slicing"
    HEATING = "heating"
    PRINTING = "printing"
    PAUSING = "pausing"
    PAUSED = "paused"
    RESUMING = "resuming"
    FINISHING = "finishing"
    CANCELLING = "cancelling"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"
    INTERRUPTED = "interrupted"


S = JobState
STATES: tuple[str, ...] = tuple(s.value for s in JobState)
FINISHED = frozenset({S.DONE, S.FAILED, S.CANCELLED, S.INTERRUPTED})
ON_PRINTER = frozenset({S.HEATING, S.PRINTING, S.PAUSING, S.PAUSED, S.RESUMING, S.FINISHING,
                        S.CANCELLING})  # lines have gone to the printer
ACTIVE = ON_PRINTER | {S.SLICING}  # the printer is busy with it
PAUSED_LIKE = frozenset({S.PAUSING, S.PAUSED})
RUNNING = frozenset({S.HEATING, S.PRINTING, S.RESUMING})  # lines are flowing

_ENDINGS = {S.FAILED, S.INTERRUPTED}  # a fault or a lost port can end a job in any state
TRANSITIONS: dict[JobState, frozenset[JobState]] = {
    S.QUEUED: frozenset({S.SLICING, S.HEATING, S.CANCELLED}),
    # slicing -> queued: the daemon stopped before a line reached the printer
    S.SLICING: frozenset({S.HEATING, S.QUEUED, S.CANCELLED, S.FAILED}),
    S.HEATING: frozenset({S.PRINTING, S.PAUSING, S.FINISHING, S.CANCELLING, *_ENDINGS}),
    S.PRINTING: frozenset({S.PAUSING, S.FINISHING, S.CANCELLING, *_ENDINGS}),
    # -> finishing: the pause arrived as the last line went out
    S.PAUSING: frozenset({S.PAUSED, S.RESUMING, S.FINISHING, S.CANCELLING, *_ENDINGS}),
    S.PAUSED: frozenset({S.RESUMING, S.FINISHING, S.CANCELLING, *_ENDINGS}),
    S.RESUMING: frozenset({S.PRINTING, S.HEATING, S.PAUSING, S.FINISHING, S.CANCELLING,
                           *_ENDINGS}),
    # the last lines were acknowledged; a cancel now only waits for the outcome
    S.FINISHING: frozenset({S.DONE, S.CANCELLING, *_ENDINGS}),
    # a job may finish before the cancel reaches the printer: it is then done
    S.CANCELLING: frozenset({S.CANCELLED, S.DONE, *_ENDINGS}),
    S.DONE: frozenset(),
    S.FAILED: frozenset(),
    S.CANCELLED: frozenset(),
    S.INTERRUPTED: frozenset(),
}


class IllegalTransition(ValueError):
    """A change of a job's state that TRANSITIONS does not allow (a bug, not user error)."""

    def __init__(self, job_id: int, frm: str, to: str):
        super().__init__(f"job {job_id}: {frm} -> {to} is not an allowed change")
        self.job_id, self.frm, self.to = job_id, frm, to


def allowed(frm: str, to: str) -> bool:
    return JobState(to) in TRANSITIONS[JobState(frm)]


def sources_of(to: str) -> frozenset[JobState]:
    """Every state a job may be in to move to `to`."""
    target = JobState(to)
    return frozenset(s for s, nexts in TRANSITIONS.items() if target in nexts)
