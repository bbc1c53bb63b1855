"""OctoPrint's job and printer API: the job in progress and its commands, the printer's
state and temperatures, arbitrary G-code, and the control panel's jog, home, temperature
targets, offsets and extrusion (what farm managers and phone apps send).

Motion and extrusion are refused (409) while a job streams, as OctoPrint refuses them; a
paused job allows them. Temperature offsets are kept per printer and added to the targets
this API sets, as OctoPrint does (they do not rewrite the job's own lines).
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from host.daemon.errors import BadRequest, Conflict
from host.daemon.jobstate import PAUSED_LIKE, JobState
from host.daemon.octoprint_state import (job_of, operational, printer_of, progress_of,
                                         state_of, station_of, tempdata, temps_entry, truthy)
from host.daemon.recorder import temperature_dict
from host.daemon.worker import PrinterWorker

router = APIRouter()


# ---- job ------------------------------------------------------------------------------------

@router.get("/job")
async def job_info(request: Request) -> dict:
    station, w = station_of(request), printer_of(request)
    job = station.active_job(w.name)
    state = state_of(w, job)
    answer = {"job": job_of(station, w, job), "progress": progress_of(job),
              "state": state["text"]}
    if w.error:
        answer["error"] = w.error
    return answer


class JobCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Literal["start", "cancel", "restart", "pause"]
    action: Literal["pause", "resume", "toggle"] = "toggle"


@router.post("/job", status_code=204)
def job_command(request: Request, body: JobCommand) -> Response:
    station, w = station_of(request), printer_of(request)
    job = station.active_job(w.name)
    if body.command == "start":
        selected = station.selected(w.name)
        if job is not None or not operational(w):
            raise Conflict(f"printer '{w.name}' is busy or not operational")
        if selected is None or not selected.is_file():
            raise Conflict("no file is selected")
        station.submit(w.name, selected, selected.name, only_if_idle=True)
    elif job is None:
        raise Conflict(f"printer '{w.name}' has no active job")
    elif body.command == "cancel":
        station.cancel(job.id)
    elif body.command == "restart":
        if job.state != JobState.PAUSED:
            raise Conflict("only a paused job can be restarted")
        station.cancel(job.id)
        station.submit(w.name, Path(job.source_path), job.name, job.options.get("preset"),
                       job.options.get("overrides"))
    elif body.action == "pause" or (body.action == "toggle" and job.state not in PAUSED_LIKE):
        station.pause(job.id)
    else:
        station.resume(job.id)
    return Response(status_code=204)


# ---- printer --------------------------------------------------------------------------------

@router.get("/printer")
async def printer_state(request: Request, history: str | None = None, limit: int | None = None,
                        exclude: str = "") -> dict:
    station, w = station_of(request), printer_of(request)
    if not operational(w):
        raise Conflict(f"printer '{w.name}' is not operational ({w.link})")
    excluded = {e.strip() for e in exclude.split(",") if e.strip()}
    answer: dict[str, Any] = {}
    if "temperature" not in excluded:
        session = w.session
        latest = getattr(session, "temperatures", None)
        temps: dict[str, Any] = {}
        if latest is not None:
            now = temperature_dict(latest)
            temps["tool0"] = tempdata(now, "tool0") | {"offset": w.offsets["tool0"]}
            if now["bed"] is not None:
                temps["bed"] = tempdata(now, "bed") | {"offset": w.offsets["bed"]}
        if truthy(history):
            readings = list(getattr(session, "temperature_history", None) or ())
            if limit is not None and limit >= 0:
                readings = readings[-limit:] if limit else []
            # newest first, as OctoPrint sends them
            temps["history"] = [temps_entry(r) for r in reversed(readings)]
        answer["temperature"] = temps
    if "sd" not in excluded:
        answer["sd"] = {"ready": False}
    if "state" not in excluded:
        state = state_of(w, station.active_job(w.name))
        answer["state"] = {"text": state["text"], "flags": state["flags"]}
    return answer


Command = Annotated[str, Field(min_length=1, max_length=200)]


class ArbitraryCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Command | None = None
    commands: list[Command] | None = None
    script: str | None = None


@router.post("/printer/command", status_code=204)
async def printer_command(request: Request, body: ArbitraryCommand) -> Response:
    w = printer_of(request)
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


def _send(request: Request, w: PrinterWorker, commands: list[str], moves: bool) -> Response:
    if moves:
        job = station_of(request).active_job(w.name)
        if job is not None and job.state not in PAUSED_LIKE:
            raise Conflict(f"printer '{w.name}' is printing; pause the job to move it")
    if not w.send_commands(commands):
        raise Conflict(f"printer '{w.name}' is not operational")
    return Response(status_code=204)


class PrintheadCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Literal["jog", "home", "feedrate"]
    x: float | None = None
    y: float | None = None
    z: float | None = None
    absolute: bool = False
    speed: float | None = Field(None, gt=0)
    axes: list[Literal["x", "y", "z"]] = []
    factor: float | None = Field(None, gt=0)


@router.post("/printer/printhead", status_code=204)
def printhead(request: Request, body: PrintheadCommand) -> Response:
    w = printer_of(request)
    if body.command == "jog":
        axes = " ".join(f"{a.upper()}{v:g}" for a, v in (("x", body.x), ("y", body.y),
                                                          ("z", body.z)) if v is not None)
        if not axes:
            raise BadRequest("jog needs at least one of x, y, z")
        feed = f" F{body.speed:g}" if body.speed else ""
        move = f"G1 {axes}{feed}"
        # relative moves go back to absolute after, so the job's own moves stay absolute
        lines = ["G90", move] if body.absolute else ["G91", move, "G90"]
        return _send(request, w, lines, moves=True)
    if body.command == "home":
        if not body.axes:
            raise BadRequest("home needs 'axes' (x, y, z)")
        return _send(request, w, ["G28 " + " ".join(a.upper() for a in body.axes)], moves=True)
    if body.factor is None:
        raise BadRequest("feedrate needs 'factor'")
    factor = body.factor * 100 if body.factor <= 1.0 else body.factor  # 0.9 or 90 (percent)
    return _send(request, w, [f"M220 S{factor:g}"], moves=False)


class HeaterCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: Literal["target", "offset", "extrude", "select", "flowrate"]
    targets: dict[str, float] = {}
    offsets: dict[str, float] = {}
    target: float | None = None
    offset: float | None = None
    amount: float | None = None
    speed: float | None = Field(None, gt=0)
    tool: str | None = None
    factor: float | None = Field(None, gt=0)


def _heaters(request: Request, body: HeaterCommand, heater: Literal["tool", "bed"]) -> Response:
    w = printer_of(request)
    if heater == "tool":
        given = body.targets if body.command == "target" else body.offsets
    else:  # the bed's own form is a single number
        value = body.target if body.command == "target" else body.offset
        given = {"bed": value} if value is not None else {}
    if body.command in ("target", "offset"):
        if not given:
            raise BadRequest(f"{body.command} needs values for {'tool0' if heater == 'tool' else 'bed'}")
        unknown = set(given) - {"tool0", "bed"}
        if unknown:
            raise BadRequest(f"unknown heater {', '.join(sorted(unknown))} (this printer has "
                             "tool0 and bed)")
        if any(not -50 <= v <= 400 for v in given.values()):
            raise BadRequest("temperatures and offsets must be between -50 and 400")
        if body.command == "offset":
            w.offsets.update(given)
            return Response(status_code=204)
        code = {"tool0": "M104", "bed": "M140"}
        return _send(request, w, [f"{code[h]} S{max(0.0, t + w.offsets[h]):g}"
                                  for h, t in given.items()], moves=False)
    if heater == "bed":
        raise BadRequest(f"bed command '{body.command}' is not supported (target, offset)")
    if body.command == "extrude":
        if body.amount is None:
            raise BadRequest("extrude needs 'amount'")
        feed = f" F{body.speed:g}" if body.speed else " F300"
        return _send(request, w, ["M83", f"G1 E{body.amount:g}{feed}", "M82"], moves=True)
    if body.command == "select":
        if body.tool != "tool0":
            raise BadRequest("this printer has one tool, tool0")
        return _send(request, w, ["T0"], moves=True)
    if body.factor is None:
        raise BadRequest("flowrate needs 'factor'")
    factor = body.factor * 100 if body.factor <= 1.0 else body.factor
    return _send(request, w, [f"M221 S{factor:g}"], moves=False)


@router.post("/printer/tool", status_code=204)
def tool(request: Request, body: HeaterCommand) -> Response:
    return _heaters(request, body, "tool")


@router.post("/printer/bed", status_code=204)
def bed(request: Request, body: HeaterCommand) -> Response:
    return _heaters(request, body, "bed")


@router.post("/printer/bed/clear")
def clear_bed(request: Request) -> dict:
    """adahost's own: the part is off the bed, the next queued job may start."""
    w = printer_of(request)
    station_of(request).clear_bed(w.name)
    return {"printer": w.name, "bedClear": True}
