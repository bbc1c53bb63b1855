"""What the dashboard needs beyond the job API, under /api/v1/.

    GET  ui/options                     printers and profiles, presets, strategies, supports
    POST ui/uploads?filename=           body: the STL or G-code; stored once, estimated, printed
    POST ui/uploads/{name}/estimate     {"printer", "preset", "overrides"}: time, filament, cost
    GET  ui/uploads/{name}/plot.svg     the layer-thickness plot of the last estimate
    POST ui/uploads/{name}/print        {"printer", "preset", "overrides"}: queue it as a job
    GET  ui/history?limit=N             finished jobs, newest first, with duration and filament
    POST jobs/{id}/again                queue the same file with the same options again
    POST jobs/{id}/move                 {"printer"}: a queued job to another printer's queue
    PUT  printers/{name}/queue          {"jobs": [ids]}: the printer's queue in this order
    GET  printers/{name}/queue          the queued jobs in the order they will print
    GET  jobs/{id}/layers               layer count, numbers, top Z and XY bounds of its G-code
    GET  jobs/{id}/layers/{index}       that layer's toolpaths (see layer_view)

The upload is stored once, so trying another preset re-estimates without sending the file
again, and "print" queues the stored file; one left unused for a day is removed at a later
upload (ui_uploads). The estimate and its plot run in a child process (estimate_job). SQLite
and file work stay in plain `def` handlers (threadpool).
"""
from __future__ import annotations

import asyncio
import functools
import re
import shutil
import typing
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from host.daemon.errors import BadRequest, Conflict, NotFound
from host.daemon.estimate_job import estimate_in_subprocess
from host.daemon.store import FINISHED
from host.daemon.ui_uploads import plot_path, sweep, ui_upload_path, used
from host.daemon.uploads import clean_filename, kind_of, store_stream, unique_path, upload_path

router = APIRouter()
# what slicers write about filament: Cura and adahost in the header, PrusaSlicer at the end
_FILAMENT_M = re.compile(rb"^;Filament used: *([0-9.]+) *m", re.M)
_FILAMENT_MM = re.compile(rb"^; filament used \[mm\] = *([0-9.]+)", re.M)
SCAN_BYTES = 16384


class SliceChoice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    printer: str | None = None
    preset: str | None = None
    overrides: list[Annotated[str, Field(min_length=3, max_length=2000)]] = Field(
        default_factory=list, max_length=50)


class QueueOrder(BaseModel):
    model_config = ConfigDict(extra="forbid")
    jobs: list[int]


class MoveTo(BaseModel):
    model_config = ConfigDict(extra="forbid")
    printer: str


def _station(request: Request):
    return request.app.state.station


@router.get("/ui/options")
def options(request: Request) -> dict:
    from host.config import available
    from host.slice_options import ADAPTIVE_STRATEGIES
    from slicer.settings import SliceSettings

    station = _station(request)
    support = SliceSettings.model_fields.get("support")  # added by the supports work
    return {
        "printers": [{"name": w.name, "profile": w.profile.id, "profile_name": w.profile.name,
                      "preset": w.settings.preset} for w in station.workers.values()],
        "presets": available("presets"),
        "strategies": ["uniform", *ADAPTIVE_STRATEGIES],
        "supports": list(typing.get_args(support.annotation)) if support else [],
        "support_default": support.default if support else None,
    }


def _upload(request: Request, name: str) -> Path:
    station = _station(request)
    path = ui_upload_path(station.upload_dir, clean_filename(name))
    if not path.is_file():
        raise NotFound(f"no upload named '{name}'")
    used(path)
    return path


@router.post("/ui/uploads", status_code=201)
async def upload(request: Request,
                 filename: Annotated[str, Query(min_length=1, max_length=255)]) -> dict:
    station = _station(request)
    kind = kind_of(filename)
    await asyncio.to_thread(sweep, station.upload_dir, station.state_dir, station.store)
    target = unique_path(ui_upload_path(station.upload_dir, filename))
    try:
        size = await store_stream(request.stream(), target)
    except BaseException:
        target.unlink(missing_ok=True)
        raise
    if size == 0:
        target.unlink(missing_ok=True)
        raise BadRequest("the file is empty")
    return {"upload": target.name, "kind": kind, "size": size}


@functools.lru_cache(maxsize=256)
def _filament_m(gcode: str, mtime: float) -> float | None:
    """Metres of filament the G-code says it uses (its head and tail only, never the body)."""
    with open(gcode, "rb") as fh:
        head = fh.read(SCAN_BYTES)
        fh.seek(0, 2)
        fh.seek(max(0, fh.tell() - SCAN_BYTES))
        tail = fh.read()
    if m := _FILAMENT_M.search(head):
        return float(m.group(1))
    if m := _FILAMENT_MM.search(tail):
        return float(m.group(1)) / 1000.0
    return None


