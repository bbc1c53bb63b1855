"""A print job from the command line: G-code from a part (sliced first when it is an STL),
streamed from its file, and how the outcome reads to the user.

The G-code is always a file streamed line by line; a 100 MB job is never held in memory.
"""
from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from host import exitcodes

_CHUNK = 1 << 20

EXIT_CODES = {"done": exitcodes.OK, "cancelled": exitcodes.CANCELLED,
              "printer_error": exitcodes.PRINTER_ERROR, "reset": exitcodes.PRINTER_ERROR,
              "connection_lost": exitcodes.CONNECTION_LOST}


@dataclass
class GcodeFile:
    path: Path
    lines: int
    temporary: bool  # sliced for this print only; removed afterwards

    def remove_if_temporary(self) -> None:
        if self.temporary:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass


def count_lines(path: Path) -> int:
    """Lines in a text file, counted in 1 MB chunks (the last line may lack its newline)."""
    count, last = 0, b"\n"
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            count += chunk.count(b"\n")
            last = chunk[-1:]
    return count + (last != b"\n")


def file_lines(path: Path) -> Iterator[str]:
    """A G-code job's lines as the CLI and the daemon both stream them: read as they are
    needed, split at "\n" only (as count_lines counts them, so line N is the file's line N),
    the line ending stripped, UTF-8 with anything undecodable replaced (comments may be in any
    language; what reaches the printer is ASCII either way)."""
    with path.open("rb") as fh:
        for raw in fh:
            yield raw.rstrip(b"\r\n").decode("utf-8", "replace")


class SliceStage:
    """The stage slicing is in (slice_file's progress callback), to say where an interrupt hit."""

    def __init__(self, then=None) -> None:
        self.name = "load"
        self._then = then

    def __call__(self, name: str, fraction: float) -> None:
        self.name = name
        if self._then is not None:
            self._then(name, fraction)


def interrupted_while_slicing(stl: Path, stage: str, after: str) -> "BaseException":
    from host.errors import Interrupted

    return Interrupted(f"interrupted while slicing {stl.name} (at the {stage} stage); {after}")


def load_part(stl: Path):
    """The STL's mesh (MeshError, one line naming the file, when it is broken)."""
    from slicer.mesh import load_stl

    return load_stl(stl)


def sliced_gcode(stl: Path, settings, machine, keep: Path | None = None,
                 progress=None, jobs: int | None = None, mesh=None) -> GcodeFile:
    """Slice `stl` (or its already loaded `mesh`) into `keep` (or a temporary file next to the
    system's temp files)."""
    from host.files import write_gcode_file
    from slicer.pipeline import slice_file, slice_mesh

    if mesh is None:
        result = slice_file(stl, settings, machine, progress=progress, jobs=jobs)
    else:
        result = slice_mesh(mesh, settings, machine, progress=progress, jobs=jobs,
                            source=stl.name)
    for warning in result.warnings:  # what will not print, said before the print starts
        print(f"adahost: warning: {warning}", file=sys.stderr)
    from host.slice_options import budget_notes

    for note in budget_notes(settings, len(result.layers)):
        print(f"adahost: note: {note}", file=sys.stderr)
    if keep is not None:
        out, temporary = keep, False
    else:
        fd, name = tempfile.mkstemp(prefix=f"{stl.stem}-", suffix=".gcode")
        os.close(fd)
        out, temporary = Path(name), True
    try:
        lines = write_gcode_file(result, out, temporary=temporary)
    except BaseException:
        if temporary:
            out.unlink(missing_ok=True)
        raise
    return GcodeFile(out, lines, temporary)


def layer_text(layer: int | None, layer_count: int | None) -> str:
    """`layer 12 of 80`, counted from 1 (the G-code's `;LAYER:` comments count from 0)."""
    if layer is None:
        return ""
    return f"layer {layer + 1}" + (f" of {layer_count}" if layer_count else "")


def where(outcome, layer: int | None, layer_count: int | None) -> str:
    """`line 1234 (layer 12 of 80)`: where a job stopped."""
    text = f"line {outcome.last_confirmed_line:,}"
    if layer is not None:
        text += f" ({layer_text(layer, layer_count)})"
    elif layer_count:
        text += f" (before layer 1 of {layer_count})"  # still in the start G-code
    return text


def outcome_message(outcome, layer: int | None, layer_count: int | None) -> str:
    """One line for the user saying how the job ended."""
    spot = where(outcome, layer, layer_count)
    if outcome.state == "done":
        return f"done: {outcome.last_confirmed_line:,} lines in {hms(outcome.elapsed_s)}" + (
            f", {outcome.resends} resent on request" if outcome.resends else "")
    if outcome.state == "cancelled":
        return (f"cancelled at {spot}: {outcome.reason}; the lines in the printer's buffer "
                "finished, then heaters and motors were turned off")
    if outcome.state == "reset":
        return f"stopped at {spot}: {outcome.reason}"
    if outcome.state == "printer_error":
        return f"stopped at {spot}: {outcome.reason}"
    return f"connection lost at {spot}: {outcome.reason}"


def hms(seconds: float | None) -> str:
    if seconds is None:
        return "--"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"
