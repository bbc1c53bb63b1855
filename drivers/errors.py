"""Errors of the printer side that are raised, each message one line a user can act on.

A job's own end (done, cancelled, a firmware fault, a reset) is its JobOutcome, not an
exception: only what keeps a session from talking to the printer at all is raised.
"""


class DriverError(Exception):
    """Talking to the printer failed (the CLI exits 4; ConnectionLost exits 5)."""


class ConnectionLost(DriverError):
    """The port cannot be opened, went away, or the firmware stopped answering."""
