"""adahost's own REST API, under /api/v1/.

    GET    /printers                   every printer: state, job, temperatures
    GET    /printers/{name}?history=N  one printer with its last N temperature readings
    POST   /printers/{name}/commands   {"commands": ["M105", ...]} sent between job lines
    POST   /printers/{name}/reconnect  leave the error state / retry a port now
    POST   /printers/{name}/clear      the bed is clear: the next queued job may start
    GET    /jobs?printer=&state=&limit=
    POST   /jobs?printer=&filename=&preset=&set=k=v   body: the STL or G-code itself
                                       (printer=any&profile=P: the first free printer with P)
    GET    /jobs/{id}
    POST   /jobs/{id}/cancel | pause | resume
    DELETE /jobs/{id}
    GET    /events                     server-sent events: printer, job, progress, temperature

The upload is the raw request body (curl --data-binary @part.stl), so the file streams to
disk as it arrives and the CLI needs no multipart encoder.

Handlers that answer from memory (status, temperatures, the job in progress) are `async def`
and run on the event loop without a threadpool hop; those that touch SQLite or the upload
folder are plain `def`, which FastAPI runs in its threadpool, off the loop.
"""
from __future__ import annotations

import asyncio
from typing import Annotated

import anyio

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from host.daemon.errors import BadRequest, Conflict, Unavailable
from host.daemon.events import BATCH_S, HubFull, sse_frame
from host.daemon.station import Station
from host.daemon.store import STATES
from host.daemon.uploads import kind_of, store_stream, unique_path, upload_path

router = APIRouter()
KEEPALIVE_S = 15.0


def station_of(request: Request) -> Station:
    return request.app.state.station


class Commands(BaseModel):
    model_config = ConfigDict(extra="forbid")
    commands: list[Annotated[str, Field(min_length=1, max_length=200)]] = Field(min_length=1)


@router.get("/printers")
async def printers(request: Request) -> list[dict]:
    station = station_of(request)
    return [station.printer_status(name, history=0) for name in station.workers]


@router.get("/printers/{name}")
async def printer(request: Request, name: str, history: Annotated[int, Query(ge=0, le=1000)] = 60):
    return station_of(request).printer_status(name, history=history)


@router.post("/printers/{name}/commands", status_code=204)
def commands(request: Request, name: str, body: Commands) -> Response:
    if any("\n" in c or "\r" in c for c in body.commands):
        raise BadRequest("one command per list entry; no line breaks inside a command")
    if not station_of(request).worker(name).send_commands(body.commands):
        raise Conflict(f"printer '{name}' is not connected")
    return Response(status_code=204)


@router.post("/printers/{name}/reconnect", status_code=202)
def reconnect(request: Request, name: str) -> dict:
    worker = station_of(request).worker(name)
    worker.request_reconnect()
    return {"printer": worker.name, "state": worker.link}


@router.post("/printers/{name}/clear")
def clear(request: Request, name: str) -> dict:
    """The part is off the bed: the printer may start its next queued job."""
    station = station_of(request)
    worker = station.worker(name)
    station.clear_bed(worker.name)
    return {"printer": worker.name, "bed_clear": True}


@router.get("/jobs")
def jobs(request: Request, printer: str | None = None, state: str | None = None,
         limit: Annotated[int, Query(ge=1, le=1000)] = 100) -> list[dict]:
    station = station_of(request)
    if printer is not None:
        station.worker(printer)
    states = set(state.split(",")) if state else None
    if states and not states <= set(STATES):
        raise BadRequest(f"state must be among {', '.join(STATES)}")
    return [j.as_dict() for j in station.store.list(printer, states, limit)]


@router.post("/jobs", status_code=201)
async def submit(request: Request, response: Response,
                 filename: Annotated[str, Query(min_length=1, max_length=255)],
                 printer: str | None = None, preset: str | None = None,
                 profile: str | None = None,
                 overrides: Annotated[list[str] | None, Query(alias="set")] = None) -> dict:
    station = station_of(request)
    anywhere = printer in ("*", "any")  # the first free printer with the profile
    worker = None if anywhere else station.worker(printer)
    kind_of(filename)  # 415 before a byte is stored
    target = unique_path(upload_path(station.upload_dir, filename))
    try:
        size = await store_stream(request.stream(), target)
    except BaseException:
        target.unlink(missing_ok=True)  # the reserved name, when the body was refused
        raise
    if size == 0:
        target.unlink(missing_ok=True)
        raise BadRequest("the request body (the file) is empty")
    try:
        job = await asyncio.to_thread(station.submit, "*" if worker is None else worker.name,
                                      target, target.name, preset, overrides, False, profile)
    except Exception:
        target.unlink(missing_ok=True)
        raise
    response.headers["Location"] = f"/api/v1/jobs/{job.id}"
    return job.as_dict()


@router.get("/jobs/{job_id}")
def job(request: Request, job_id: int) -> dict:
    return station_of(request).job(job_id).as_dict()


@router.post("/jobs/{job_id}/cancel")
def cancel(request: Request, job_id: int) -> dict:
    return station_of(request).cancel(job_id).as_dict()


@router.post("/jobs/{job_id}/pause")
def pause(request: Request, job_id: int) -> dict:
    return station_of(request).pause(job_id).as_dict()


@router.post("/jobs/{job_id}/resume")
def resume(request: Request, job_id: int) -> dict:
    return station_of(request).resume(job_id).as_dict()


@router.delete("/jobs/{job_id}", status_code=204)
def delete(request: Request, job_id: int) -> Response:
    station_of(request).delete(job_id)
    return Response(status_code=204)


class _EventStream(StreamingResponse):
    """Ends as soon as the client goes (Starlette on ASGI 2.4 notices only at the next write,
    up to a keepalive later, and the slot would stay taken until then), and removes its
    subscriber however it ends, even if the body never started."""

    def __init__(self, content, remove, **kwargs):
        super().__init__(content, **kwargs)
        self._remove = remove

    async def __call__(self, scope, receive, send) -> None:
        try:
            async with anyio.create_task_group() as group:
                async def watch() -> None:
                    while (await receive())["type"] != "http.disconnect":
                        pass
                    group.cancel_scope.cancel()

                group.start_soon(watch)
                await super().__call__(scope, receive, send)
                group.cancel_scope.cancel()
        finally:
            self._remove()


@router.get("/events")
async def events(request: Request) -> StreamingResponse:
    station = station_of(request)
    snapshot = [station.printer_status(name, history=0) for name in station.workers]
    try:
        subscription, remove = station.hub.add_subscriber()
    except HubFull as exc:
        raise Unavailable(f"{exc}; close one or raise server.max_event_clients") from None

    async def stream():
        yield sse_frame({"type": "hello", "printers": snapshot})
        while True:
            events = await subscription.batch(KEEPALIVE_S)
            if not events:
                yield ": keepalive\n\n"  # proxies drop connections that stay silent
                continue
            yield "".join(sse_frame(event) for event in events)
            await asyncio.sleep(BATCH_S)  # what comes meanwhile goes in the next write

    return _EventStream(stream(), remove, media_type="text/event-stream",
                        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
