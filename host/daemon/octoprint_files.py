"""OctoPrint's file API: uploads (what slicers send), the listing, select/print, downloads.

An upload with print=true to a busy printer is stored and queued behind the running job (201,
`"queued": true` and the job's id in the answer), not refused: a farm's queue is the station's
queue. Uploads are published on the hub for the push socket's Upload and FileAdded events.
"""
from __future__ import annotations

import asyncio
import shutil
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Request, Response, UploadFile
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict

from host.daemon.errors import BadRequest, Conflict, NotFound
from host.daemon.octoprint_state import operational, printer_of, root_of, station_of, truthy
from host.daemon.uploads import KINDS, kind_of, store_file, upload_path

router = APIRouter()
downloads = APIRouter()


def _file_entry(request: Request, path: Path) -> dict[str, Any]:
    station = station_of(request)
    rel = path.relative_to(station.upload_dir.resolve()).as_posix()
    kind = KINDS.get(path.suffix.lower(), "gcode")
    stat = path.stat()
    root = root_of(request)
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
    target = upload_path(station_of(request).upload_dir, Path(path).name, str(Path(path).parent))
    if not target.is_file():
        raise NotFound(f"no file '{path}'")
    return target

def _listing(request: Request) -> dict:
    station = station_of(request)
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
    station, w = station_of(request), printer_of(request)
    if location != "local":
        raise NotFound(f"location '{location}' does not exist here (only 'local')")
    if file is None:
        if foldername:
            folder = upload_path(station.upload_dir, "x", f"{path}/{foldername}").parent
            folder.mkdir(parents=True, exist_ok=True)
            rel = folder.relative_to(station.upload_dir.resolve()).as_posix()
            response.headers["Location"] = f"{root_of(request)}/api/files/local/{rel}"
            return {"folder": {"name": folder.name, "path": rel, "origin": "local"},
                    "done": True}
        raise BadRequest("no 'file' (or 'foldername') field in the upload")
    if not file.filename:
        raise BadRequest("the 'file' field has no file name")
    kind_of(file.filename)  # 415 for anything but G-code and STL
    target = upload_path(station.upload_dir, file.filename, path)
    want_print = truthy(print_)
    want_select = want_print or truthy(select)
    if await asyncio.to_thread(station.store.uses_source, target):
        raise Conflict(f"'{target.name}' belongs to a job that has not finished")
    await asyncio.to_thread(store_file, file.file, target)
    entry = _file_entry(request, target)
    station.hub.publish("file", printer=w.name, name=target.name, path=entry["path"],
                        file_type=entry["typePath"], select=want_select, print=want_print)
    answer: dict[str, Any] = {"files": {"local": entry}, "done": True}
    effective_print = effective_select = False
    if want_select and operational(w):
        if want_print:
            try:
                job = await asyncio.to_thread(station.submit, w.name, target, target.name,
                                              only_if_idle=True)
                effective_print = effective_select = True
                station.select(w.name, target)
            except Conflict:  # busy, or the bed is not cleared yet: queued behind, as farms do
                job = await asyncio.to_thread(station.submit, w.name, target, target.name)
                answer["queued"] = True
            answer["job"] = job.id
        else:
            effective_select = True
            station.select(w.name, target)
    response.headers["Location"] = entry["refs"]["resource"]
    return answer | {"effectiveSelect": effective_select, "effectivePrint": effective_print}


@router.get("/files/{location}/{path:path}")
def file_info(request: Request, location: str, path: str) -> dict:
    return _file_entry(request, _existing(request, location, path))


class FileCommand(BaseModel):
    model_config = ConfigDict(extra="allow")
    command: str
    print: bool = False


@router.post("/files/{location}/{path:path}", status_code=204)
def file_command(request: Request, location: str, path: str, body: FileCommand) -> Response:
    station, w = station_of(request), printer_of(request)
    target = _existing(request, location, path)
    if body.command == "select":
        if station.active_job(w.name) is not None:
            raise Conflict(f"printer '{w.name}' is printing")
        if body.print and not operational(w):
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
    station = station_of(request)
    target = _existing(request, location, path)
    if station.store.uses_source(target):
        raise Conflict(f"'{path}' belongs to a job that has not finished")
    target.unlink()
    station.forget_file(target)
    return Response(status_code=204)


@downloads.get("/downloads/files/local/{path:path}")
def download(request: Request, path: str) -> FileResponse:
    target = _existing(request, "local", path)
    # what OctoPrint sends, so a browser or a farm manager saves it under its own name
    return FileResponse(target, filename=target.name, content_disposition_type="attachment")
