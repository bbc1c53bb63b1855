"""What every OctoPrint answer about one printer shares: its state text and flags, the job's
file, progress and temperatures, built from the station's memory (no Request needed), so the
REST answers (/api/job, /api/printer) and the push socket's `current` frames say the same.

State texts and flags follow OctoPrint's printer states (Operational, Starting, Printing,
Pausing, Paused, Resuming, Finishing, Cancelling, Error, Offline): the in-between states are
the job's own (jobstate), so a farm manager sees Cancelling until the printer has parked.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from fastapi import Request

from host.daemon.jobstate import ON_PRINTER, JobState
from host.daemon.recorder import temperature_dict
from host.daemon.station import Station
from host.daemon.store import Job
from host.daemon.worker import PrinterWorker

OCTOPRINT_VERSION = "1.10.0"  # the API generation whose formats these answers follow
ADAHOST_VERSION = "0.1.0"

_JOB_TEXT = {JobState.SLICING: "Starting", JobState.HEATING: "Printing",
             JobState.PRINTING: "Printing", JobState.PAUSING: "Pausing",
             JobState.PAUSED: "Paused", JobState.RESUMING: "Resuming",
             JobState.FINISHING: "Finishing", JobState.CANCELLING: "Cancelling"}
_LINK_TEXT = {"offline": "Offline", "connecting": "Opening serial connection",
              "closed": "Offline", "idle": "Operational", "busy": "Operational"}
STATE_IDS = {"Operational": "OPERATIONAL", "Starting": "STARTING", "Printing": "PRINTING",
             "Pausing": "PAUSING", "Paused": "PAUSED", "Resuming": "RESUMING",
             "Finishing": "FINISHING", "Cancelling": "CANCELLING", "Offline": "OFFLINE",
             "Opening serial connection": "OPEN_SERIAL"}


def truthy(value: str | bool | None) -> bool:
    if isinstance(value, bool):
        return value
    return (value or "").strip().lower() in ("true", "yes", "y", "1")


def station_of(request: Request) -> Station:
    return request.app.state.station


def printer_of(request: Request) -> PrinterWorker:
    return station_of(request).worker(request.path_params.get("printer"))


def root_of(request: Request) -> str:
    """The URL this OctoPrint instance lives at (with /printers/{name} when mounted there)."""
    base = str(request.base_url).rstrip("/")
    name = request.path_params.get("printer")
    return f"{base}/printers/{name}" if name else base


def operational(worker: PrinterWorker) -> bool:
    return worker.link in ("idle", "busy")


def state_of(worker: PrinterWorker, job: Job | None) -> dict[str, Any]:
    """OctoPrint's {text, flags, error} for a printer with this active job (or none)."""
    if worker.link == "error":
        text, error = f"Error: {worker.error or 'the printer reported an error'}", worker.error
    elif not operational(worker):
        text, error = _LINK_TEXT.get(worker.link, "Offline"), ""
    elif job is not None and job.state in _JOB_TEXT:
        text, error = _JOB_TEXT[job.state], ""
    else:
        text, error = "Operational", ""
    is_error = worker.link == "error"
    is_operational = operational(worker)
    state = job.state if job is not None and is_operational else None
    printing = state in (JobState.SLICING, JobState.HEATING, JobState.PRINTING,
                         JobState.FINISHING)
    return {"text": text, "error": error, "flags": {
        "operational": is_operational, "printing": printing,
        "cancelling": state == JobState.CANCELLING, "pausing": state == JobState.PAUSING,
        "resuming": state == JobState.RESUMING, "finishing": state == JobState.FINISHING,
        "closedOrError": not is_operational, "error": is_error,
        "paused": state in (JobState.PAUSED, JobState.PAUSING),
        "ready": is_operational and job is None and worker.bed_clear,
        "sdReady": False}}


