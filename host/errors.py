"""What the host refuses or cannot do, raised by helpers and reported at the edge.

Helpers (file checks, job reading, the daemon client) raise these instead of printing, so the
CLI and the daemon can share them: the CLI turns one into `adahost: error: <message>` and its
exit code (host.cli.report_error), the HTTP layer (host/daemon/app.py) into one JSON error
with `http_status`. Messages are one line a user can act on.
"""
from __future__ import annotations

from host import exitcodes


class HostError(Exception):
    """A failure the user can act on; `exit_code` is what the `adahost` process exits with."""

    exit_code = exitcodes.BAD_INPUT
    http_status = 400

    def __init__(self, message: str, exit_code: int | None = None):
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code


class BadInput(HostError):
    """A part, option or file the command cannot take (exit 1)."""


class FileError(HostError):
    """A file that cannot be read or written, or a folder that cannot take it (exit 6)."""

    exit_code = exitcodes.IO_ERROR
    http_status = 500


class Interrupted(HostError):
    """The user stopped the command (exit 3); the message says what was left behind."""

    exit_code = exitcodes.CANCELLED


class DaemonUnreachable(HostError):
    """The daemon did not answer (exit 5, as a printer that stops answering)."""

    exit_code = exitcodes.CONNECTION_LOST
    http_status = 502
