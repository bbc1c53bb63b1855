"""Free-standing parsers for what Marlin-class firmware prints, and the line format it reads.

Every function takes one line of text (already decoded, newline stripped) and returns a value
or None; none keeps state. The formats come from Marlin 2.x (queue.cpp, temperature.cpp,
M115.cpp) and the Ultimaker2Marlin fork (Marlin 1.0), which differ in details a host must
tolerate: `Resend: 12`, `Resend:12` and `rs 12`; temperature reports with and without `ok`,
with and without targets, and the `T:.. E:0 W:?` form printed while M109 waits.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

# ---------------------------------------------------------------------------------------------
# outgoing lines


def checksum(data: bytes) -> int:
    """Marlin's checksum: the XOR of every byte before the `*`."""
    total = 0
    for byte in data:  # (a plain loop: twice as fast as reduce(xor, data), once per line)
        total ^= byte
    return total


def format_line(number: int, command: str) -> bytes:
    """`N<number> <command>*<checksum>\\n` as bytes on the wire."""
    body = f"N{number} {command}".encode("ascii", "replace")
    return body + b"*%d\n" % checksum(body)


_LINE_NUMBER_PREFIX = re.compile(r"^N\d+\s*")
_TRAILING_CHECKSUM = re.compile(r"\*\d*$")


def clean_command(raw: str) -> str:
    """The command a G-code file line carries: comment, blanks, old N and checksum removed.

    Returns "" for a line that carries no command (blank or comment only).
    """
    text = raw.split(";", 1)[0].strip()
    if not text:
        return ""
    if text[0] == "N":  # a file numbered by another host: we number lines ourselves
        text = _LINE_NUMBER_PREFIX.sub("", text)
        text = _TRAILING_CHECKSUM.sub("", text).rstrip()
    return text


def escape_for_um2(command: str) -> str:
    """A command the UM2 firmware reads as meant.

    Ultimaker2Marlin looks for `N` and `*` anywhere in the line and ends a line at `:`, so a
    display message such as `M117 Now: layer 3` is misread; its text goes out with a
    lowercase n, without `*` and with a space for `:`.
    """
    if command[:4].upper() != "M117":
        return command
    return command[:4] + command[4:].replace("N", "n").replace("*", "").replace(":", " ")


def command_code(command: str) -> str:
    """`G28`, `M109`, `T0` ... from a cleaned command (leading zeros dropped), "" if none."""
    if not command:
        return ""
    head = command.split(None, 1)[0].upper()
    letter, digits = head[0], head[1:]
    number = digits.split(".", 1)[0]
    if number.isdigit():
        return f"{letter}{int(number)}"
    return head


def parse_m73(command: str) -> tuple[float | None, float | None]:
    """(percent, remaining minutes) of an `M73 P.. R..` progress command."""
    percent = remaining = None
    for word in command.split()[1:]:
        key, value = word[:1].upper(), word[1:]
        try:
            if key == "P":
                percent = float(value)
            elif key == "R":
                remaining = float(value)
        except ValueError:
            continue
    return percent, remaining


_PROGRESS_COMMENT = re.compile(r"^;\s*(LAYER|LAYER_COUNT|TIME|TIME_ELAPSED|PRINT_TIME)\s*:\s*(\S+)",
                               re.IGNORECASE)


def parse_progress_comment(raw: str) -> tuple[str, float] | None:
    """(`LAYER`|`LAYER_COUNT`|`TIME`|..., value) of a slicer progress comment line."""
    match = _PROGRESS_COMMENT.match(raw.lstrip())
    if match is None:
        return None
    try:
        return match.group(1).upper(), float(match.group(2))
    except ValueError:
        return None


# ---------------------------------------------------------------------------------------------
# incoming lines


@dataclass(frozen=True)
class OkReply:
    """An `ok`, with what ADVANCED_OK adds (`ok N12 P15 B3`) and any temperature report."""

    line_number: int | None = None  # the last line number the firmware took (ADVANCED_OK)
    planner_free: int | None = None
    buffer_free: int | None = None
    temperatures: dict[str, tuple[float, float | None]] | None = None


PLAIN_OK = _PLAIN_OK = OkReply()  # immutable: one for every plain `ok`, nothing after it
_ADVANCED_OK = re.compile(r"\bN(\d+)\s+P(\d+)\s+B(\d+)")


def parse_ok(line: str) -> OkReply | None:
    """The `ok` at the start of a line, or None when the line is not an acknowledgement."""
    if not line.startswith("ok"):
        return None
    rest = line[2:]
    if rest and not rest[0].isspace() and rest[0] != ":":
        return None  # a word that begins with "ok", not an acknowledgement
    if not rest.strip():
        return _PLAIN_OK
    advanced = _ADVANCED_OK.search(rest)
    temperatures = parse_temperatures(rest)
    if advanced is None:
        return OkReply(temperatures=temperatures)
    number, planner, buffer = (int(g) for g in advanced.groups())
    return OkReply(number, planner, buffer, temperatures)


_RESEND = re.compile(r"^(?:resend|rs)\s*[:\s]\s*N?\s*(\d+)", re.IGNORECASE)


