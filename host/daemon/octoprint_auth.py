"""OctoPrint's server-wide answers: version, server, settings (with the appearance name a farm
manager sets), the passive login and current user, system commands and printer profiles,
and the connection of one printer.

The session flow (docs.octoprint.org, "Login"): a client holding the API key posts
`{"passive": true}` to /api/login and gets the station owner's user name and a session
token, which it hands the push socket as `{"auth": "name:session"}`. Sessions live in
memory: a restart ends them and the socket tells its clients `reauthRequired`.
"""
from __future__ import annotations

import json
import secrets
import threading
from collections.abc import Callable
from typing import Any, Literal

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict

from host.daemon.errors import BadRequest, Conflict
from host.daemon.octoprint_state import (ADAHOST_VERSION, OCTOPRINT_VERSION, operational,
                                         printer_of, state_of, station_of)

router = APIRouter()
# what OctoPrint's admin group holds; clients read it to decide which controls to show
PERMISSIONS = ["ADMIN", "STATUS", "CONNECTION", "CONTROL", "FILES_LIST", "FILES_UPLOAD",
               "FILES_DOWNLOAD", "FILES_DELETE", "FILES_SELECT", "PRINT", "GCODE_VIEWER",
               "MONITOR_TERMINAL", "SETTINGS_READ", "SETTINGS", "WEBCAM", "SYSTEM"]
APPEARANCE_FILE = "appearance.json"


class Sessions:
    """Login sessions of OctoPrint clients: token -> user name; `ended` hears a logout."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._names: dict[str, str] = {}
        self.ended: list[Callable[[str], None]] = []

    def open(self, name: str) -> str:
        token = secrets.token_hex(16)
        with self._lock:
            self._names[token] = name
        return token

    def valid(self, name: str, token: str) -> bool:
        with self._lock:
            return self._names.get(token) == name

    def close(self, token: str) -> bool:
        with self._lock:
            gone = self._names.pop(token, None) is not None
        if gone:
            for listener in self.ended:
                listener(token)
        return gone


def _user(request: Request, session: str | None) -> dict[str, Any]:
    name = station_of(request).owner
    groups = ["admins", "users"]
    answer: dict[str, Any] = {
        "name": name, "active": True, "admin": True, "user": True, "apikey": None,
        "settings": {}, "groups": groups, "permissions": PERMISSIONS,
        "roles": ["user", "admin"], "needs": {"group": groups, "role": [p.lower() for p in
                                                                        PERMISSIONS]},
        "_is_external_client": False, "_login_mechanism": "apikey"}
    if session is not None:
        answer["session"] = session
    return answer


@router.post("/login")
async def login(request: Request, response: Response) -> dict:
    """Passive login with the API key (the app checked it: a wrong key never gets here)."""
    kind = request.headers.get("content-type", "")
    if "json" in kind:
        try:
            body = json.loads(await request.body() or b"{}")
        except ValueError:
            raise BadRequest("the login body is not JSON") from None
    else:
        body = dict(await request.form())
    if not isinstance(body, dict):
        raise BadRequest("the login body must be an object")
    if "user" in body and "pass" in body and not body.get("passive"):
        raise BadRequest("log in passively with the API key (user and password are not kept)")
    token = request.app.state.sessions.open(station_of(request).owner)
    response.headers["Cache-Control"] = "no-store"
    return _user(request, token)


@router.post("/logout", status_code=204)
async def logout(request: Request) -> Response:
    token = request.headers.get("x-octoprint-session") or request.query_params.get("session")
    if token:
        request.app.state.sessions.close(token)
    return Response(status_code=204)


@router.get("/currentuser")
async def current_user(request: Request) -> dict:
    user = _user(request, None)
    return {"name": user["name"], "permissions": PERMISSIONS, "groups": user["groups"]}


@router.get("/version")
async def version() -> dict:
    return {"api": "0.1", "server": OCTOPRINT_VERSION,
            "text": f"OctoPrint {OCTOPRINT_VERSION} (adahost {ADAHOST_VERSION})"}


@router.get("/server")
async def server() -> dict:
    return {"version": OCTOPRINT_VERSION, "safemode": None}


def _appearance(request: Request) -> dict[str, Any]:
    path = station_of(request).state_dir / APPEARANCE_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {"name": "", "color": "default"}


@router.get("/settings")
def settings(request: Request) -> dict:
    return {"api": {"allowCrossOrigin": False},
            "appearance": _appearance(request),
            "feature": {"sdSupport": False, "temperatureGraph": True},
            "folder": {"uploads": "local"},
            "webcam": {"webcamEnabled": False, "streamUrl": "", "snapshotUrl": "",
                       "flipH": False, "flipV": False, "rotate90": False},
            "plugins": {}}


class Appearance(BaseModel):
    model_config = ConfigDict(extra="allow")
    name: str | None = None
    color: str | None = None


class SettingsChange(BaseModel):
    model_config = ConfigDict(extra="allow")  # other sections are accepted and ignored
    appearance: Appearance | None = None


@router.post("/settings")
def change_settings(request: Request, body: SettingsChange) -> dict:
    """OctoPrint clients (farm managers) name the instance here; the rest is ignored."""
    if body.appearance is not None:
        current = _appearance(request)
        for key in ("name", "color"):
            value = getattr(body.appearance, key)
            if value is not None:
                if len(value) > 200 or "\n" in value:
                    raise BadRequest(f"appearance.{key}: one line of at most 200 characters")
                current[key] = value
        path = station_of(request).state_dir / APPEARANCE_FILE
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(current) + "\n")
        tmp.replace(path)
    return settings(request)


@router.get("/system/commands")
async def system_commands() -> dict:
    return {"core": [], "custom": []}  # no shutdown/reboot over the API


@router.get("/printerprofiles")
async def printer_profiles(request: Request) -> dict:
    station = station_of(request)
    mine = printer_of(request)
    profiles: dict[str, Any] = {}
    for w in station.workers.values():
        m = w.profile.machine
        profiles[w.profile.id] = {
            "id": w.profile.id, "name": w.profile.name, "model": w.profile.name,
            "current": w.profile.id == mine.profile.id,
            "default": w.profile.id == mine.profile.id, "resource": "",
            "heatedBed": True, "heatedChamber": False, "extruder": {
                "count": 1, "nozzleDiameter": m.nozzle_diameter},
            "volume": {"width": m.bed_x, "depth": m.bed_y, "height": m.max_z,
                       "formFactor": "rectangular",
                       "origin": "center" if m.origin_at_center else "lowerleft"}}
    return {"profiles": profiles}


@router.get("/connection")
async def connection(request: Request) -> dict:
    w = printer_of(request)
    text = state_of(w, station_of(request).active_job(w.name))["text"]
    baud = w.profile.serial.baud
    connected = operational(w)  # OctoPrint names no port or baud rate while closed
    return {"current": {"state": text,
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
    w = printer_of(request)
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
