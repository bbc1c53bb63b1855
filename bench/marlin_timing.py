"""Time G-code excerpts on the real Marlin firmware (Linux build behind a pty), host side.

The binary (../shared/firmware/marlin-linux) runs moves in real time. An excerpt is timed from
the send of its first line to the `ok` of a final M400, with up to three lines in flight so the
planner stays full. The firmware is started for one batch of excerpts and stopped right after
(it spins both cores while it runs).
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = next((p / "shared" for p in (_ROOT.parent, _ROOT.parent.parent) if (p / "shared").is_dir()),
                _ROOT.parent / "shared") / "firmware" / "marlin-linux"
IN_FLIGHT = 3  # BUFSIZE 4 less one; excerpt lines are short, so the 128-byte RX fits them


class MarlinLink:
    """One firmware process and its serial port; use as a context manager."""

    def __init__(self, link: str = "/tmp/adahost-estimate-marlin"):
        self.link = link
        self.proc: subprocess.Popen | None = None
        self.port = None

    def __enter__(self) -> "MarlinLink":
        import serial

        env = dict(os.environ, LOG=self.link + ".log")
        self.proc = subprocess.Popen(
            [str(FIRMWARE / "serve_pty.sh"), str(FIRMWARE / "marlin"), self.link],
            stdout=subprocess.PIPE, text=True, env=env, start_new_session=True)
        first = self.proc.stdout.readline().strip()
        if first != self.link:
            self.close()
            raise RuntimeError(f"firmware did not start (said {first!r})")
        self.port = serial.Serial(self.link, 115200, timeout=0.2)
        self._drain_banner()
        for line in ("M302 P1", "M155 S0", "M110 N0"):
            self.command(line)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.proc = None

    def _drain_banner(self) -> None:
        deadline = time.monotonic() + 10
        quiet_since = time.monotonic()
        while time.monotonic() < deadline:
            raw = self.port.readline()
            if raw:
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since > 0.6:
                return

    def _read_ok(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            raw = self.port.readline()
            if not raw:
                continue
            text = raw.decode(errors="replace").strip()
            if text.startswith("ok"):
                return
            if text.startswith(("Error", "!!")) or "kill" in text.lower():
                raise RuntimeError(f"firmware: {text}")
        raise TimeoutError("firmware stopped answering")

    def command(self, line: str) -> None:
        self.port.write((line + "\n").encode())
        self._read_ok()

    def timed(self, lines: list[str]) -> float:
        """Seconds from the first line's send to the ok of the M400 that follows `lines`."""
        work = [ln.partition(";")[0].strip() for ln in lines]
        work = [ln for ln in work if ln] + ["M400"]
        pending = 0
        t0 = time.monotonic()
        for line in work:
            while pending >= IN_FLIGHT:
                self._read_ok()
                pending -= 1
            self.port.write((line + "\n").encode())
            pending += 1
        while pending:
            self._read_ok()
            pending -= 1
        return time.monotonic() - t0
