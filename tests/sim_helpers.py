"""Helpers for the simulator tests: a pty printer opened with plain pyserial, line reading."""
from __future__ import annotations

import contextlib

import serial

from drivers.sim.lineproto import numbered
from drivers.sim.options import SimOptions
from drivers.sim.pty_server import PtyServer

READ_TIMEOUT = 30.0  # real s; only reached when a test fails (5 s ran out once at load 16)


@contextlib.contextmanager
def pty_printer(profile: str = "marlin2", wait_banner: bool = True, **options):
    """(server, port): a simulated printer on a pseudo-terminal and pyserial on its slave."""
    opts = {"speedup": "200", **{k: str(v) for k, v in options.items()}}
    server = PtyServer(SimOptions.parse(profile, opts))
    server.start()
    port = serial.Serial(server.path, timeout=READ_TIMEOUT)
    try:
        if wait_banner:
            last = server.simulator.spec.firmware.banner[-1]
            read_until(port, lambda line: line == last)
        yield server, port
    finally:
        port.close()
        server.stop()


def readline(port) -> str:
    raw = port.readline()
    assert raw.endswith(b"\n"), f"no complete line within the timeout (got {raw!r})"
    return raw.decode("latin-1").rstrip("\r\n")


def read_until(port, predicate, limit: int = 400) -> list[str]:
    """Lines up to and including the first one matching `predicate`."""
    lines = []
    for _ in range(limit):
        line = readline(port)
        lines.append(line)
        if predicate(line):
            return lines
    raise AssertionError(f"no matching line in {limit} lines: {lines[-5:]}")


def send(port, *lines: str) -> None:
    port.write("".join(f"{line}\n" for line in lines).encode("latin-1"))


def send_numbered(port, n: int, command: str) -> None:
    send(port, numbered(n, command))


def until_ok(port) -> list[str]:
    return read_until(port, lambda line: line.startswith("ok"))
