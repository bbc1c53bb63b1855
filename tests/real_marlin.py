"""Real Marlin (../shared/firmware/marlin-linux: Marlin's own firmware built for its Linux HAL)
behind a pseudo-terminal, for the real-firmware test lane (tests/test_real_marlin.py).

`RealMarlin` starts `serve_pty.sh` and always stops it (SIGTERM to the script, which stops socat
and the firmware; its process group, which only it and its children are in, if it does not go).
The firmware spins both cores while it runs, so one instance at a time: a lock file serialises
instances across processes (pytest-xdist workers), and tests share one instance per module.

`CorruptingRelay` sits between host and firmware on a pty of its own and changes one byte in
every Nth numbered line the host writes (never a newline), so the firmware's checksum check
rejects it and asks for it again.
"""
from __future__ import annotations

import fcntl
import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import threading
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARLIN_DIR = Path(os.environ.get("ADAHOST_MARLIN_DIR")
                  or ROOT.parent / "shared" / "firmware" / "marlin-linux")
LOCK_PATH = Path(tempfile.gettempdir()) / "adahost-real-marlin.lock"
START_TIMEOUT_S = 20.0
BAUD = 115200  # any rate works on a pty; the profile's


def skip_reason() -> str | None:
    """Why the lane cannot run here, or None."""
    if not (MARLIN_DIR / "serve_pty.sh").is_file() or not (MARLIN_DIR / "marlin").is_file():
        return (f"{MARLIN_DIR} not present (real Marlin for the Linux HAL is only on CI and dev "
                "machines; ADAHOST_MARLIN_DIR points elsewhere)")
    if shutil.which("socat") is None:
        return "socat is not installed (apt-get install socat; .ci/run installs it)"
    return None


