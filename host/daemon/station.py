"""The print station: the configured printers, their workers, the job store, the event hub.

Every change of a job goes through `Station.change` (the workers are handed it), so each one
is checked against jobstate.TRANSITIONS by the store, published once on the hub and logged
once; the HTTP layers (api_v1, the OctoPrint mounts) go through the Station for anything that
changes a job or the selected file, so the rules (what may be cancelled or deleted, what
counts as busy) live in one place; they read the store and the workers directly only to list
and to report. Printer status comes from the
workers' memory (kept current by the store's change listener), never from a query, so the
event loop can answer it directly and dashboards polling it cost the stream nothing.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from host.config import ConfigError, apply_overrides, load_preset, load_printer
from host.daemon.errors import BadRequest, Conflict, NotFound
from host.daemon.events import EventHub
from host.daemon.recorder import temperature_dict
from host.daemon.settings import DaemonSettings
from host.daemon.jobstate import ON_PRINTER, PAUSED_LIKE, RUNNING, JobState
from host.daemon.store import ACTIVE, ANY_PRINTER, FINISHED, Job, JobStore
from host.daemon.temperature_log import TemperatureLog
from host.daemon.uploads import kind_of
from host.daemon.serial_logs import switches_for
from host.daemon.worker import PrinterWorker, SessionFactory, Slicer, open_printer_session

log = logging.getLogger("adahost.jobs")
_STARTED = frozenset({JobState.SLICING, JobState.HEATING})

class Station:
    def __init__(self, settings: DaemonSettings, state_dir: Path,
                 session_factory: SessionFactory | None = None, slicer: Slicer | None = None):
        if slicer is None:
            from host.daemon.slice_job import slice_in_subprocess as slicer
        self.settings = settings
        self.state_dir = state_dir
        self.upload_dir = state_dir / "uploads"
        self.gcode_dir = state_dir / "gcode"
        for d in (self.upload_dir, self.gcode_dir):
            d.mkdir(parents=True, exist_ok=True)
        self.store = JobStore(state_dir / "jobs.sqlite")
        self.interrupted_at_start = self.store.recover()
        self.hub = EventHub(limit=settings.server.max_event_clients)
        self.started_at = time.time()
        self.owner = settings.server.owner or _system_user()
        self.services: list[Any] = []  # started before the printers, stopped after (MQTT)
        self._submit_lock = threading.Lock()
        self._selected: dict[str, Path | None] = {p.name: None for p in settings.printers}
        self.workers: dict[str, PrinterWorker] = {}
        self.serial_logs = switches_for(settings, state_dir,
                                        session_factory or open_printer_session)
        for p in settings.printers:
            try:
                profile = load_printer(p.profile)
                load_preset(p.preset)
            except ConfigError as exc:
                raise ConfigError(f"printer '{p.name}': {exc}") from None
            self.workers[p.name] = PrinterWorker(
                p, profile, self.store, self.hub, self.gcode_dir,
                self.serial_logs[p.name].open_session, slicer, self.change)
        self.store.listeners.append(self._job_changed)
        self.store.deleted_listeners.append(self._job_deleted)
        for job in self.interrupted_at_start:  # a half-done part is still on that bed
            self.store.set_bed(job.printer, False, job.id)
        for w in self.workers.values():
            w.bed_clear = self.store.bed_clear(w.name)
        self.temperature_log = TemperatureLog(self.workers, self.hub)

    def _job_changed(self, job: Job) -> None:
        for worker in self.workers.values():
            worker.job_changed(job)

    def _job_deleted(self, job: Job) -> None:
        for worker in self.workers.values():
            worker.job_deleted(job)

    def change(self, job_id: int, to: JobState | str, expect=None, **fields: Any) -> Job | None:
        """The one way a job changes state: checked (TRANSITIONS), published and logged.

        None when the job is no longer in `expect` (another thread moved it first)."""
        job = self.store.move(job_id, to, expect, **fields)
        if job is None:
            return None
        extra = {"reason": job.reason} if "reason" in fields else {}
        self.hub.publish("job", printer=job.printer, job=job.id, state=str(job.state), **extra)
        if job.state in _STARTED or job.state in FINISHED or job.state == JobState.CANCELLING:
            why = f": {job.reason}" if job.reason else ""
            log.info("printer %s: job %d (%s) %s%s", job.printer, job.id, job.name, job.state,
                     why)
        return job

    # ---- the selected file (OctoPrint's "select", what `POST /api/job start` prints) -------

    def selected(self, printer: str) -> Path | None:
        return self._selected.get(self.worker(printer).name)

    def select(self, printer: str, path: Path | None) -> None:
        self._selected[self.worker(printer).name] = path

    def forget_file(self, path: Path) -> None:
        """A deleted upload is no longer selected anywhere."""
        for name, selected in self._selected.items():
            if selected == path:
                self._selected[name] = None

    def start(self) -> None:
        for service in self.services:
            service.start()
        for w in self.workers.values():
            w.start()
        self.temperature_log.start()

    def stop(self) -> None:
        self.temperature_log.stop()
        for w in self.workers.values():
            w.stop()
        for switch in self.serial_logs.values():
            switch.close()
        for service in self.services:  # after the workers: their last events go out first
            service.stop()
        self.store.close()

    # ---- printers -------------------------------------------------------------------------

    def clear_bed(self, name: str) -> bool:
        """Someone took the part off: the printer may start its next job. False if it was."""
        w = self.worker(name)
        was = w.bed_clear
        self.store.set_bed(w.name, True)
        w.bed_clear = True
        self.hub.publish("bed", printer=w.name, clear=True)
        log.info("printer %s: bed cleared", w.name)
        w.wake()
        return not was

    def worker(self, name: str | None) -> PrinterWorker:
        name = name or self.settings.default_printer
        try:
            return self.workers[name]
        except KeyError:
            raise NotFound(f"no printer named '{name}' (known: "
                           f"{', '.join(self.workers)})") from None

    def active_job(self, printer: str) -> Job | None:
        """From memory: safe to call on the event loop."""
        return self.worker(printer).active_job

    def live(self, job: Job) -> Job:
        """The job with its running worker's latest progress, fresher than the stored row."""
        worker = self.workers.get(job.printer)
        live = worker.live if worker is not None and worker.job_id == job.id else None
        if live is None or job.state in FINISHED:
            return job
        return replace(job, lines_confirmed=live.lines_confirmed, layer=live.layer,
                       layer_count=live.layer_count, remaining_s=live.remaining_s)

    def is_busy(self, printer: str) -> bool:
        """A job is on the printer or waiting for it (from the table: decides a 409)."""
        return bool(self.store.list(printer, ACTIVE | {"queued"}, limit=1))

    def looks_busy(self, printer: str) -> bool:
        """is_busy from memory, for an early answer on the event loop."""
        w = self.worker(printer)
        return w.status[0] is not None or w.queued > 0

    def printer_status(self, name: str, history: int = 60) -> dict[str, Any]:
        """From memory: safe to call on the event loop."""
        w = self.worker(name)
        session = w.session
        latest = getattr(session, "temperatures", None) if session else None
        readings = list(getattr(session, "temperature_history", None) or ()) if session else []
        job = w.active_job
        return {
            "name": w.name, "port": w.settings.port, "profile": w.profile.id,
            "profile_name": w.profile.name, "preset": w.settings.preset,
            "state": self.printer_state(w.name), "link": w.link, "error": w.error,
            "firmware": getattr(w.firmware, "name", None),
            "job": job.as_dict() if job else None,
            "queued": w.queued, "bed_clear": w.bed_clear,
            "temperature": temperature_dict(latest) if latest else None,
            "history": [temperature_dict(r) for r in readings[-history:]] if history else [],
        }

    def printer_state(self, name: str) -> str:
        """offline, connecting, error, closed, idle, or the active job's state."""
        w = self.worker(name)
        if w.link in ("offline", "connecting", "error", "closed"):
            return w.link
        job = w.active_job
        return job.state if job else "idle"

    # ---- jobs -----------------------------------------------------------------------------

    def submit(self, printer: str | None, source: Path, name: str, preset: str | None = None,
               overrides: list[str] | None = None, only_if_idle: bool = False,
               profile: str | None = None) -> Job:
        """Queue an uploaded file (already inside the upload folder) on a printer.

        `only_if_idle` is OctoPrint's rule (one job at a time, 409 otherwise); adahost's own
        API queues behind whatever is running. `printer` ANY_PRINTER ("*" or "any") queues the
        job for the first free printer whose profile is `profile` (default: the first
        printer's); it slices with that printer's preset unless one is given.
        """
        if printer in (ANY_PRINTER, "any"):
            return self._submit_any(source, name, preset, overrides, profile)
        w = self.worker(printer)
        kind = kind_of(name)
        options: dict[str, Any] = {}
        if kind == "stl":
            try:  # a bad preset or override is the submitter's error, not a failed job later
                apply_overrides(load_preset(preset or w.settings.preset), overrides or [])
            except ConfigError as exc:
                raise BadRequest(str(exc)) from None
            options = {"preset": preset, "overrides": list(overrides or [])}
        elif preset or overrides:
            raise BadRequest("preset and overrides apply to STL jobs; this is G-code")
        else:
            _refuse_too_hot(source, name, w.profile.machine)
        with self._submit_lock:  # two uploads racing for an idle printer: one wins
            if only_if_idle and self.is_busy(w.name):
                raise Conflict(f"printer '{w.name}' is busy with another job")
            if only_if_idle and not w.bed_clear:
                raise Conflict(f"printer '{w.name}' waits for its bed to be cleared")
            job = self.store.add(w.name, name, source, kind, source.stat().st_size, options)
        self.hub.publish("job", printer=w.name, job=job.id, state="queued")
        w.wake()
        return job

    def _submit_any(self, source: Path, name: str, preset: str | None,
                    overrides: list[str] | None, profile: str | None) -> Job:
        fits = [w for w in self.workers.values()
                if w.profile.id == (profile or next(iter(self.workers.values())).profile.id)]
        if not fits:
            raise BadRequest(f"no printer has profile '{profile}' (known: "
                             f"{', '.join(sorted({w.profile.id for w in self.workers.values()}))})")
        kind = kind_of(name)
        options: dict[str, Any] = {}
        if kind == "stl":
            try:
                apply_overrides(load_preset(preset or fits[0].settings.preset), overrides or [])
            except ConfigError as exc:
                raise BadRequest(str(exc)) from None
            options = {"preset": preset, "overrides": list(overrides or [])}
        elif preset or overrides:
            raise BadRequest("preset and overrides apply to STL jobs; this is G-code")
        else:
            _refuse_too_hot(source, name, fits[0].profile.machine)
        job = self.store.add(ANY_PRINTER, name, source, kind, source.stat().st_size, options,
                             profile=fits[0].profile.id)
        self.hub.publish("job", printer=ANY_PRINTER, job=job.id, state="queued")
        for w in fits:
            w.wake()
        return job

    def job(self, job_id: int) -> Job:
        job = self.store.get(job_id)
        if job is None:
            raise NotFound(f"no job {job_id}")
        return self.live(job)

    def cancel(self, job_id: int) -> Job:
        job = self.job(job_id)
        if job.state == JobState.QUEUED:
            if self.change(job_id, JobState.CANCELLED, expect=JobState.QUEUED,
                           finished=time.time(), reason="cancelled before it started"):
                return self.job(job_id)
            job = self.job(job_id)  # the worker took it meanwhile: cancel it there
        if job.state in FINISHED:
            raise Conflict(f"job {job_id} is already {job.state}")
        if job.state == JobState.CANCELLING:
            return job
        worker = self.workers.get(job.printer)
        if worker is None or worker.job_id != job_id:
            raise Conflict(f"job {job_id} is {job.state} but not on its printer")
        if job.state in ON_PRINTER:
            self.change(job_id, JobState.CANCELLING, expect=ON_PRINTER - {JobState.CANCELLING})
        if not worker.cancel(job_id):
            raise Conflict(f"job {job_id} is {job.state} but not on its printer")
        return self.job(job_id)

    def pause(self, job_id: int) -> Job:
        job = self.job(job_id)
        if job.state in (JobState.PAUSED, JobState.PAUSING):
            return job
        if job.state not in RUNNING or not self.worker(job.printer).pause(job_id):
            raise Conflict(f"job {job_id} is {job.state}; only a printing job can pause")
        return self.job(job_id)

    def resume(self, job_id: int) -> Job:
        job = self.job(job_id)
        if job.state in RUNNING:
            return job
        if job.state not in PAUSED_LIKE or not self.worker(job.printer).resume(job_id):
            raise Conflict(f"job {job_id} is {job.state}; only a paused job can resume")
        return self.job(job_id)

    def reorder(self, printer: str, job_ids: list[int]) -> list[Job]:
        """Set the order of a printer's queue; 409 when it changed under the caller."""
        w = self.worker(printer)
        if not self.store.reorder(w.name, job_ids):
            raise Conflict(f"the queue of '{w.name}' changed; reload it and try again")
        return self.store.queue(w.name)

    def reassign(self, job_id: int, printer: str) -> Job:
        """Hand a queued job to another printer (sliced there with that printer's profile)."""
        job = self.job(job_id)
        target = self.worker(printer)
        if job.state != "queued":
            raise Conflict(f"job {job_id} is {job.state}; only a queued job can move")
        moved = self.store.reassign(job_id, target.name)
        if moved is None:
            raise Conflict(f"job {job_id} has just left the queue")
        self.hub.publish("job", printer=target.name, job=job_id, state="queued",
                         moved_from=job.printer)
        target.wake()
        return moved

    def delete(self, job_id: int) -> None:
        job = self.job(job_id)
        if job.state in ACTIVE:
            raise Conflict(f"job {job_id} is {job.state}; cancel it first")
        self.store.delete(job_id)
        if job.gcode_path and job.kind == "stl":
            Path(job.gcode_path).unlink(missing_ok=True)


def _refuse_too_hot(source: Path, name: str, machine) -> None:
    """A G-code job heating past the printer profile's maxima is the submitter's error: 400
    with the line, the value and the limit, and no job (the worker checks again before
    streaming: host.daemon.recorder.scan_gcode)."""
    from host.errors import BadInput
    from host.files import check_gcode_heaters

    try:
        check_gcode_heaters(source, machine, label=name)
    except BadInput as exc:
        raise BadRequest(str(exc)) from None


def _system_user() -> str:
    import getpass

    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no passwd entry (some containers)
        return "owner"
