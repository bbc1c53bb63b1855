"""One printer's worker: a thread that keeps the printer connected and runs its queue.

The loop: connect (retrying while the port is absent), take the oldest queued job, slice it
if it is an STL (in a child process, so a cancel can stop it and the API stays responsive),
stream it through the PrinterSession, and record how it ended. A lost port ends the job as
interrupted with the last confirmed line and sends the worker back to reconnecting; a
firmware fault (thermal runaway, kill()) leaves the printer in `error` until someone asks for
a reconnect, because resetting a halted board on our own could hide a real hazard.

The session calls `on_event` on its protocol thread, the one that feeds the printer, so the
callback only queues the event: the worker thread records it (SQLite, the event hub) while
the protocol thread goes back to streaming, however busy the store is with API requests.
What status requests read (`status`, `live`, `link`) is kept in memory by the worker:
answering them touches neither SQLite nor a lock the streaming threads take."""
from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

from host.config import PrinterProfile
from host.daemon.events import EventHub
from host.daemon.printer_session import (SessionFactory, SessionLike, SliceFailed,
                                         SliceRequest, Slicer, open_printer_session)
from host.daemon.recorder import GcodeRefused, ProgressRecorder, scan_gcode
from host.daemon.scripts import HeadPosition, render
from host.daemon.settings import PrinterSettings
from host.daemon.jobstate import ACTIVE, FINISHED, ON_PRINTER, JobState
from host.daemon.store import ANY_PRINTER, Job, JobStore
from host.job import file_lines
from host.preheat import heat_while, preset_targets

log = logging.getLogger("adahost.printer")
LinkState = Literal["offline", "connecting", "idle", "busy", "error", "closed"]
IDLE_CHECK_S = 1.0

JobChange = Callable[..., Job | None]  # Station.change: (job_id, to, expect=None, **fields)


