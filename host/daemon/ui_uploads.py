"""The dashboard's uploads: stored once for its estimates and prints, removed when unused.

The upload form stores a file, estimates it (perhaps several times, with other choices) and
may print it. These files live in a folder of their own inside the upload folder (UI_FOLDER),
so they can be told from files sent by OctoPrint clients and the job API, which are kept as
OctoPrint keeps them. An upload that no job uses is removed, with its plot, once nobody has
estimated or printed it for UNUSED_TTL_S; a file a job was made from is that job's file from
then on (the history's "print again" reads it) and stays like any job's. The sweep runs when
the next upload arrives, so it needs no timer: a station nobody uploads to keeps at most
what the last day brought.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from host.daemon.uploads import upload_path

UI_FOLDER = "dashboard"
PLOT_DIR = "previews"  # in the state folder: the plot of an upload's last estimate
UNUSED_TTL_S = 24 * 3600.0


def ui_upload_path(upload_dir: Path, name: str) -> Path:
    return upload_path(upload_dir, name, UI_FOLDER)


def plot_path(state_dir: Path, upload: Path) -> Path:
    return state_dir / PLOT_DIR / f"{upload.name}.svg"


def used(upload: Path) -> None:
    """An estimate or a print used it: its unused time starts again."""
    try:
        os.utime(upload)
    except OSError:  # removed meanwhile: the caller answers for the missing file
        pass


def sweep(upload_dir: Path, state_dir: Path, store, ttl_s: float = UNUSED_TTL_S,
          now: float | None = None) -> list[Path]:
    """Remove the uploads (and their plots) left unused for `ttl_s` that no job was made
    from; returns what went. Half-written files (.partial) older than that go too."""
    folder = upload_dir.resolve() / UI_FOLDER
    if not folder.is_dir():
        return []
    now = time.time() if now is None else now
    removed = []
    for path in folder.iterdir():
        try:
            if not path.is_file() or now - path.stat().st_mtime < ttl_s:
                continue
        except OSError:
            continue
        if store.uses_source(path, finished_too=True):
            continue
        path.unlink(missing_ok=True)
        plot_path(state_dir, path).unlink(missing_ok=True)
        removed.append(path)
    return removed
