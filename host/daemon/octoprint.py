"""The OctoPrint compatibility layer: the part of OctoPrint's REST API that slicers and
dashboards use, answered field for field as docs.octoprint.org describes it.

Mounted at /api (the default printer, the first configured) and at /printers/{name}/api (one
"OctoPrint host" per printer, for PrusaSlicer/OrcaSlicer/Cura set up with one host each).
It emulates exactly:

    GET    /api/version                   {api, server, text: "OctoPrint ..."}
    GET    /api/server                    {version, safemode}
    GET    /api/settings                  minimal: api, feature (no SD), webcam (none), plugins
    GET    /api/connection                current {state, port, baudrate, printerProfile}, options
    POST   /api/connection                connect (reconnect now; 400 for a port or baud rate not
                                          offered), disconnect (stays closed until connect; 409
                                          while a job runs), fake_ack (204, nothing to do)
    GET    /api/files, /api/files/local   uploaded files, with free/total bytes
    POST   /api/files/local               multipart file, select, print, path -> 201 + Location;
                                          409 when print=true and the printer is busy or the
                                          upload would replace a file a job still needs
    GET    /api/files/local/{path}        one file's entry
    POST   /api/files/local/{path}        {"command": "select", "print": bool} -> 204
    DELETE /api/files/local/{path}        204; 409 while a job needs it
    GET    /api/job                       {job: {file, estimatedPrintTime, ...}, progress, state}
    POST   /api/job                       start, cancel, restart, pause (action pause|resume|toggle)
    GET    /api/printer                   temperature (tool0, bed, history), sd, state {text, flags}
    POST   /api/printer/command           {"command": ...} or {"commands": [...]} -> 204
    GET    /downloads/files/local/{path}  the file itself

Everything else (SD card, timelapse, slicing via OctoPrint's slicer, users, plugins) is
absent and answers 404. An STL uploaded here is sliced by adahost with the printer's preset.

Handlers that answer from memory (status, temperatures, the job in progress) are `async def`
and run on the event loop without a threadpool hop; those that touch SQLite or the upload
folder are plain `def`, which FastAPI runs in its threadpool, off the loop.
"""
from __future__ import annotations

import asyncio
import shutil
import time
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, Form, Request, Response, UploadFile
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from host.daemon.errors import BadRequest, Conflict, NotFound
from host.daemon.station import Station
from host.daemon.store import Job
from host.daemon.uploads import KINDS, kind_of, store_file, upload_path
from host.daemon.recorder import temperature_dict
from host.daemon.worker import PrinterWorker

OCTOPRINT_VERSION = "1.10.0"  # the API generation whose formats these answers follow
ADAHOST_VERSION = "0.1.0"
router = APIRouter()
downloads = APIRouter()

_STATE_TEXT = {"offline": "Offline", "connecting": "Opening serial connection",
               "error": "Offline after error", "closed": "Offline", "idle": "Operational",
               "slicing": "Starting",
               "heating": "Printing", "printing": "Printing", "paused": "Paused"}


def _truthy(value: str | bool | None) -> bool:
    if isinstance(value, bool):
        return value
    return (value or "").strip().lower() in ("true", "yes", "y", "1")


def _station(request: Request) -> Station:
    return request.app.state.station


def _printer(request: Request) -> PrinterWorker:
    return _station(request).worker(request.path_params.get("printer"))


def _root(request: Request) -> str:
    """The URL this OctoPrint instance lives at (with /printers/{name} when mounted there)."""
    base = str(request.base_url).rstrip("/")
    name = request.path_params.get("printer")
    return f"{base}/printers/{name}" if name else base


def _operational(worker: PrinterWorker) -> bool:
    return worker.link in ("idle", "busy")


def _file_entry(request: Request, path: Path) -> dict[str, Any]:
    station = _station(request)
    rel = path.relative_to(station.upload_dir.resolve()).as_posix()
    kind = KINDS.get(path.suffix.lower(), "gcode")
    stat = path.stat()
    root = _root(request)
    return {
        "name": path.name, "display": path.name, "path": rel,
        "type": "machinecode" if kind == "gcode" else "model",
        "typePath": ["machinecode", "gcode"] if kind == "gcode" else ["model", "stl"],
        "origin": "local", "size": stat.st_size, "date": int(stat.st_mtime),
        "refs": {"resource": f"{root}/api/files/local/{rel}",
                 "download": f"{root}/downloads/files/local/{rel}"},
    }


