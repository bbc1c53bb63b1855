"""A running job on a printer session: what `PrinterSession.start_job` returns.

The handle lets any thread wait for the job, steer it (pause, resume, cancel, emergency stop)
and read its latest progress, while the session's own thread advances it: it turns confirmed
lines into `Progress` events, and the protocol's end of the job into the `JobOutcome` that is
always the job's last event. Steering is handed to the session's thread; nothing here is
written by two threads.
"""
from __future__ import annotations

import threading
from typing import Callable, Iterable, Literal, Protocol

from drivers.sent_lines import SentLine
from drivers.marlin_events import JobEnded
from drivers.progress import ProgressTracker
from drivers.session_events import JobOutcome, Progress, SessionEvent

PROGRESS_INTERVAL_S = 0.25  # Progress events at most this often (and at each new layer)

EventCallback = Callable[[SessionEvent], None]
Steer = Literal["pause", "resume", "cancel", "emergency_stop"]


class Steering(Protocol):
    """What a handle asks of its session (drivers.printer.PrinterSession)."""

    def steer(self, job: "PrintJob", action: Steer) -> None: ...


class PrintJob:
    def __init__(self, session: Steering, lines: Iterable[str], total_lines: int | None,
                 on_event: EventCallback | None) -> None:
        self.lines = lines
        self.total_lines = total_lines
        self._session = session
        self._on_event = on_event
        self.tracker: ProgressTracker | None = None
        self._finished = threading.Event()
        self._streaming = threading.Event()  # the session's thread took the job and sent
        self._outcome: JobOutcome | None = None
        self._progress: Progress | None = None
        self._progress_at = 0.0

    # ------------------------------------------------------------------ for any thread

    def wait(self, timeout: float | None = None) -> JobOutcome | None:
        """The outcome once the job has ended; None if `timeout` seconds pass first."""
        self._finished.wait(timeout)
        return self._outcome

    def wait_started(self, timeout: float) -> bool:
        """Whether the job's first lines went out (or it ended) within `timeout` seconds."""
        return self._streaming.wait(timeout) or self._finished.is_set()

    @property
    def done(self) -> bool:
        return self._finished.is_set()

    @property
    def outcome(self) -> JobOutcome | None:
        return self._outcome

    @property
    def progress(self) -> Progress | None:
        """The latest Progress event (None before the first)."""
        return self._progress

    def pause(self) -> None:
        self._session.steer(self, "pause")

    def resume(self) -> None:
        self._session.steer(self, "resume")

    def cancel(self) -> None:
        """No more job lines; those in flight finish, then heaters and motors go off."""
        self._session.steer(self, "cancel")

    def emergency_stop(self) -> None:
        self._session.steer(self, "emergency_stop")

    # ------------------------------------------------------------------ the session's thread

    def started(self, now: float) -> None:
        self.tracker = ProgressTracker(self.total_lines, now)

    def streaming(self) -> None:
        self._streaming.set()

    @property
    def lines_confirmed(self) -> int:
        return self.tracker.lines_confirmed if self.tracker is not None else 0

    def confirmed(self, lines: list[SentLine], now: float) -> None:
        """Job lines the firmware confirmed, oldest first (those of one wake-up together)."""
        tracker = self.tracker
        for line in lines:
            # a plain move carries no marker and no M73: only its number counts, taken below
            if (line.markers or line.command[:1] in "Mm") and tracker.confirmed(line):
                self._progress_at = now  # a new layer, reported at its own line
                self._report(tracker.snapshot(now))
        if lines[-1].source_index is not None:
            tracker.lines_confirmed = lines[-1].source_index
        if now - self._progress_at >= PROGRESS_INTERVAL_S:
            self._progress_at = now
            self._report(tracker.snapshot(now))

    def ended(self, event: JobEnded, now: float) -> JobOutcome:
        """The outcome of the protocol's end of the job (the last progress reported first)."""
        tracker = self.tracker
        tracker.lines_confirmed = event.last_confirmed_line
        self._report(tracker.snapshot(now))
        return JobOutcome(event.state, event.last_confirmed_line, event.reason,
                          elapsed_s=now - tracker.started, resends=event.resends)

    def end(self, outcome: JobOutcome) -> None:
        if self._finished.is_set():
            return
        self._outcome = outcome
        self.emit(outcome)
        self._finished.set()
        self._streaming.set()

    def _report(self, progress: Progress) -> None:
        self._progress = progress
        self.emit(progress)

    def emit(self, event: SessionEvent) -> None:
        if self._on_event is None:
            return
        try:
            self._on_event(event)
        except Exception:  # a display or store callback failing must not stop the print
            pass
