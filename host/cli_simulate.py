"""`adahost simulate`: a simulated Marlin printer on a pseudo-terminal, until Ctrl-C.

Prints the device path (and keeps a stable symlink, /tmp/adahost-sim by default) so any serial
program can connect: `adahost print part.stl --port /tmp/adahost-sim`, printcore, OctoPrint.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

DEFAULT_LINK = Path("/tmp/adahost-sim")


def register(app: typer.Typer) -> None:
    app.command("simulate", help="Run a simulated Marlin printer on a pseudo-terminal.")(
        simulate_command)


def _pairs(items: list[str] | None, what: str) -> dict[str, str]:
    from host.errors import BadInput

    pairs = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise BadInput(f"{what} '{item}': expected name=value")
        pairs[name.strip()] = value.strip()
    return pairs


def _check_link(link: Path) -> None:
    """The symlink may replace an old symlink, never a file or folder someone keeps there."""
    from host.errors import BadInput

    if link.exists() and not link.is_symlink():
        raise BadInput(f"--link {link}: exists and is not a symlink; choose another path")
    if not link.parent.is_dir():
        raise BadInput(f"--link {link}: the folder {link.parent} does not exist")


def simulate_command(
    profile: Annotated[str, typer.Option(
        "--profile", "-p", help="Printer profile (ultimaker2plus, raise3d_n2, generic_marlin) "
        "or firmware profile (marlin2, um2, raise3d).")] = "generic_marlin",
    fault: Annotated[Optional[list[str]], typer.Option(
        "--fault", "-f", metavar="NAME=VALUE", help="A fault to inject, e.g. drop_ok=0.01, "
        "reset_at=120, runaway_line=500, seed=3 (repeatable; see drivers/sim/__init__.py).",
        show_default=False)] = None,
    option: Annotated[Optional[list[str]], typer.Option(
        "--option", "-o", metavar="NAME=VALUE", help="A link/firmware option, e.g. "
        "rx_buffer=64, advanced_ok=1, baud=115200 (repeatable).", show_default=False)] = None,
    speedup: Annotated[float, typer.Option(
        "--speedup", help="Simulated seconds per real second.")] = 1.0,
    latency_ms: Annotated[float, typer.Option(
        "--latency-ms", help="One-way USB-serial latency in ms.")] = 2.0,
    link: Annotated[Optional[Path], typer.Option(
        "--link", help="Stable symlink to the device.")] = DEFAULT_LINK,
    quiet: Annotated[bool, typer.Option(
        "--quiet", "-q", help="Print only the device path.")] = False,
) -> None:
    from drivers.sim.options import SimOptionError, SimOptions
    from drivers.sim.pty_server import PtyServer
    from host.errors import BadInput

    settings = _pairs(option, "--option")
    settings.update(_pairs(fault, "--fault"))
    settings.setdefault("speedup", str(speedup))
    settings.setdefault("latency_ms", str(latency_ms))
    try:
        options = SimOptions.parse(profile, settings)
    except SimOptionError as exc:
        raise BadInput(str(exc)) from None
    if speedup <= 0:
        raise BadInput(f"--speedup must be > 0, not {speedup}")
    if link is not None:
        _check_link(link)
    server = PtyServer(options, link=link)
    try:
        path = server.start()
    except OSError as exc:
        raise BadInput(f"cannot open a pseudo-terminal: {exc.strerror}") from None
    print(path, flush=True)
    if not quiet:
        spec = server.simulator.spec
        where = f" (also {link})" if link else ""
        print(f"simulated {spec.name} ({spec.firmware.name} firmware, {spec.serial.baud} baud) "
              f"on {path}{where}; Ctrl-C to stop", file=sys.stderr, flush=True)
    try:
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