def _history_entry(job) -> dict:
    entry = job.as_dict()
    entry["duration_s"] = (job.finished - job.started) if job.started and job.finished else None
    gcode = job.gcode_path if job.kind == "stl" else job.source_path
    entry["filament_m"] = None
    if gcode:
        try:
            entry["filament_m"] = _filament_m(gcode, Path(gcode).stat().st_mtime)
        except OSError:  # the G-code was deleted with its job's files
            pass
    return entry


@router.get("/ui/history")
def history(request: Request, limit: Annotated[int, Query(ge=1, le=500)] = 30) -> list[dict]:
    station = _station(request)
    return [_history_entry(j) for j in station.store.list(None, FINISHED, limit)]


def _choice(request: Request, body: SliceChoice):
    worker = _station(request).worker(body.printer)
    return worker, body.preset or worker.settings.preset


@router.post("/ui/uploads/{name}/estimate")
def estimate(request: Request, name: str, body: SliceChoice) -> dict:
    source = _upload(request, name)
    worker, preset = _choice(request, body)
    kind = kind_of(source.name)
    plot = None
    if kind == "stl":
        plot = plot_path(_station(request).state_dir, source)
        plot.parent.mkdir(exist_ok=True)
    result = estimate_in_subprocess(source, kind, worker.profile.id, preset, body.overrides,
                                    plot)
    result.update(upload=source.name, printer=worker.name, profile=worker.profile.id,
                  preset=preset)
    if result.get("plot"):
        result["plot"] = f"/api/v1/ui/uploads/{source.name}/plot.svg"
    return result


@router.get("/ui/uploads/{name}/plot.svg")
def plot(request: Request, name: str) -> FileResponse:
    source = _upload(request, name)
    path = plot_path(_station(request).state_dir, source)
    if not path.is_file():
        raise NotFound(f"no plot for '{name}' yet; estimate it first")
    return FileResponse(path, media_type="image/svg+xml", headers={"Cache-Control": "no-store"})


@router.post("/ui/uploads/{name}/print", status_code=201)
def print_upload(request: Request, response: Response, name: str, body: SliceChoice) -> dict:
    source = _upload(request, name)
    worker, _ = _choice(request, body)
    if kind_of(source.name) == "gcode" and (body.preset or body.overrides):
        body = SliceChoice(printer=body.printer)  # a G-code file has nothing to slice
    job = _station(request).submit(worker.name, source, source.name, body.preset,
                                   body.overrides)
    response.headers["Location"] = f"/api/v1/jobs/{job.id}"
    return job.as_dict()


@router.post("/jobs/{job_id}/again", status_code=201)
def again(request: Request, response: Response, job_id: int) -> dict:
    station = _station(request)
    old = station.job(job_id)
    source = Path(old.source_path)
    if not source.is_file():
        raise Conflict(f"the file of job {job_id} ({old.name}) is no longer stored")
    if not source.resolve().is_relative_to(station.upload_dir.resolve()):
        # a job from before uploads were kept in the folder: copy it in, as submit expects
        copy = unique_path(upload_path(station.upload_dir, old.name))
        shutil.copyfile(source, copy)
        source = copy
    options = old.options or {}
    job = station.submit(old.printer, source, old.name, options.get("preset"),
                         options.get("overrides"), profile=old.profile)
    response.headers["Location"] = f"/api/v1/jobs/{job.id}"
    return job.as_dict()


@router.post("/jobs/{job_id}/move")
def move(request: Request, job_id: int, body: MoveTo) -> dict:
    return _station(request).reassign(job_id, body.printer).as_dict()


@router.get("/printers/{name}/queue")
def queue(request: Request, name: str) -> list[dict]:
    station = _station(request)
    return [j.as_dict() for j in station.store.queue(station.worker(name).name)]


@router.put("/printers/{name}/queue")
def reorder(request: Request, name: str, body: QueueOrder) -> list[dict]:
    return [j.as_dict() for j in _station(request).reorder(name, body.jobs)]


def _job_gcode(request: Request, job_id: int) -> Path:
    job = _station(request).job(job_id)
    path = job.gcode_path if job.kind == "stl" else job.source_path
    if not path:
        raise Conflict(f"job {job_id} is {job.state}; it has no G-code yet")
    return Path(path)


@router.get("/jobs/{job_id}/layers")
def layers(request: Request, job_id: int) -> dict:
    from host.daemon.layer_view import layer_summary

    moves = request.app.state.layer_cache.get(_job_gcode(request, job_id))
    return {"job": job_id, **layer_summary(moves)}


@router.get("/jobs/{job_id}/layers/{index}")
def layer(request: Request, job_id: int, index: int) -> dict:
    from host.daemon.layer_view import layer_paths

    moves = request.app.state.layer_cache.get(_job_gcode(request, job_id))
    return {"job": job_id, **layer_paths(moves, index)}
