"""The simulated printer on a pseudo-terminal, for any serial program (adahost, printcore, OctoPrint).

    with PtyServer(SimOptions.parse("um2", {"speedup": "100"})) as server:
        port = serial.Serial(server.path, timeout=1)   # plain pyserial on the slave side
        server.simulator.record

The server does not keep the slave side open, so it sees a client open it (the master stops
reporting POLLHUP) and resets the board then, as the DTR line of a USB-serial board does on open.
The banner comes at least RESET_FLOOR real seconds after that, past pyserial's input flush on open.
Unplugging closes the master: the client's next read fails like a pulled USB cable.
"""
from __future__ import annotations

import errno
import os
import select
import threading
import tty
from pathlib import Path

from drivers.sim.clock import SimClock
from drivers.sim.options import SimOptions
from drivers.sim.simulator import Simulator

RESET_FLOOR = 0.2  # real s from a client's open to the banner (USB enumeration + bootloader)
_IDLE_POLL = 0.02  # real s between looks for a client while none is connected
_MAX_WAIT = 0.05


class PtyServer:
    def __init__(self, options: SimOptions | None = None, link: str | Path | None = None):
        self.options = options or SimOptions()
        self.link = Path(link) if link else None
        self.simulator: Simulator = self.options.build()
        self.clock = SimClock(self.options.speedup)
        self.simulator.boot_time = max(self.simulator.boot_time,
                                       RESET_FLOOR * self.options.speedup)
        self.path = ""
        self.connected = False
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = -1
        self._pending = bytearray()
        self._hangups = 0

    # -- life cycle ------------------------------------------------------------------------------
    def start(self) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)  # the client holds the slave; its open/close is how we see DTR
        os.set_blocking(master, False)
        self._master = master
        if self.link:
            if self.link.is_symlink() or self.link.exists():
                self.link.unlink()
            self.link.symlink_to(self.path)
        self._thread = threading.Thread(target=self._serve, name="sim-pty", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        self._close_master()
        if self.link and self.link.is_symlink():
            self.link.unlink()

    def __enter__(self) -> "PtyServer":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait(self) -> None:
        """Block until stopped (Ctrl-C in the caller ends it)."""
        while self._thread and self._thread.is_alive():
            self._thread.join(0.5)

    # -- the loop --------------------------------------------------------------------------------
    def _close_master(self) -> None:
        if self._master >= 0:
            os.close(self._master)
            self._master = -1

    def _serve(self) -> None:
        poller = select.poll()
        poller.register(self._master, select.POLLIN | select.POLLHUP)
        sim = self.simulator
        timeout = 0.0
        while not self._stop.is_set():
            events = poller.poll(timeout * 1000)
            hung_up = any(ev & select.POLLHUP for _, ev in events)
            with self.lock:
                now = self.clock.now()
                if sim.state == "unplugged":
                    self._close_master()
                    return
                if hung_up:
                    # a client gone for good keeps the master hung up; a blip does not count
                    self._hangups += 1
                    if self.connected and self._hangups < 3:
                        self._stop.wait(_IDLE_POLL / 4)
                        continue
                    self.connected = False
                    self._pending.clear()
                    sim.discard_output(now)  # nobody listens: the board's output goes nowhere
                    timeout = _IDLE_POLL
                    self._stop.wait(_IDLE_POLL)
                    continue
                self._hangups = 0
                if not self.connected:
                    self._client_opened(now)
                if any(ev & select.POLLIN for _, ev in events):
                    data = self._read_master()
                    if data:
                        sim.host_write(data, now)
                self._pending += sim.host_read(now)
                self._flush_pending()
                nxt = sim.next_event_time()
                timeout = min(_MAX_WAIT, self.clock.real_delay(nxt - self.clock.now()))
                if self._pending:
                    timeout = min(timeout, 0.005)

    def _client_opened(self, now: float) -> None:
        """A client opened the port: what the board said before is gone, even the end of a
        banner still in flight (a late first look at a booted board met half its banner, and
        the client took its last line for the banner of the reset that followed)."""
        self.connected = True
        self.simulator.discard_output(now)
        if self.options.reset_on_open:
            self.simulator.reset()

    def _read_master(self) -> bytes:
        try:
            return os.read(self._master, 4096)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EIO):
                return b""
            raise

    def _flush_pending(self) -> None:
        while self._pending:
            try:
                n = os.write(self._master, self._pending)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EIO):
                    return
                raise
            del self._pending[:n]
