"""The OctoPrint compatibility layer: the part of OctoPrint's API that slicers, farm managers
and phone apps use, answered field for field as docs.octoprint.org describes it.

Mounted at /api (the default printer, the first configured) and at /printers/{name}/api (one
"OctoPrint host" per printer); the push socket at /sockjs and /printers/{name}/sockjs. By
concern:

    octoprint_auth      version, server, settings (GET, POST appearance), login (passive, with
                        the API key), logout, currentuser, system/commands, printerprofiles,
                        connection (GET, POST connect/disconnect/fake_ack)
    octoprint_files     files (list, upload with select/print -> 201, queued when busy),
                        one file, select/unselect, delete, downloads (as an attachment)
    octoprint_printer   job (GET, POST start/cancel/restart/pause), printer (state, temps,
                        history), printer/command, printhead (jog/home/feedrate), tool
                        (target/offset/extrude/select/flowrate), bed (target/offset),
                        bed/clear (adahost's own: the next job may start)
    octoprint_push      the push socket's frames (connected, history, current, event,
                        reauthRequired); octoprint_socket its transports
    octoprint_state     the state text and flags, job and progress every answer shares

Everything else (SD card, timelapse, slicing via OctoPrint's slicer, user admin, plugins) is
absent and answers 404. An STL uploaded here is sliced by adahost with the printer's preset.

Handlers that answer from memory (status, temperatures, the job in progress) are `async def`
and run on the event loop without a threadpool hop; those that touch SQLite or the upload
folder are plain `def`, which FastAPI runs in its threadpool, off the loop.
"""
from __future__ import annotations

from fastapi import APIRouter

from host.daemon import octoprint_auth, octoprint_files, octoprint_printer
from host.daemon.octoprint_state import ADAHOST_VERSION, OCTOPRINT_VERSION

__all__ = ["ADAHOST_VERSION", "OCTOPRINT_VERSION", "router", "downloads"]
router = APIRouter()
router.include_router(octoprint_auth.router)
router.include_router(octoprint_files.router)
router.include_router(octoprint_printer.router)
downloads = octoprint_files.downloads
