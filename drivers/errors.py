"""Errors of the printer side; each message is one line a user can act on."""


class DriverError(Exception):
    """Talking to the printer failed."""


class ConnectionLost(DriverError):
    """The port went away or the firmware stopped answering."""


class FirmwareError(DriverError):
    """The firmware reported a fatal error (halted, thermal runaway, kill())."""


class PrinterReset(DriverError):
    """The printer restarted in mid-job and forgot its state."""