def job_file(station: Station, job: Job | None, selected: Path | None) -> dict[str, Any]:
    source = Path(job.source_path) if job else selected
    if source is None:
        return {"name": None, "path": None, "display": None, "origin": None, "size": None,
                "date": None}
    try:
        rel = source.resolve().relative_to(station.upload_dir.resolve()).as_posix()
    except ValueError:
        rel = source.name
    try:
        stat = source.stat()
        size, date = stat.st_size, int(stat.st_mtime)
    except OSError:
        size = date = None
    return {"name": source.name, "path": rel, "display": job.name if job else source.name,
            "origin": "local", "size": size, "date": date}


def progress_of(job: Job | None) -> dict[str, Any]:
    if job is None or job.progress is None:
        return {"completion": None, "filepos": None, "printTime": None,
                "printTimeLeft": None, "printTimeLeftOrigin": None}
    fraction = job.progress
    left, origin = job.remaining_s, "estimate"
    if left is None and job.estimated_s is not None:
        left, origin = job.estimated_s * (1.0 - fraction), "analysis"
    return {"completion": 100.0 * fraction,
            "filepos": int(fraction * job.size) if job.kind == "gcode" else None,
            "printTime": int(time.time() - job.started) if job.started else None,
            "printTimeLeft": int(left) if left is not None else None,
            "printTimeLeftOrigin": origin if left is not None else None}


def job_of(station: Station, worker: PrinterWorker, job: Job | None) -> dict[str, Any]:
    return {"file": job_file(station, job, station.selected(worker.name)),
            "estimatedPrintTime": job.estimated_s if job else None,
            "averagePrintTime": None, "lastPrintTime": None, "filament": None,
            "user": station.owner if job else None}


def tempdata(reading: dict[str, Any], tool: str) -> dict[str, Any]:
    key = "hotend" if tool == "tool0" else "bed"
    return {"actual": reading[key], "target": reading[f"{key}_target"]}


def temps_entry(reading: Any) -> dict[str, Any]:
    """One {time, tool0, bed} entry of a TemperatureReading (push `temps`, REST history)."""
    r = temperature_dict(reading)
    entry: dict[str, Any] = {"time": int(r["time"]), "tool0": tempdata(r, "tool0")}
    if r["bed"] is not None:
        entry["bed"] = tempdata(r, "bed")
    return entry


_ENDS = {JobState.PAUSED: "PrintPaused", JobState.CANCELLING: "PrintCancelling",
         JobState.CANCELLED: "PrintCancelled", JobState.DONE: "PrintDone",
         JobState.FAILED: "PrintFailed", JobState.INTERRUPTED: "PrintFailed"}


def print_events(station: Station, before: JobState | None,
                 job: Job) -> list[tuple[str, dict[str, Any]]]:
    """OctoPrint's print events (name, payload) for a job's change from `before` (None:
    unknown) to its present state: PrintStarted, PrintPaused, PrintResumed, PrintCancelling,
    PrintCancelled, PrintDone, PrintFailed (the push socket and MQTT both send them)."""
    info = job_file(station, job, None)
    file = {"name": info["name"], "path": info["path"], "origin": "local",
            "size": info["size"], "owner": station.owner, "user": station.owner}
    if job.state == JobState.HEATING and before in (None, JobState.QUEUED, JobState.SLICING):
        return [("PrintStarted", file)]
    if job.state in (JobState.PRINTING, JobState.HEATING) and before == JobState.RESUMING:
        return [("PrintResumed", file)]
    if job.state not in _ENDS or (job.state == JobState.CANCELLED and before is not None
                                  and before not in ON_PRINTER):
        return []  # a queued job cancelled never started printing
    elapsed = {"time": (job.finished or time.time()) - job.started} if job.started else {}
    extra = {"reason": job.reason} if job.state in (JobState.FAILED,
                                                    JobState.INTERRUPTED) else {}
    return [(_ENDS[job.state], file | elapsed | extra)]
