"""The FastAPI application: both APIs behind the API key, and errors as one-line JSON.

FastAPI on uvicorn because it validates requests from typed signatures with pydantic (which
the project already uses for its config), streams server-sent events with a plain
StreamingResponse, and is well kept. (Its own `max_body_size` answers 413 in plain text,
which OctoPrint clients cannot read, hence the small BodyLimit below.) Every refusal is a 4xx with `{"error": "..."}` - the shape OctoPrint
clients read - and nothing the client sends can make the server answer with a traceback.
"""
from __future__ import annotations

import logging

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from host.daemon import api_control, api_ui, api_v1, dashboard, octoprint, serial_logs
from host.daemon.auth import presented_key, require_key
from host.daemon.errors import StationError
from host.daemon.station import Station
from host.errors import HostError

log = logging.getLogger("adahost.daemon")


def _error(status: int, message: str, **extra) -> JSONResponse:
    return JSONResponse({"error": message, **extra}, status_code=status)


def _describe_validation(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "request"
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "malformed request"


class BodyLimit:
    """413 as JSON: at once for a declared Content-Length over the limit (what slicers send),
    or as soon as a chunked body grows past it (raised inside the body read, so the route's
    exception handling answers and a half-written upload is removed)."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.limit:
            response = _error(413, self._message())
            return await response(scope, receive, send)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                raise HTTPException(413, self._message())
            return message

        await self.app(scope, counted, send)

    def _message(self) -> str:
        return f"upload larger than the limit of {self.limit / (1024 * 1024):g} MB"


def create_app(station: Station, api_key: str, max_upload_bytes: int) -> FastAPI:
    trusted = station.settings.server.trusted_networks
    app = FastAPI(title="adahost", version=octoprint.ADAHOST_VERSION, docs_url=None,
                  redoc_url=None, openapi_url=None,
                  dependencies=[Depends(require_key(api_key, trusted))])
    app.state.station = station
    from host.daemon.octoprint_auth import Sessions
    from host.daemon.octoprint_push import PushHub
    from host.daemon.octoprint_socket import PushSockets

    app.state.sessions = Sessions()
    app.state.push = PushHub(station, app.state.sessions, station.settings.server.max_push_clients)

    @app.exception_handler(StationError)
    async def _station_error(request: Request, exc: StationError) -> JSONResponse:
        _log_refusal(request, exc.status, str(exc))
        return _error(exc.status, str(exc))

    @app.exception_handler(HostError)
    async def _host_error(request: Request, exc: HostError) -> JSONResponse:
        _log_refusal(request, exc.http_status, str(exc))
        return _error(exc.http_status, str(exc))

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> JSONResponse:
        _log_refusal(request, exc.status_code, str(exc.detail))
        return JSONResponse({"error": str(exc.detail)}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(400, _describe_validation(exc))

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception) -> JSONResponse:
        log.exception("internal error answering %s %s", request.method, request.url.path)
        return _error(500, f"internal error: {type(exc).__name__}")

    app.add_middleware(BodyLimit, limit=max_upload_bytes)
    app.add_middleware(PushSockets, push=app.state.push)
    app.include_router(api_v1.router, prefix="/api/v1")
    app.include_router(api_ui.router, prefix="/api/v1")
    app.include_router(api_control.router, prefix="/api/v1")
    app.include_router(serial_logs.router, prefix="/api/v1")
    app.include_router(octoprint.router, prefix="/api")
    app.include_router(octoprint.downloads)
    # one OctoPrint instance per printer, for slicers set up with one host per printer
    app.include_router(octoprint.router, prefix="/printers/{printer}/api")
    app.include_router(octoprint.downloads, prefix="/printers/{printer}")
    dashboard.install(app, api_key, trusted)  # the browser page at /
    return app


def _log_refusal(request: Request, status: int, message: str) -> None:
    """One journald line per refused request (a 404 for an unknown path is not worth one)."""
    if status == 404 and "no " not in message:
        return
    who = "with a key" if presented_key(request) else "without a key"
    client = request.client.host if request.client else "?"
    log.info("refused %s %s from %s (%s): %d %s", request.method, request.url.path, client,
             who, status, message)
