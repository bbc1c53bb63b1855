"""Each printer's serial log (drivers.serial_log): `<state>/printers/<name>/serial.log`, rotated,
off unless the printer's `serial_log = true` or the API switches it on.

    PUT /api/v1/printers/{name}/serial-log  {"enabled": true}   -> {"enabled", "path", "lines"}
    GET /api/v1/printers/{name}/serial-log                        -> the log's text (404 when none)

A `SerialLogSwitch` wraps the printer's session factory, so every session the worker opens
(after each reconnect too) gets the log while it is on; switching applies to the session
already open at once. The worker itself knows nothing of it.
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Callable

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict

from host.daemon.errors import NotFound

router = APIRouter()  # mounted under /api/v1


class SerialLogSwitch:
    def __init__(self, path: Path, enabled: bool, factory: Callable[..., Any]) -> None:
        self.path = path
        self.enabled = enabled
        self._factory = factory
        self._session: Any = None
        self._log: Any = None
        self._lock = threading.Lock()

    def open_session(self, *args: Any, **kwargs: Any) -> Any:
        """The session factory the worker calls: the real one's session, logged if on."""
        session = self._factory(*args, **kwargs)
        with self._lock:
            self._session = session
            if self.enabled:
                self._attach(session)
        return session

    def set(self, enabled: bool) -> None:
        with self._lock:
            self.enabled = enabled
            if enabled:
                self._attach(self._session)
            else:
                self._detach()

    def status(self) -> dict[str, Any]:
        log = self._log
        return {"enabled": self.enabled, "path": str(self.path),
                "lines": log.lines if log is not None else 0,
                "error": log.error if log is not None else None}

    def _attach(self, session: Any) -> None:
        from drivers.serial_log import rotating

        if self._log is None or self._log.error:
            self._log = rotating(self.path)
        if session is not None and hasattr(session, "serial_log"):
            session.serial_log = self._log

    def _detach(self) -> None:
        if self._session is not None and hasattr(self._session, "serial_log"):
            self._session.serial_log = None
        if self._log is not None:
            self._log.close()
            self._log = None

    def flush(self) -> None:
        log = self._log
        if log is not None:
            log.flush()

    def close(self) -> None:
        with self._lock:
            self._detach()


def switches_for(settings: Any, state_dir: Path, factory: Callable[..., Any]
                 ) -> dict[str, SerialLogSwitch]:
    return {p.name: SerialLogSwitch(state_dir / "printers" / p.name / "serial.log",
                                    p.serial_log, factory) for p in settings.printers}


class SerialLogState(BaseModel):
    model_config = ConfigDict(extra="forbid")
    enabled: bool


def _switch(request: Request, name: str) -> SerialLogSwitch:
    station = request.app.state.station
    worker = station.worker(name)  # NotFound for an unknown printer
    return station.serial_logs[worker.name]


@router.put("/printers/{name}/serial-log")
def set_serial_log(request: Request, name: str, body: SerialLogState) -> dict:
    switch = _switch(request, name)
    switch.set(body.enabled)
    return switch.status()


@router.get("/printers/{name}/serial-log")
def get_serial_log(request: Request, name: str) -> FileResponse:
    switch = _switch(request, name)
    if not switch.path.is_file():
        raise NotFound(f"printer '{name}' has no serial log (PUT {{\"enabled\": true}} to "
                       "start one)")
    switch.flush()
    return FileResponse(switch.path, media_type="text/plain; charset=utf-8")
