"""Firmware messages a person should see: what Marlin says about a line it ran, or refused to
run in part, without stopping the job (a cold extrusion prevented, an unknown command).

The protocol ignores these (they are no `ok`, no error it must act on), so a print that
extrudes nothing or skips a command looks fine to the host. `parse_firmware_warning` picks
them out of the firmware's lines; `WarningTally` keeps the first of each kind with the job
line that caused it, so a display shows each once and says how often it came.

The phrases are Marlin's (src/core/language.h: STR_ERR_COLD_EXTRUDE_STOP,
STR_ERR_LONG_EXTRUDE_STOP, STR_UNKNOWN_COMMAND, STR_INVALID_EXTRUDER, STR_ERR_HOTEND_TOO_COLD,
STR_ZPROBE_OUT_SER, STR_ERR_M428_TOO_FAR, STR_ERR_MATERIAL_INDEX).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from drivers.marlin_parse import parse_unknown_command

# (phrase the firmware prints, what it means for the print)
_KNOWN = (
    ("cold extrusion prevented",
     "cold extrusion prevented: the hotend is below its minimum extrusion temperature, so "
     "the move ran without extruding"),
    ("too long extrusion prevented",
     "too long extrusion prevented: the move ran without extruding (longer than "
     "EXTRUDE_MAXLENGTH)"),
    ("invalid extruder", "invalid extruder: the firmware has no such tool"),
    ("hotend too cold", "hotend too cold: the command was refused"),
    ("probe out of range", "probe out of range: the point was skipped"),
    ("too far from reference point", "too far from the reference point (M428): ignored"),
    ("bad material index", "bad material index: the preset was not changed"),
)
_ECHO = re.compile(r"^\s*(?:echo:|//)\s*", re.IGNORECASE)


@dataclass(frozen=True)
class FirmwareWarning:
    """A firmware warning about one line of the job; `line` is None when the firmware said it
    about none of the job's lines (one of the host's own, or between jobs)."""

    key: str  # what it is, the same for every repeat ("cold extrusion prevented")
    text: str  # one line for a person
    line: int | None  # 1-based line of the job file
    command: str  # the command the firmware was running


def parse_firmware_warning(line: str) -> tuple[str, str] | None:
    """(key, text) for a firmware line that matters to a person, else None.

    `echo:Unknown command: "M9999"` keys on the command, so each unknown command is one
    warning however often the job repeats it."""
    unknown = parse_unknown_command(line)
    if unknown is not None:
        return (f"unknown command {unknown}",
                f'unknown command "{unknown}": the firmware skipped it (not built in?)')
    body = _ECHO.sub("", line).strip().lower()
    for phrase, text in _KNOWN:
        if phrase in body:
            return phrase, text
    return None


class WarningTally:
    """The first of each kind of warning, and how often each came."""

    def __init__(self) -> None:
        self.first: dict[str, FirmwareWarning] = {}
        self.counts: dict[str, int] = {}

    def add(self, warning: FirmwareWarning) -> bool:
        """Count it; True when it is the first of its kind (the one to show)."""
        self.counts[warning.key] = self.counts.get(warning.key, 0) + 1
        if warning.key in self.first:
            return False
        self.first[warning.key] = warning
        return True

    def summary(self) -> list[dict]:
        """One entry per kind, for a job record: the first occurrence and the count."""
        return [{"text": w.text, "line": w.line, "command": w.command,
                 "count": self.counts[key]} for key, w in self.first.items()]


def describe(warning: FirmwareWarning) -> str:
    """`printer warning at line 12 (G1 X5 E2): cold extrusion prevented: ...`"""
    where = f" at line {warning.line:,}" if warning.line is not None else ""
    what = f" ({warning.command})" if warning.command else ""
    return f"printer warning{where}{what}: {warning.text}"
