"""The files commands take and write: a part checked before any slow work, an output path
checked before slicing, and G-code written whole or not at all.

Each check raises a host.errors type whose one line names the option or file; what only
shows while writing (a full disk) is an FileError that names the file and what is left. The
CLI (host/cli.py) reports them; the daemon can call the same checks.
"""
from __future__ import annotations

from pathlib import Path

from host.errors import BadInput, FileError

GCODE_SUFFIXES = (".gcode", ".gco", ".g", ".nc")


def is_gcode(path: Path) -> bool:
    return path.suffix.lower() in GCODE_SUFFIXES


def check_part(part: Path, gcode_ok: bool = True, any_suffix: bool = False) -> None:
    """BadInput unless `part` is a file we can take (checked before any slow work)."""
    kinds = "an STL or a G-code file" if gcode_ok else "an STL file"
    if part.is_dir():
        raise BadInput(f"{part}: is a directory, not {kinds}")
    if not part.exists():
        raise BadInput(f"{part}: no such file")
    if not (any_suffix or part.suffix.lower() == ".stl" or (gcode_ok and is_gcode(part))):
        raise BadInput(f"{part}: expected {kinds} (.stl" + (", .gcode" if gcode_ok else "") + ")")


def check_submittable(part: Path) -> None:
    """What `submit` checks before uploading: a part file, and for an STL one that loads, so a
    broken mesh is one line and exit 1 here, not a job that fails later on the daemon."""
    check_part(part)
    if part.suffix.lower() == ".stl":
        from slicer.mesh import load_stl

        load_stl(part)


def check_output(out: Path, option: str) -> None:
    """Refuse an output path that cannot take a file, before slicing rather than after."""
    if out.is_dir():
        raise BadInput(f"{option} {out}: is a directory; give a file name")
    if not out.parent.is_dir():
        raise FileError(f"{option} {out}: the folder {out.parent} does not exist")


def write_gcode_file(result, out: Path, progress=None, temporary: bool = False) -> int:
    """The sliced G-code into `out`; its line count. A failed write is the one FileError that
    names `out` and says what is left (`temporary`: a file of our own choosing, so the
    message says how to put it elsewhere).

    A regular file is written whole or not at all (slicer.pipeline.write_gcode's temporary
    file, renamed when complete). A device or pipe (`-o /dev/full`, a fifo) is written
    straight: renaming a file over it would replace the device node itself.
    """
    from slicer.pipeline import write_gcode

    special = out.exists() and not out.is_file()
    try:
        if special:
            return _write_straight(result, out)
        return write_gcode(result, out, progress=progress)
    except OSError as exc:
        left = "" if special else "; no G-code file was left"
        where = (" (a temporary file; --gcode-out PATH puts the G-code elsewhere)"
                 if temporary else "")
        raise FileError(f"{out}: cannot write the G-code: {exc.strerror}{left}{where}") from None


def _write_straight(result, out: Path) -> int:
    lines = 0
    with open(out, "w", encoding="ascii", newline="\n") as fh:
        for block in result.gcode_blocks():
            fh.write(block)
            lines += block.count("\n")
    return lines




def check_plot_path(path: Path, option: str) -> Path:
    """The file a figure goes to, refused before any work when it cannot be one.

    matplotlib takes the format from the suffix and silently appends `.png` to a path without
    one (`--plot /tmp` would write /tmp.png), so a missing suffix gets `.png` here, where the
    command can report the real name; a format matplotlib cannot write is refused, and so is
    a device (writing /dev/full would create /dev/full.png).
    """
    if path.is_dir():
        raise BadInput(f"{option} {path}: is a directory; give a file name such as "
                   f"{path / 'layers.png'}")
    if path.exists() and not path.is_file():
        raise BadInput(f"{option} {path}: not a regular file")
    if not path.suffix:
        path = path.with_suffix(".png")
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix[1:].lower() not in formats:
        raise BadInput(f"{option} {path}: cannot draw a '{path.suffix}' file (use .png, .svg or "
                   ".pdf)")
    check_output(path, option)
    return path


# Marlin's MAX_CMD_SIZE is 96 bytes for the whole line; the host adds "N<line> " and "*<sum>"
MAX_COMMAND_CHARS = 80
_CHUNK = 1 << 20


def checked_gcode_lines(path: Path, machine=None) -> int:
    """The line count of a G-code file to print, refusing (BadInput) what no printer
    can take: an empty file, binary data, a command longer than the firmware reads, or (given
    the profile's `machine`) a heater set above the profile's maximum.

    Read in 1 MB chunks; only the rare long lines are looked at one by one (a comment may be
    long: the host strips it before sending), the heater commands by one regex per chunk.
    """
    count, last, carry = 0, b"\n", b""
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            if b"\0" in chunk:
                raise BadInput(f"{path}: binary data (NUL bytes), not a G-code text file")
            text = carry + chunk
            rows = text.split(b"\n")
            carry = rows.pop()
            for k, row in enumerate(rows):
                _check_command_length(path, count + k + 1, row)
            if machine is not None:
                _check_heaters(path, count, text, machine, len(text) - len(carry))
            count += len(rows)
            last = chunk[-1:]
    if carry:
        _check_command_length(path, count + 1, carry)
        if machine is not None:
            _check_heaters(path, count, carry, machine)
    total = count + (last != b"\n")
    if total == 0:
        raise BadInput(f"{path}: empty G-code file, nothing to print")
    return total


def _check_command_length(path: Path, number: int, row: bytes) -> None:
    if len(row) > MAX_COMMAND_CHARS:
        command = row.split(b";", 1)[0].strip()
        if len(command) > MAX_COMMAND_CHARS:
            raise BadInput(f"{path}: line {number:,} is a command of {len(command)} characters; "
                       f"Marlin reads at most {MAX_COMMAND_CHARS} (96 with the line number "
                       "and checksum)")


def check_gcode_heaters(path: Path, machine, label: str | None = None) -> None:
    """BadInput (naming `label`, default the path) for the first heater command above the
    profile's maxima; the file is read in 1 MB chunks of whole lines."""
    count, carry = 0, b""
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            text = carry + chunk
            cut = text.rfind(b"\n") + 1
            _check_heaters(label or path, count, text, machine, cut)
            count += text.count(b"\n", 0, cut)
            carry = text[cut:]
    if carry:
        _check_heaters(label or path, count, carry, machine)


def _check_heaters(path, lines_before: int, text: bytes, machine, end=None) -> None:
    from slicer.limits import gcode_heat_refusal

    refused = gcode_heat_refusal(text, machine, end)
    if refused is not None:
        at, why = refused
        number = lines_before + text.count(b"\n", 0, at) + 1
        raise BadInput(f"{path}: line {number:,}: {why}; nothing was sent")
