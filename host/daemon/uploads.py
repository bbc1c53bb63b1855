"""Uploaded files: names that cannot leave the upload folder, and writes that never half-exist.

A client's file name is reduced to its last component (clients have sent full Windows paths)
and to a conservative character set; a folder (OctoPrint's `path` field) may not contain
`..`. The final path is checked to lie inside the upload folder whatever the inputs were.
"""
from __future__ import annotations

import re
import shutil
from collections.abc import AsyncIterator
from pathlib import Path, PurePosixPath
from typing import BinaryIO

from host.daemon.errors import BadRequest, UnsupportedFile

KINDS = {".stl": "stl", ".gcode": "gcode", ".gco": "gcode", ".g": "gcode"}
_UNSAFE = re.compile(r"[^A-Za-z0-9._+\- ]+")


def clean_component(name: str) -> str:
    name = _UNSAFE.sub("_", name.strip()).strip(" .")
    return name[:120]


def clean_filename(filename: str) -> str:
    """The last component of what the client sent, in safe characters; BadRequest if nothing."""
    last = filename.replace("\\", "/").rsplit("/", 1)[-1]
    name = clean_component(last)
    if not name or name.startswith("."):
        raise BadRequest(f"file name '{filename}' has no usable name")
    return name


def kind_of(name: str) -> str:
    suffix = PurePosixPath(name.lower()).suffix
    if suffix not in KINDS:
        raise UnsupportedFile(f"'{name}' is neither G-code (.gcode, .gco, .g) nor STL (.stl)")
    return KINDS[suffix]


def upload_path(upload_dir: Path, filename: str, folder: str = "") -> Path:
    """Where an upload named `filename` in `folder` is stored; always inside upload_dir."""
    parts = [p for p in folder.replace("\\", "/").split("/") if p not in ("", ".")]
    if any(p == ".." for p in parts):
        raise BadRequest(f"path '{folder}' leaves the upload folder")
    parts = [clean_component(p) for p in parts]
    if any(not p for p in parts):
        raise BadRequest(f"path '{folder}' has an unusable folder name")
    root = upload_dir.resolve()
    target = root.joinpath(*parts, clean_filename(filename)).resolve()
    if not target.is_relative_to(root):  # symlinks planted in the folder, or anything missed
        raise BadRequest(f"'{filename}' would be stored outside the upload folder")
    return target


def unique_path(path: Path) -> Path:
    """`path`, or `name-2.ext`, `name-3.ext`... the first free one, created empty (O_EXCL) so
    two uploads of the same name at once cannot both get it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    candidate, n = path, 1
    while True:
        try:
            candidate.open("x").close()
            return candidate
        except FileExistsError:
            n += 1
            candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")


def store_file(source: BinaryIO, target: Path) -> int:
    """Copy an uploaded file into place; returns its size."""
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    with partial.open("wb") as out:
        shutil.copyfileobj(source, out, 1 << 16)
    partial.replace(target)
    return target.stat().st_size


async def store_stream(chunks: AsyncIterator[bytes], target: Path) -> int:
    """Write a request body into place as it arrives; returns its size."""
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    try:
        with partial.open("wb") as out:
            async for chunk in chunks:
                out.write(chunk)
        partial.replace(target)
    finally:
        partial.unlink(missing_ok=True)
    return target.stat().st_size