def parse_resend(line: str) -> int | None:
    """The line number of `Resend: 12`, `Resend:12`, `rs 12` or `rs N12`."""
    match = _RESEND.match(line)
    return int(match.group(1)) if match else None


_TEMPERATURE = re.compile(
    r"(?:^|(?<=\s))(?P<key>T\d*|B|C|P|A|R):\s*(?P<actual>-?\d+(?:\.\d*)?)"
    r"(?:\s*/\s*(?P<target>-?\d+(?:\.\d*)?))?")


def parse_temperatures(line: str) -> dict[str, tuple[float, float | None]] | None:
    """Heater readings `{key: (actual, target or None)}` of a temperature report, else None.

    Keys are Marlin's: `T` (active hotend), `T0`.. (each hotend), `B` bed, `C` chamber, `P`
    probe, `A` ambient, `R` redundant. Power figures (`@:64 B@:0`), `E:0` (the extruder M109
    waits for) and `W:?` (its countdown) are not readings and are left out. A report must name
    a hotend; a stray `B:` alone is not one.
    """
    if "T" not in line:
        return None
    readings = {}
    for match in _TEMPERATURE.finditer(line):
        target = match.group("target")
        readings[match.group("key")] = (float(match.group("actual")),
                                        float(target) if target is not None else None)
    if not any(key[0] == "T" for key in readings):
        return None
    return readings


def hotend_and_bed(readings: dict[str, tuple[float, float | None]]
                   ) -> tuple[tuple[float, float | None], tuple[float, float | None] | None]:
    """The first hotend's and the bed's (actual, target) from a parsed report."""
    hotend = readings.get("T0") or readings.get("T")
    assert hotend is not None, "parse_temperatures only returns reports that name a hotend"
    return hotend, readings.get("B")


@dataclass(frozen=True)
class ErrorLine:
    """An error the firmware printed. `fatal` ones stop the printer; `line` ones ask a resend."""

    kind: str  # "line" (checksum / line number), "fatal", or "other"
    text: str
    last_line: int | None = None


_LAST_LINE = re.compile(r"Last Line:\s*(\d+)", re.IGNORECASE)
_LINE_ERROR_WORDS = ("checksum", "line number", "last line")
# Phrases that only appear when the firmware has stopped itself; after them it ignores motion.
_FATAL_WORDS = ("kill() called", "printer halted", "system stopped", "thermal runaway",
                "maxtemp", "mintemp", "heating failed", "printer stopped", "switched off",
                "m999")


def parse_error(line: str) -> ErrorLine | None:
    """An `Error:` (or Marlin's `!!` kill prefix) line, classified; None for other lines."""
    lowered = line.lower()
    if lowered.startswith("error"):
        text = line[6:].strip() if line[5:6] == ":" else line[5:].strip(" :")
    elif line.startswith("!!"):
        text = line[2:].strip()
    elif any(word in lowered for word in ("kill() called", "thermal runaway", "maxtemp triggered",
                                          "mintemp triggered")):
        text = line.strip()  # Marlin 1.0 prints the cause on a line of its own after `Error:0`
    else:
        return None
    text_lower = text.lower()
    if any(word in text_lower for word in _FATAL_WORDS):
        return ErrorLine("fatal", text)
    last = _LAST_LINE.search(text)
    if last or any(word in text_lower for word in _LINE_ERROR_WORDS):
        return ErrorLine("line", text, int(last.group(1)) if last else None)
    return ErrorLine("other", text)


def parse_capability(line: str) -> tuple[str, bool] | None:
    """(`AUTOREPORT_TEMP`, True) from `Cap:AUTOREPORT_TEMP:1`."""
    if not line.startswith("Cap:"):
        return None
    name, sep, value = line[4:].strip().partition(":")
    if not sep or not name:
        return None
    return name.strip().upper(), value.strip() == "1"


_INFO_FIELD = re.compile(r"([A-Z][A-Z_]*):(.*?)(?=\s+[A-Z][A-Z_]*:|$)")


def parse_firmware_info(line: str) -> dict[str, str] | None:
    """The fields of M115's `FIRMWARE_NAME:Marlin 2.1.2 ... EXTRUDER_COUNT:1` line."""
    start = line.find("FIRMWARE_NAME:")
    if start < 0:
        return None
    return {key: value.strip() for key, value in _INFO_FIELD.findall(line[start:])}


_UNKNOWN_COMMAND = re.compile(r'^echo:\s*Unknown command:\s*"(.*)"\s*$')


def parse_unknown_command(line: str) -> str | None:
    """The text of `echo:Unknown command: "M9999"`, without a trailing `*checksum`."""
    match = _UNKNOWN_COMMAND.match(line)
    if match is None:
        return None
    return _TRAILING_CHECKSUM.sub("", match.group(1)).strip()


def is_busy(line: str) -> bool:
    """HOST_KEEPALIVE's `echo:busy: processing` / `paused for user` / `paused for input`."""
    return line.startswith(("echo:busy:", "busy:", "echo: busy:"))


def is_wait(line: str) -> bool:
    """Marlin 1.x prints `wait` each second its command queue lies empty."""
    return line == "wait"


def is_start(line: str) -> bool:
    """The banner a board prints when it (re)boots: its line numbers and state are gone."""
    return line == "start"