def _existing(request: Request, location: str, path: str) -> Path:
    if location != "local":
        raise NotFound(f"location '{location}' does not exist here (only 'local')")
    target = upload_path(_station(request).upload_dir, Path(path).name, str(Path(path).parent))
    if not target.is_file():
        raise NotFound(f"no file '{path}'")
    return target


# ---- server ---------------------------------------------------------------------------------

@router.get("/version")
async def version() -> dict:
    return {"api": "0.1", "server": OCTOPRINT_VERSION,
            "text": f"OctoPrint {OCTOPRINT_VERSION} (adahost {ADAHOST_VERSION})"}


@router.get("/server")
async def server() -> dict:
    return {"version": OCTOPRINT_VERSION, "safemode": None}


@router.get("/settings")
async def settings() -> dict:
    return {"api": {"allowCrossOrigin": False},
            "feature": {"sdSupport": False, "temperatureGraph": True},
            "folder": {"uploads": "local"},
            "webcam": {"webcamEnabled": False, "streamUrl": "", "snapshotUrl": "",
                       "flipH": False, "flipV": False, "rotate90": False},
            "plugins": {}}


@router.get("/connection")
async def connection(request: Request) -> dict:
    w = _printer(request)
    state = _station(request).printer_state(w.name)
    baud = w.profile.serial.baud
    connected = _operational(w)  # OctoPrint names no port or baud rate while closed
    return {"current": {"state": _STATE_TEXT.get(state, "Operational"),
                        "port": w.settings.port if connected else None,
                        "baudrate": baud if connected else None, "printerProfile": w.profile.id},
            "options": {"ports": [w.settings.port], "baudrates": [baud],
                        "printerProfiles": [{"id": w.profile.id, "name": w.profile.name}],
                        "portPreference": w.settings.port, "baudratePreference": baud,
                        "printerProfilePreference": w.profile.id, "autoconnect": True}}


class ConnectionCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Literal["connect", "disconnect", "fake_ack"]
    port: str | None = None
    baudrate: int | None = None
    printerProfile: str | None = None


@router.post("/connection", status_code=204)
async def connection_command(request: Request, body: ConnectionCommand) -> Response:
    """As OctoPrint: connect (or reconnect) with the offered options only, disconnect until
    the next connect. Unlike OctoPrint, a disconnect never aborts a running job (409: cancel
    it first), and fake_ack is accepted but does nothing: the protocol recovers a lost `ok`
    on its own timeouts."""
    w = _printer(request)
    if body.command == "connect":
        offered = {"port": (body.port, w.settings.port), "baudrate":
                   (body.baudrate, w.profile.serial.baud), "printerProfile":
                   (body.printerProfile, w.profile.id)}
        for field, (given, only) in offered.items():
            if given is not None and given != only:
                raise BadRequest(f"{field} {given!r} is not among the options ({only!r})")
        w.request_reconnect()
    elif body.command == "disconnect":
        if not w.request_disconnect():
            raise Conflict(f"printer '{w.name}' is running a job; cancel it before "
                           "disconnecting")
    return Response(status_code=204)


# ---- files ----------------------------------------------------------------------------------

def _listing(request: Request) -> dict:
    station = _station(request)
    root = station.upload_dir.resolve()
    files = [_file_entry(request, p) for p in sorted(root.rglob("*"))
             if p.is_file() and p.suffix.lower() in KINDS]
    usage = shutil.disk_usage(root)
    return {"files": files, "free": usage.free, "total": usage.total}


@router.get("/files")
def files(request: Request) -> dict:
    return _listing(request)


@router.get("/files/{location}")
def files_at(request: Request, location: str) -> dict:
    if location != "local":
        raise NotFound(f"location '{location}' does not exist here (only 'local')")
    return _listing(request)


