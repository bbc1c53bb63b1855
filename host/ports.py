"""What `--port` names, checked before any slicing: a `sim://PRINTER?...` URL, another pyserial
URL, or a serial device path; and the printer profile a sim:// port implies.

Checking first means a typo in the port costs a second, not a slice of 3DBenchy. A device is
never opened here: opening a tty raises DTR, which resets most Marlin boards, and the session
opens it once more a moment later.
"""
from __future__ import annotations

import errno
import os
import stat
import urllib.parse
from pathlib import Path

from host import exitcodes
from host.errors import HostError

FALLBACK_PROFILE = "generic_marlin"


class PortError(HostError):
    """`--port` names nothing we can print on; `exit_code` is the exit code it deserves."""


def is_sim(port: str) -> bool:
    return port.lower().startswith("sim://")


def _sim_parts(port: str) -> tuple[str, dict[str, str]]:
    parts = urllib.parse.urlsplit(port)
    query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    return parts.netloc or parts.path.strip("/"), {k: v[-1] for k, v in query.items()}


def check_port(port: str) -> None:
    """PortError (one line) when `port` cannot be a printer; silent when it may be one."""
    if is_sim(port):
        from drivers.sim.options import SimOptionError, SimOptions

        printer, options = _sim_parts(port)
        try:
            SimOptions.parse(printer, options)
        except SimOptionError as exc:
            raise PortError(f"--port {port}: {exc}", exitcodes.BAD_INPUT) from None
        return
    if "://" in port:
        return  # rfc2217://, socket://: pyserial's to judge when the session opens it
    path = Path(port)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise PortError(f"--port {port}: no such device (is the printer plugged in and on? "
                        "`adahost ports` lists the serial ports)",
                        exitcodes.CONNECTION_LOST) from None
    except OSError as exc:
        raise PortError(f"--port {port}: {exc.strerror}", exitcodes.CONNECTION_LOST) from None
    if not stat.S_ISCHR(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "a file"
        raise PortError(f"--port {port}: {kind}, not a serial device (`adahost ports` lists "
                        "them)", exitcodes.BAD_INPUT)
    subsystem = _sysfs_subsystem(path)
    if subsystem not in (None, "tty"):
        raise PortError(f"--port {port}: not a serial port (a {subsystem} device, not a tty)",
                        exitcodes.BAD_INPUT)
    if not os.access(path, os.R_OK | os.W_OK):
        raise PortError(f"--port {port}: permission denied (add your user to the "
                        f"'{_group_of(path)}' group, then log in again)",
                        exitcodes.CONNECTION_LOST)


def _sysfs_subsystem(path: Path) -> str | None:
    """The kernel class of a character device ("tty", "mem" for /dev/null), from sysfs;
    None where sysfs does not list it (pseudo-terminals, other systems)."""
    rdev = path.stat().st_rdev
    link = Path(f"/sys/dev/char/{os.major(rdev)}:{os.minor(rdev)}/subsystem")
    try:
        return Path(os.readlink(link)).name
    except OSError:
        return None


def _group_of(path: Path) -> str:
    import grp

    try:
        return grp.getgrgid(path.stat().st_gid).gr_name
    except (KeyError, OSError):
        return "dialout"


def explain_open_failure(port: str, reason: str) -> str | None:
    """A clearer line when pyserial could not open a device because it is not a terminal at
    all (/dev/null, /dev/zero: ENOTTY on the first termios call); None otherwise.

    Read from pyserial's message, not by opening the device again (that could reset a board).
    """
    if "://" not in port and os.strerror(errno.ENOTTY) in reason:
        return f"--port {port}: not a serial port (a character device, but not a terminal)"
    return None


def profile_for_port(port: str, profile: str | None) -> tuple[str, str]:
    """The printer profile to use and why: the one given, the one a `sim://PRINTER` port
    simulates, or the fallback."""
    from host.config import available

    known = available("printers")
    simulated = _sim_parts(port)[0] if is_sim(port) else None
    if profile is not None:
        if simulated in known and simulated != Path(profile).stem:
            return profile, (f"given by --profile, though the port simulates {simulated}")
        return profile, "given by --profile"
    if simulated in known:
        return simulated, f"from the port {port.split('?')[0]}"
    if simulated:
        return FALLBACK_PROFILE, (f"the default: '{simulated}' is a firmware, not a printer "
                                  f"profile ({', '.join(known)}); give --profile")
    return FALLBACK_PROFILE, "the default; give --profile NAME for your printer"
