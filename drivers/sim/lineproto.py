"""Marlin's serial line reception: characters into lines, then the line-number/checksum checks.

Sans-I/O: `LineReader.feed_char` returns a finished raw line (or None); `check_line` turns it into
an Accepted command or a LineError with the exact text the firmware prints.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from drivers.sim.profiles import FirmwareProfile

ERR_LINE_NO = "Line Number is not Last Line Number+1, Last Line: "
ERR_CHECKSUM = "checksum mismatch, Last Line: "
ERR_NO_CHECKSUM = "No Checksum with line number, Last Line: "
ERR_NO_LINE_NUMBER = "No Line Number with checksum, Last Line: "
_LEADING_INT = re.compile(r"[+-]?\d+")


def checksum(text: str | bytes) -> int:
    """XOR of every byte (of the part before `*`)."""
    data = text.encode("latin-1") if isinstance(text, str) else text
    value = 0
    for byte in data:
        value ^= byte
    return value


def _strtol(text: str) -> int:
    """C strtol(text, NULL, 10): leading whitespace, sign, digits; 0 when there are none."""
    m = _LEADING_INT.match(text.lstrip(" \t"))
    return int(m.group()) if m else 0


class LineReader:
    """Per-character line assembly as get_serial_commands()/get_command() do it."""

    def __init__(self, fw: FirmwareProfile):
        self.fw = fw
        self.buf: list[str] = []
        self.comment = False
        self.overflow = False

    def reset(self) -> None:
        self.buf.clear()
        self.comment = False
        self.overflow = False

    def feed_char(self, ch: str) -> str | None:
        """Returns a complete non-empty line, else None."""
        eol = ch in "\r\n" or (self.fw.colon_ends_line and ch == ":" and not self.comment)
        if not eol and self.fw.colon_ends_line and len(self.buf) >= self.fw.max_cmd_size - 1:
            eol = True  # UM2: a full buffer ends the line and this char starts the next one
            line = self._finish()
            self.feed_char(ch)
            return line
        if eol:
            return self._finish()
        if self.comment or self.overflow:
            return None
        if ch == ";":
            self.comment = True
            return None
        self.buf.append(ch)
        if not self.fw.colon_ends_line and len(self.buf) >= self.fw.max_cmd_size - 1:
            self.overflow = True  # Marlin 2 skips the rest of an overlong line
        return None

    def _finish(self) -> str | None:
        line = "".join(self.buf)
        was_comment_only = self.comment and not line
        self.reset()
        if not line or was_comment_only:
            return None
        return line


@dataclass(frozen=True)
class Accepted:
    line_number: int | None  # the N of the line (None when unnumbered)
    command: str  # the command without N prefix and *checksum


@dataclass(frozen=True)
class LineError:
    message: str  # e.g. "checksum mismatch, Last Line: 12" (the firmware prefixes "Error:")
    resend: bool  # followed by Resend (and ok where the firmware does)


def _strip_number_and_checksum(line: str) -> str:
    body = line.split("*", 1)[0] if "*" in line else line
    body = body.strip()
    if body.startswith("N"):
        m = re.match(r"N[+-]?\d*\s*", body)
        body = body[m.end():] if m else body
    return body.strip()


def check_line(line: str, last_n: int, fw: FirmwareProfile) -> Accepted | LineError:
    """The line checks of queue.cpp (Marlin 2) or get_command() (UM2), in their order."""
    command = line.lstrip(" ") if not fw.n_anywhere else line
    if fw.n_anywhere:
        npos = command.find("N")
    else:
        npos = 0 if command.startswith("N") else -1
    if npos >= 0:
        is_m110 = "M110" in command
        if is_m110 and not fw.n_anywhere:
            n2 = command.find("N", 4)
            if n2 >= 0:
                npos = n2
        number = _strtol(command[npos + 1:])
        if number != last_n + 1 and not is_m110:
            return LineError(f"{ERR_LINE_NO}{last_n}", True)
        star = command.rfind("*") if not fw.n_anywhere else command.find("*")
        if star < 0:
            return LineError(f"{ERR_NO_CHECKSUM}{last_n}", True)
        if _strtol(command[star + 1:]) != checksum(command[:star]):
            return LineError(f"{ERR_CHECKSUM}{last_n}", True)
        return Accepted(number, _strip_number_and_checksum(command))
    if fw.no_line_number_with_checksum and "*" in command:
        return LineError(f"{ERR_NO_LINE_NUMBER}{last_n}", False)
    return Accepted(None, command.strip())


def numbered(n: int, command: str) -> str:
    """`N<n> <command>*<checksum>`, the form a host sends (used by tests and the CLI)."""
    body = f"N{n} {command}"
    return f"{body}*{checksum(body)}"