class PrinterWorker:
    def __init__(self, settings: PrinterSettings, profile: PrinterProfile, store: JobStore,
                 hub: EventHub, gcode_dir: Path, session_factory: SessionFactory,
                 slicer: Slicer, change: JobChange):
        self.settings = settings
        self.profile = profile
        self.store = store
        self.hub = hub
        self.gcode_dir = gcode_dir
        self._session_factory = session_factory
        self._slicer = slicer
        self.change = change
        self.session: SessionLike | None = None
        self.link: LinkState = "offline"
        self.error = ""
        self.firmware: Any = None
        self.job_id: int | None = None
        self.live: Any = None  # the running job's latest Progress (the row lags by a second)
        self.log: deque[str] = deque(maxlen=200)
        self.status: tuple[Job | None, int] = (None, 0)  # (active job row, jobs queued)
        self._status_lock = threading.Lock()  # orders changes from the writing threads
        self._queued_ids: set[int] = set()
        self._lock = threading.Lock()  # guards session / job_id against the API threads
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._cancel_slicing = threading.Event()
        self._reconnect_requested = threading.Event()
        self._disconnect_requested = threading.Event()
        self._tracker: ProgressRecorder | None = None
        self._head: HeadPosition | None = None  # where the running job has the head
        self._emergency = ""  # why an M112 was sent: the job fails, the printer stays in error
        self.bed_clear = True  # the Station sets it from the store before the start
        self.offsets = {"tool0": 0.0, "bed": 0.0}  # OctoPrint's temperature offsets
        self._thread = threading.Thread(target=self._run, name=f"printer-{settings.name}",
                                        daemon=True)
        self.refresh_status()

    @property
    def name(self) -> str:
        return self.settings.name

    # ---- what status requests read (memory only) -----------------------------------------

    def refresh_status(self) -> None:
        """Read this printer's active job and queue from the table (once, at start)."""
        with self._status_lock:
            active = self.store.list(self.name, ACTIVE, limit=1)
            queued = self.store.list(None, {JobState.QUEUED}, limit=1_000_000)
            self._queued_ids = {j.id for j in queued if self._queues(j)}
            self.status = (active[0] if active else None, len(self._queued_ids))

    def _queues(self, job: Job) -> bool:
        """The job waits in this printer's queue (its own, or any printer with its profile)."""
        return job.state == JobState.QUEUED and (
            job.printer == self.name or (job.printer == ANY_PRINTER
                                         and job.profile == self.profile.id))

    def job_changed(self, job: Job) -> None:
        """The store's listener: keep the status current from the new row, without a query."""
        with self._status_lock:
            active, _ = self.status
            if self._queues(job):
                self._queued_ids.add(job.id)
            else:
                self._queued_ids.discard(job.id)
            if job.printer == self.name and job.state in ACTIVE:
                active = job
            elif active is not None and active.id == job.id:
                active = None
            self.status = (active, len(self._queued_ids))

    def job_deleted(self, job: Job) -> None:
        with self._status_lock:
            self._queued_ids.discard(job.id)
            active, _ = self.status
            self.status = (active, len(self._queued_ids))

    @property
    def active_job(self) -> Job | None:
        """The job on this printer, with the streaming's latest progress (the row lags)."""
        job = self.status[0]
        live = self.live
        if job is None or live is None or self.job_id != job.id:
            return job
        return replace(job, lines_confirmed=live.lines_confirmed, layer=live.layer,
                       layer_count=live.layer_count, remaining_s=live.remaining_s)

    @property
    def current_z(self) -> float | None:
        """The last Z the running job sent (the push socket's currentZ)."""
        return self._head.z if self._head is not None else None

    @property
    def queued(self) -> int:
        return self.status[1]

    # ---- control from other threads -------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the loop; a job on the printer is cancelled safely and marked interrupted."""
        self._stopping.set()
        self._cancel_slicing.set()
        self._wake.set()
        with self._lock:
            session = self.session
            busy = self.job_id is not None
        if session is not None and busy:
            session.cancel()
        self._thread.join(timeout)

    def wake(self) -> None:
        """A job was queued: look at the queue now rather than at the next idle check."""
        self._wake.set()

    def request_reconnect(self) -> None:
        self._disconnect_requested.clear()
        self._reconnect_requested.set()
        self._wake.set()

    def request_disconnect(self) -> bool:
        """Close the port and stay closed until a reconnect; refused while a job runs."""
        with self._lock:
            if self.job_id is not None:
                return False
            self._disconnect_requested.set()
        self._reconnect_requested.clear()
        self._wake.set()
        return True

    def cancel(self, job_id: int) -> bool:
        with self._lock:
            if self.job_id != job_id:
                return False
            session = self.session
        job = self.store.get(job_id)
        if job is not None and job.state == JobState.SLICING:
            self._cancel_slicing.set()
        elif session is not None:
            session.cancel()
        return True

    def pause(self, job_id: int) -> bool:
        return self._pause_or_resume(job_id, pause=True)

    def resume(self, job_id: int) -> bool:
        return self._pause_or_resume(job_id, pause=False)

    def _pause_or_resume(self, job_id: int, pause: bool) -> bool:
        with self._lock:
            session = self.session if self.job_id == job_id else None
            tracker = self._tracker
        if session is None:
            return False
        if pause:
            if self.change(job_id, JobState.PAUSING, expect=(
                    JobState.HEATING, JobState.PRINTING, JobState.RESUMING)) is None:
                return False
            session.pause()
            for command in render(self.profile, "pause", self._head):  # heaters stay on
                session.send_command(command)
            self.change(job_id, JobState.PAUSED, expect=JobState.PAUSING)
        else:
            if self.change(job_id, JobState.RESUMING,
                           expect=(JobState.PAUSED, JobState.PAUSING)) is None:
                return False
            for command in render(self.profile, "resume", self._head):
                session.send_command(command)
            session.resume()
            heating = tracker is not None and tracker.heating
            self.change(job_id, JobState.HEATING if heating else JobState.PRINTING,
                        expect=JobState.RESUMING)
        return True

    def send_commands(self, commands: list[str]) -> bool:
        with self._lock:
            session = self.session if self.link in ("idle", "busy") else None
        if session is None:
            return False
        for command in commands:
            if command.split(";", 1)[0].strip().upper().split()[:1] == ["M112"]:
                self.emergency_stop(session)
                return True
            session.send_command(command)
        return True

    def emergency_stop(self, session: SessionLike) -> None:
        """M112 at once; the printer reports Error until someone reconnects it (a halted board
        must be reset, and whatever it was doing checked, by a person)."""
        self._emergency = "emergency stop (M112); reconnect the printer to continue"
        self._set_link("error", self._emergency)
        session.emergency_stop()
        with self._lock:
            idle = self.job_id is None
        if idle:
            self._wake.set()  # the loop closes the port (it owns the session)

    # ---- the loop -------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stopping.is_set():
            if self._disconnect_requested.is_set():
                if self.session is not None or self.link != "closed":
                    self._disconnect("closed", "")
                self._wait(IDLE_CHECK_S)
                continue
            if self._emergency and self.job_id is None and self.session is not None:
                self._disconnect("error", self._emergency)
            if self.session is None:
                if self.link == "error" and not self._reconnect_requested.is_set():
                    self._wait(IDLE_CHECK_S)
                    continue
                self._reconnect_requested.clear()
                self._emergency = ""
                if not self._connect():
                    self._wait(self.settings.reconnect_interval_s)
                continue
            job = self._take_next() if self.bed_clear else None
            if job is None:
                self._wait(IDLE_CHECK_S)
                self._check_link()
                continue
            try:
                self._run_job(job)
            except Exception as exc:  # a refused file, or a bug: never the other printers too
                refused = isinstance(exc, GcodeRefused)  # found before a line was sent
                self._finish(job.id, JobState.FAILED, str(exc) if refused else
                             f"internal error: {type(exc).__name__}: {exc}", printed=not refused)
            finally:
                with self._lock:
                    self.job_id, self.live, self._tracker = None, None, None
                if self.link == "busy":
                    self.link = "idle"
        self._disconnect("offline", "")

    def _wait(self, seconds: float) -> None:
        self._wake.wait(seconds)
        self._wake.clear()

    def _connect(self) -> bool:
        self.link = "connecting"
        session = None
        try:
            session = self._session_factory(self.settings, self.profile)
            self.firmware = session.connect(timeout=self.settings.connect_timeout_s)
        except Exception as exc:  # every way a port can fail to open is "offline, retrying"
            if session is not None:
                _close_quietly(session)
            self._set_link("offline", _one_line(exc))
            return False
        with self._lock:
            self.session = session
        self._set_link("idle", "")
        return True

    def _disconnect(self, link: LinkState, error: str) -> None:
        with self._lock:
            session, self.session = self.session, None
        if session is not None:
            _close_quietly(session)
        self._set_link(link, error)

    def _set_link(self, link: LinkState, error: str) -> None:
        changed = (link, error) != (self.link, self.error)
        before, self.link, self.error = self.link, link, error
        if changed and link != "busy" and (link, before) != ("idle", "busy"):
            log.info("printer %s: %s%s", self.name, "connected" if link == "idle" else link,
                     f" ({error})" if error else "")
        if changed:
            self.hub.publish("printer", printer=self.name, state=link, error=error)

    def _check_link(self) -> None:
        """Notice an unplugged or silent printer while idle (a by-id path vanishes with its
        device; the session notices a port that errors or a firmware that stops answering)."""
        port = self.settings.port
        if "://" not in port and not os.path.exists(port):
            self._disconnect("offline", f"{port} disappeared; waiting for it to come back")
        elif self.session is not None and not getattr(self.session, "connected", True):
            self._disconnect("offline", f"{port} stopped answering; reconnecting")

    def _take_next(self) -> Job | None:
        job = self.store.next_queued(self.name, self.profile.id)
        if job is None:
            return None
        first = JobState.SLICING if job.kind == "stl" else JobState.HEATING
        with self._lock:  # a disconnect request is either before this job or refused
            if self._disconnect_requested.is_set():
                return None
            # printer= in the same write: of two workers taking an any-printer job, one wins
            claimed = self.change(job.id, first, expect=JobState.QUEUED, started=time.time(),
                                  printer=self.name)
            if claimed is None:
                return None  # cancelled, deleted or taken between the two statements
            self.job_id = claimed.id
        self.link = "busy"
        return claimed

    def _run_job(self, job: Job) -> None:
        gcode = Path(job.source_path)
        if job.kind == "stl":
            gcode = self._slice(job)
            if gcode is None:
                return
            if self.change(job.id, JobState.HEATING, expect=JobState.SLICING,
                           gcode_path=str(gcode)) is None:
                return
        total, heat_line, estimate = scan_gcode(gcode, self.profile.machine)
        self.store.update(job.id, lines_total=total, estimated_s=estimate)
        tracker = ProgressRecorder(self, job.id, total, heat_line)
        with self._lock:
            self._tracker, self._head = tracker, HeadPosition()
        session = self.session
        assert session is not None
        outcome = self._stream(session, gcode, total, tracker)
        tracker.flush(outcome.last_confirmed_line)
        self._record_outcome(job.id, outcome)

    def _stream(self, session: SessionLike, gcode: Path, total: int,
                tracker: ProgressRecorder) -> Any:
        """Start the job; its events, queued by the session's thread, are recorded on this one
        up to the JobOutcome that is always the last."""
        from drivers.session_events import JobOutcome

        events: queue.SimpleQueue = queue.SimpleQueue()
        lines = self._head.follow(file_lines(gcode)) if self._head else file_lines(gcode)
        session.start_job(lines, total_lines=total, on_event=events.put)
        while not isinstance(event := events.get(), JobOutcome):
            tracker(event)
        return event

    def _slice(self, job: Job) -> Path | None:
        self._cancel_slicing.clear()
        out = self.gcode_dir / f"job-{job.id}.gcode"
        request = SliceRequest(source=Path(job.source_path), output=out,
                               profile=self.settings.profile,
                               preset=job.options.get("preset") or self.settings.preset,
                               overrides=tuple(job.options.get("overrides", ())))
        try:
            heat_while(self.session, *preset_targets(request.preset, request.overrides),
                       lambda: self._slicer(request, self._cancel_slicing))  # heat meanwhile
        except SliceFailed as exc:
            if self._stopping.is_set():  # nothing reached the printer: slice again next start
                self.change(job.id, JobState.QUEUED, expect=JobState.SLICING, started=None)
            elif self._cancel_slicing.is_set():
                self._finish(job.id, JobState.CANCELLED, "cancelled while slicing")
            else:
                self._finish(job.id, JobState.FAILED, f"slicing failed: {exc}")
            return None
        return out

    def _record_outcome(self, job_id: int, outcome: Any) -> None:
        line = outcome.last_confirmed_line
        if self._emergency:
            self._finish(job_id, JobState.FAILED, f"{self._emergency} (at line {line})")
            self._disconnect("error", self._emergency)
        elif outcome.state == "done":
            # each job passes through finishing, so every watcher sees it end as OctoPrint's do
            self.change(job_id, JobState.FINISHING, expect=ON_PRINTER - {
                JobState.FINISHING, JobState.CANCELLING})
            self._finish(job_id, JobState.DONE, "")
        elif outcome.state == "cancelled" and self._stopping.is_set():
            self._finish(job_id, JobState.INTERRUPTED,
                         f"the daemon was stopped; confirmed up to line {line}")
        elif outcome.state == "cancelled":
            if self.session is not None:  # stop safely: heaters off, retract, lift, park
                for command in render(self.profile, "cancel", self._head):
                    self.session.send_command(command)
            self._finish(job_id, JobState.CANCELLED, f"cancelled at line {line}")
        elif outcome.state == "printer_error":
            self._finish(job_id, JobState.FAILED, f"{outcome.reason} (at line {line})")
            self._disconnect("error", outcome.reason or "the printer reported an error")
        else:  # connection_lost, reset: the printer no longer holds the job's state
            self._finish(job_id, JobState.INTERRUPTED,
                         f"{outcome.reason or outcome.state}; confirmed up to line {line}")
            self._disconnect("offline", outcome.reason or outcome.state)

    def _finish(self, job_id: int, state: JobState, reason: str, printed: bool = True) -> None:
        job = self.store.get(job_id)
        if job is None or job.state in FINISHED:
            return  # deleted, or already ended (an internal error after the outcome)
        if printed and job.state in ON_PRINTER and (state != JobState.DONE
                                                    or self.settings.require_bed_clear):
            # the part (or half of it) is on the bed: no job starts until someone clears it
            self.store.set_bed(self.name, False, job_id)
            self.bed_clear = False
            self.hub.publish("bed", printer=self.name, clear=False)
        if state == JobState.CANCELLED and job.state in (
                ON_PRINTER - {JobState.CANCELLING}):
            # cancelled by the session on its own (stop, a cancel that raced the API)
            self.change(job_id, JobState.CANCELLING)
        self.change(job_id, state, reason=reason, finished=time.time())


def _close_quietly(session: SessionLike) -> None:
    with contextlib.suppress(Exception):  # a port that already vanished: nothing left to do
        session.close()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