@router.post("/files/{location}", status_code=201)
async def upload(request: Request, response: Response, location: str,
                 file: Annotated[UploadFile | None, File()] = None,
                 select: Annotated[str, Form()] = "false",
                 print_: Annotated[str, Form(alias="print")] = "false",
                 path: Annotated[str, Form()] = "",
                 foldername: Annotated[str | None, Form()] = None) -> dict:
    station, w = _station(request), _printer(request)
    if location != "local":
        raise NotFound(f"location '{location}' does not exist here (only 'local')")
    if file is None:
        if foldername:
            folder = upload_path(station.upload_dir, "x", f"{path}/{foldername}").parent
            folder.mkdir(parents=True, exist_ok=True)
            rel = folder.relative_to(station.upload_dir.resolve()).as_posix()
            response.headers["Location"] = f"{_root(request)}/api/files/local/{rel}"
            return {"folder": {"name": folder.name, "path": rel, "origin": "local"},
                    "done": True}
        raise BadRequest("no 'file' (or 'foldername') field in the upload")
    if not file.filename:
        raise BadRequest("the 'file' field has no file name")
    kind_of(file.filename)  # 415 for anything but G-code and STL
    target = upload_path(station.upload_dir, file.filename, path)
    want_print = _truthy(print_)
    want_select = want_print or _truthy(select)
    if await asyncio.to_thread(station.store.uses_source, target):
        raise Conflict(f"'{target.name}' belongs to a job that has not finished")
    if want_print and station.looks_busy(w.name):  # submit() decides under its lock
        raise Conflict(f"printer '{w.name}' is busy with another job")
    await asyncio.to_thread(store_file, file.file, target)
    effective_print = effective_select = False
    if want_select and _operational(w):
        effective_select = True
        station.select(w.name, target)
        if want_print:
            try:
                await asyncio.to_thread(station.submit, w.name, target, target.name,
                                        only_if_idle=True)
            except Conflict:
                raise Conflict(f"printer '{w.name}' became busy; '{target.name}' was stored "
                               "but not started") from None
            effective_print = True
    entry = _file_entry(request, target)
    response.headers["Location"] = entry["refs"]["resource"]
    return {"files": {"local": entry}, "done": True, "effectiveSelect": effective_select,
            "effectivePrint": effective_print}


@router.get("/files/{location}/{path:path}")
def file_info(request: Request, location: str, path: str) -> dict:
    return _file_entry(request, _existing(request, location, path))


class FileCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: str
    print: bool = False


@router.post("/files/{location}/{path:path}", status_code=204)
def file_command(request: Request, location: str, path: str, body: FileCommand) -> Response:
    station, w = _station(request), _printer(request)
    target = _existing(request, location, path)
    if body.command == "select":
        if station.active_job(w.name) is not None:
            raise Conflict(f"printer '{w.name}' is printing")
        if body.print and not _operational(w):
            raise Conflict(f"printer '{w.name}' is not operational")
        station.select(w.name, target)
        if body.print:
            station.submit(w.name, target, target.name, only_if_idle=True)
    elif body.command == "unselect":
        if station.selected(w.name) is None:
            raise Conflict("no file is selected")
        station.select(w.name, None)
    else:
        raise BadRequest(f"file command '{body.command}' is not supported (select, unselect)")
    return Response(status_code=204)


@router.delete("/files/{location}/{path:path}", status_code=204)
def file_delete(request: Request, location: str, path: str) -> Response:
    station = _station(request)
    target = _existing(request, location, path)
    if station.store.uses_source(target):
        raise Conflict(f"'{path}' belongs to a job that has not finished")
    target.unlink()
    station.forget_file(target)
    return Response(status_code=204)


@downloads.get("/downloads/files/local/{path:path}")
def download(request: Request, path: str) -> FileResponse:
    return FileResponse(_existing(request, "local", path))


# ---- job ------------------------------------------------------------------------------------

def _job_file(request: Request, job: Job | None, selected: Path | None) -> dict[str, Any]:
    station = _station(request)
    source = Path(job.source_path) if job else selected
    if source is None:
        return {"name": None, "path": None, "display": None, "origin": None, "size": None,
                "date": None}
    try:
        rel = source.resolve().relative_to(station.upload_dir.resolve()).as_posix()
    except ValueError:
        rel = source.name
    exists = source.is_file()
    return {"name": source.name, "path": rel, "display": job.name if job else source.name,
            "origin": "local", "size": source.stat().st_size if exists else None,
            "date": int(source.stat().st_mtime) if exists else None}


@router.get("/job")
async def job_info(request: Request) -> dict:
    station, w = _station(request), _printer(request)
    job = station.active_job(w.name)
    state = station.printer_state(w.name)
    progress: dict[str, Any] = {"completion": None, "filepos": None, "printTime": None,
                                "printTimeLeft": None, "printTimeLeftOrigin": None}
    if job is not None and job.progress is not None:
        fraction = job.progress
        left, origin = job.remaining_s, "estimate"
        if left is None and job.estimated_s is not None:
            left, origin = job.estimated_s * (1.0 - fraction), "analysis"
        progress = {
            "completion": 100.0 * fraction,
            "filepos": int(fraction * job.size) if job.kind == "gcode" else None,
            "printTime": int(time.time() - job.started) if job.started else None,
            "printTimeLeft": int(left) if left is not None else None,
            "printTimeLeftOrigin": origin if left is not None else None}
    answer = {"job": {"file": _job_file(request, job, station.selected(w.name)),
                      "estimatedPrintTime": job.estimated_s if job else None,
                      "averagePrintTime": None, "lastPrintTime": None,
                      "filament": None, "user": None},
              "progress": progress, "state": _STATE_TEXT.get(state, "Operational")}
    if w.error:
        answer["error"] = w.error
    return answer


class JobCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Literal["start", "cancel", "restart", "pause"]
    action: Literal["pause", "resume", "toggle"] = "toggle"


@router.post("/job", status_code=204)
def job_command(request: Request, body: JobCommand) -> Response:
    station, w = _station(request), _printer(request)
    job = station.active_job(w.name)
    if body.command == "start":
        selected = station.selected(w.name)
        if job is not None or not _operational(w):
            raise Conflict(f"printer '{w.name}' is busy or not operational")
        if selected is None or not selected.is_file():
            raise Conflict("no file is selected")
        station.submit(w.name, selected, selected.name, only_if_idle=True)
    elif job is None:
        raise Conflict(f"printer '{w.name}' has no active job")
    elif body.command == "cancel":
        station.cancel(job.id)
    elif body.command == "restart":
        if job.state != "paused":
            raise Conflict("only a paused job can be restarted")
        station.cancel(job.id)
        station.submit(w.name, Path(job.source_path), job.name, job.options.get("preset"),
                       job.options.get("overrides"))
    elif body.action == "pause" or (body.action == "toggle" and job.state != "paused"):
        station.pause(job.id)
    else:
        station.resume(job.id)
    return Response(status_code=204)


# ---- printer --------------------------------------------------------------------------------

def _tempdata(reading: dict[str, Any], tool: str) -> dict[str, Any]:
    key = "hotend" if tool == "tool0" else "bed"
    return {"actual": reading[key], "target": reading[f"{key}_target"]}


@router.get("/printer")
async def printer_state(request: Request, history: str | None = None, limit: int | None = None,
                  exclude: str = "") -> dict:
    station, w = _station(request), _printer(request)
    if not _operational(w):
        raise Conflict(f"printer '{w.name}' is not operational ({w.link})")
    excluded = {e.strip() for e in exclude.split(",") if e.strip()}
    answer: dict[str, Any] = {}
    state = station.printer_state(w.name)
    if "temperature" not in excluded:
        session = w.session
        latest = getattr(session, "temperatures", None)
        temps: dict[str, Any] = {}
        if latest is not None:
            now = temperature_dict(latest)
            temps["tool0"] = _tempdata(now, "tool0") | {"offset": 0}
            if now["bed"] is not None:
                temps["bed"] = _tempdata(now, "bed") | {"offset": 0}
        if _truthy(history):
            readings = [temperature_dict(r) for r in
                        list(getattr(session, "temperature_history", None) or ())]
            if limit is not None and limit >= 0:
                readings = readings[-limit:] if limit else []
            temps["history"] = [
                {"time": int(r["time"]), "tool0": _tempdata(r, "tool0"),
                 **({"bed": _tempdata(r, "bed")} if r["bed"] is not None else {})}
                for r in reversed(readings)]  # newest first, as OctoPrint sends them
        answer["temperature"] = temps
    if "sd" not in excluded:
        answer["sd"] = {"ready": False}
    if "state" not in excluded:
        printing = state in ("slicing", "heating", "printing")
        answer["state"] = {"text": _STATE_TEXT.get(state, "Operational"), "flags": {
            "operational": True, "paused": state == "paused", "printing": printing,
            "cancelling": False, "pausing": False, "resuming": False, "finishing": False,
            "sdReady": False, "error": False, "ready": state == "idle",
            "closedOrError": False}}
    return answer


class ArbitraryCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    commands: list[Annotated[str, Field(min_length=1, max_length=200)]] | None = None
    script: str | None = None


@router.post("/printer/command", status_code=204)
async def printer_command(request: Request, body: ArbitraryCommand) -> Response:
    w = _printer(request)
    if body.script is not None:
        raise BadRequest("G-code scripts are not supported; send 'commands'")
    given = ([body.command] if body.command else []) + (body.commands or [])
    if not given or (body.command and body.commands):
        raise BadRequest("send exactly one of 'command' and 'commands'")
    if any("\n" in c or "\r" in c for c in given):
        raise BadRequest("one command per entry; no line breaks inside a command")
    if not w.send_commands(given):
        raise Conflict(f"printer '{w.name}' is not operational")
    return Response(status_code=204)
