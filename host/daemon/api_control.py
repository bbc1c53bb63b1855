"""Manual control of a printer for the dashboard, under /api/v1/printers/{name}/.

    POST emergency-stop        M112 now, straight onto the wire (a job on it ends as failed)
    POST control               {"action": ...}: temperature, fan, home, jog, extrude, motors_off
    POST terminal              {"command": "M114"}: sent; the replies follow as `terminal` events
    GET  terminal?after=SEQ    the terminal's lines after SEQ (for clients that poll)
    GET  temperatures?since=T  the last 30 minutes of readings (wall-clock times)

Moving, homing, extruding and motors off would spoil a running job, so they are refused with
409 while one is on the printer (the dashboard disables them too); setting a temperature or
the fan is allowed, as on the printer's own panel. Each action is a few G-code lines sent
between job lines by the worker, like the API's `commands`.
"""
from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from pydantic import BaseModel, ConfigDict, Field

from host.daemon.errors import BadRequest, Conflict

router = APIRouter()
MAX_TEMPERATURE = 320.0  # no FFF hotend in the profiles goes past this; a typo stops here
DISTURBING = {"home", "jog", "extrude", "motors_off"}


class Control(BaseModel):
    model_config = ConfigDict(extra="forbid")
    action: Literal["temperature", "fan", "home", "jog", "extrude", "motors_off"]
    heater: Literal["hotend", "bed"] | None = None  # temperature
    target: float | None = Field(None, ge=0, le=MAX_TEMPERATURE)  # temperature, °C
    speed: float | None = Field(None, ge=0, le=100)  # fan, %
    axes: str = Field("XYZ", pattern="^[XYZxyz]{1,3}$")  # home
    x: float = Field(0.0, ge=-500, le=500)  # jog, mm (relative)
    y: float = Field(0.0, ge=-500, le=500)
    z: float = Field(0.0, ge=-500, le=500)
    amount: float | None = Field(None, ge=-100, le=100)  # extrude, mm of filament (<0 retract)
    feed: float = Field(1800.0, gt=0, le=30000)  # mm/min for jog and extrude


class TerminalCommand(BaseModel):
    model_config = ConfigDict(extra="forbid")
    command: str = Field(min_length=1, max_length=200)


def gcode_for(control: Control) -> list[str]:
    """The G-code lines of one control action; BadRequest when a value it needs is missing."""
    a = control.action
    if a == "temperature":
        if control.heater is None or control.target is None:
            raise BadRequest("temperature needs heater (hotend or bed) and target (°C)")
        code = "M104" if control.heater == "hotend" else "M140"
        return [f"{code} S{control.target:g}"]
    if a == "fan":
        if control.speed is None:
            raise BadRequest("fan needs speed (0-100 %)")
        return [f"M106 S{int(control.speed * 255 / 100 + 0.5)}"] if control.speed > 0 else ["M107"]
    if a == "home":
        return ["G28 " + " ".join(sorted(set(control.axes.upper())))]
    if a == "jog":
        moves = " ".join(f"{axis}{value:g}" for axis, value in
                         (("X", control.x), ("Y", control.y), ("Z", control.z)) if value)
        if not moves:
            raise BadRequest("jog needs a distance on x, y or z")
        return ["G91", f"G1 {moves} F{control.feed:g}", "G90"]
    if a == "extrude":
        if not control.amount:
            raise BadRequest("extrude needs amount (mm of filament; negative retracts)")
        return ["M83", f"G1 E{control.amount:g} F{min(control.feed, 600):g}", "M82"]
    return ["M84"]  # motors_off


def _station(request: Request):
    return request.app.state.station


def _terminal(request: Request):
    return request.app.state.terminal


@router.post("/printers/{name}/emergency-stop", status_code=202)
def emergency_stop(request: Request, name: str) -> dict:
    worker = _station(request).worker(name)
    session = worker.session
    if session is None:
        raise Conflict(f"printer '{name}' is not connected")
    session.emergency_stop()
    _terminal(request).add(worker.name, "sent", "M112 (emergency stop)")
    return {"printer": worker.name, "sent": "M112"}


@router.post("/printers/{name}/control", status_code=202)
def control(request: Request, name: str, body: Control) -> dict:
    station = _station(request)
    worker = station.worker(name)
    if body.action in DISTURBING and worker.job_id is not None:
        raise Conflict(f"printer '{worker.name}' is running job {worker.job_id}; "
                       f"{body.action.replace('_', ' ')} would spoil it")
    lines = gcode_for(body)
    terminal = _terminal(request)
    terminal.attach(worker.name)
    if not worker.send_commands(lines):
        raise Conflict(f"printer '{worker.name}' is not connected")
    for line in lines:
        terminal.add(worker.name, "sent", line)
    return {"printer": worker.name, "sent": lines}


@router.post("/printers/{name}/terminal", status_code=202)
def terminal_send(request: Request, name: str, body: TerminalCommand) -> dict:
    command = body.command.strip()
    if "\n" in command or "\r" in command or not command:
        raise BadRequest("one command, without line breaks")
    worker = _station(request).worker(name)
    terminal = _terminal(request)
    terminal.attach(worker.name)
    if not worker.send_commands([command]):
        raise Conflict(f"printer '{worker.name}' is not connected")
    return terminal.add(worker.name, "sent", command)


@router.get("/printers/{name}/terminal")
def terminal_lines(request: Request, name: str,
                   after: Annotated[int, Query(ge=0)] = 0) -> list[dict]:
    worker = _station(request).worker(name)
    terminal = _terminal(request)
    terminal.attach(worker.name)
    return terminal.lines(worker.name, after)


@router.get("/printers/{name}/temperatures")
async def temperatures(request: Request, name: str,
                       since: Annotated[float, Query(ge=0)] = 0.0) -> list[dict]:
    station = _station(request)
    worker = station.worker(name)
    return station.temperature_log.history(worker.name, since)