class RealMarlin:
    """One running firmware; `port` is the pty link a host opens."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.port = str(workdir / "marlin-pty")
        self.log = workdir / "marlin-pty.log"
        self.proc: subprocess.Popen | None = None
        self._lock = None

    def __enter__(self) -> "RealMarlin":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        if self._lock is None:
            self._lock = open(LOCK_PATH, "w")
            fcntl.flock(self._lock, fcntl.LOCK_EX)  # one firmware at a time on this machine
        env = {**os.environ, "LOG": str(self.log), "TMPDIR": str(self.workdir)}
        self.proc = subprocess.Popen(
            ["bash", str(MARLIN_DIR / "serve_pty.sh"), str(MARLIN_DIR / "marlin"), self.port],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            env=env, start_new_session=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        first = self.proc.stdout.readline().decode(errors="replace").strip() if ready else ""
        if first != self.port:
            self.stop()
            log = self.log.read_text(errors="replace")[-2000:] if self.log.exists() else ""
            raise RuntimeError(f"serve_pty.sh did not start (said {first!r}); log: {log}")

    def stop(self, keep_lock: bool = False) -> None:
        proc, self.proc = self.proc, None
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)  # its own group: only what it started
                proc.wait(timeout=10)
        if proc is not None and proc.stdout is not None:
            proc.stdout.close()
        if self._lock is not None and not keep_lock:
            self._lock.close()  # releases the lock
            self._lock = None

    def restart(self) -> None:
        """A fresh firmware (after M112 it stays halted until restarted, as a board does)."""
        self.stop(keep_lock=True)
        self.start()

    def firmware_pid(self) -> int:
        """The marlin process (socat's child, the script's grandchild)."""
        out = subprocess.run(["ps", "-o", "pid=,comm=", "-g", str(self.proc.pid)],
                             capture_output=True, text=True, check=True).stdout
        pids = [int(pid) for pid, comm in (line.split(None, 1) for line in out.splitlines())
                if comm.strip() == "marlin"]
        assert len(pids) == 1, out
        return pids[0]

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


_NUMBERED = re.compile(rb"^N\d+ ")


class CorruptingRelay:
    """A pty the host opens; bytes go on to `target` (the firmware's pty) and back. Every
    `every`th numbered line towards the firmware gets one byte changed (0: none), every
    `drop_every`th is lost whole, and every `drop_ok_every`th `ok` back to the host is lost:
    the simulator's corrupt, drop_line and drop_ok faults, on the wire of a real firmware."""

    def __init__(self, target: str, every: int = 0, drop_every: int = 0,
                 drop_ok_every: int = 0, garble_every: int = 0) -> None:
        self.every, self.drop_every, self.drop_ok_every = every, drop_every, drop_ok_every
        self.garble_every = garble_every  # every Nth reply line gets its first byte changed
        self.garbled: list[bytes] = []
        self._replies = 0
        self.corrupted: list[bytes] = []  # the lines as they were before the change
        self.dropped: list[bytes] = []
        self.dropped_oks = 0
        self._oks = 0
        self._back = bytearray()
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave  # kept open so a host reopening the port never sees EOF
        self._target = os.open(target, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._target)
        self._stop_r, self._stop_w = os.pipe()
        self._numbered = 0
        self._pending = bytearray()
        self._thread = threading.Thread(target=self._run, name="corrupting-relay", daemon=True)
        self._thread.start()

    def close(self) -> None:
        os.write(self._stop_w, b"x")
        self._thread.join(timeout=5)
        for fd in (self._master, self._slave, self._target, self._stop_r, self._stop_w):
            os.close(fd)

    def __enter__(self) -> "CorruptingRelay":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        while True:
            ready, _, _ = select.select([self._master, self._target, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            if self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""  # the host closed its side for a moment
                self._pending += data
                out = bytearray()
                while b"\n" in self._pending:
                    line, _, rest = self._pending.partition(b"\n")
                    self._pending = bytearray(rest)
                    out += self._maybe_corrupt(bytes(line)) + b"\n"
                if out:
                    os.write(self._target, out)
            if self._target in ready:
                self._back += os.read(self._target, 4096)
                out = bytearray()
                while b"\n" in self._back:
                    line, _, rest = self._back.partition(b"\n")
                    self._back = bytearray(rest)
                    if line.strip() == b"ok" and self.drop_ok_every:
                        self._oks += 1
                        if self._oks % self.drop_ok_every == 0:
                            self.dropped_oks += 1
                            continue
                    if self.garble_every and line.strip():
                        self._replies += 1
                        if self._replies % self.garble_every == 0:
                            self.garbled.append(line)
                            line = b"#" + line[1:]
                    out += line + b"\n"
                if out:
                    os.write(self._master, out)

    def _maybe_corrupt(self, line: bytes) -> bytes:
        if not _NUMBERED.match(line) or b"*" not in line:
            return line
        self._numbered += 1
        if self.drop_every and self._numbered % self.drop_every == 0:
            self.dropped.append(line)
            return b""  # (the newline after it still goes: an empty line, which Marlin skips)
        if not self.every or self._numbered % self.every:
            return line
        self.corrupted.append(line)
        star = line.rindex(b"*")
        i = star - 1  # the command's last byte: the line number stays readable
        changed = b"#" if line[i:i + 1] != b"#" else b"%"
        return line[:i] + changed + line[i + 1:]


class Trace:
    """Every line a session's protocol was fed and every write it made, with the time, kept for
    a failing test's message (the handshake happens before any job's log begins)."""

    def __init__(self, protocol) -> None:
        import time

        self.lines: list[str] = []
        start = time.monotonic()
        receive, send = protocol.receive_line, protocol.bytes_to_send

        def receive_line(text: str, now: float) -> None:
            self.lines.append(f"{now - start:8.3f} < {text.rstrip()}")
            receive(text, now)

        def bytes_to_send(now: float):
            data = send(now)
            if data:
                self.lines.append(f"{now - start:8.3f} > {data.decode(errors='replace')!r}")
            return data

        protocol.receive_line, protocol.bytes_to_send = receive_line, bytes_to_send

    def tail(self, n: int = 150) -> str:
        return "\n".join(self.lines[-n:])
