"""The dashboard's terminal: commands typed by a person and what the firmware answers.

Commands go out through the worker like the API's other commands (between job lines when a
job runs). Replies come from the session's `on_log` hook, which this module sets on the
printer's current session when the terminal is used (a reconnect makes a new session, so it
is set again then); each line is numbered and kept in a short ring for clients that poll.

The event stream gets them in batches: one `terminal` event per printer at most every
PUBLISH_S seconds, carrying every line since the last one (`lines`). A firmware can say
something about every line of a job ("echo: cold extrusion prevented", "busy: processing",
a protocol warning per ok); published one event each, that was a JSON frame, a loop wake-up
and a socket write per streamed line for every open dashboard, which is what made an open
page cost the daemon ~30 % more CPU per line. A line repeating the one before it takes the
same place in the ring with a higher count (`repeat`) and a new number, so a poller asking
for lines after the old number gets the count too. A quiet terminal publishes at once: a
reply typed by a person is not held back.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from host.daemon.events import EventHub

KEEP_LINES = 300
PUBLISH_S = 0.25  # a person reads no faster; at most four terminal events a second


class Terminal:
    def __init__(self, workers: Mapping[str, Any], hub: EventHub,
                 publish_s: float = PUBLISH_S):
        self.workers = workers
        self.hub = hub
        self.publish_s = publish_s
        self._lines: dict[str, deque[dict[str, Any]]] = {
            n: deque(maxlen=KEEP_LINES) for n in workers}
        self._published: dict[str, int] = dict.fromkeys(workers, 0)  # last seq in an event
        self._seq = 0
        self._lock = threading.Lock()
        self._hooks: dict[str, Any] = {}
        self._published_at = 0.0  # monotonic time of the last flush
        self._timer: threading.Timer | None = None
        self._closed = False

    def attach(self, printer: str) -> None:
        """Listen to the printer's current session (again, if it was replaced)."""
        worker = self.workers[printer]
        session = worker.session
        if session is None:
            return
        hook = self._hooks.get(printer)
        if hook is None:
            hook = self._hooks[printer] = lambda line, name=printer: self.add(
                name, "received" if line.direction == "info" else line.direction, line.text)
        if getattr(session, "on_log", None) is not hook:
            session.on_log = hook

    def add(self, printer: str, direction: str, text: str) -> dict[str, Any]:
        """Keep a line (or count a repeat of the last one) and see it published soon."""
        with self._lock:
            self._seq += 1
            ring = self._lines[printer]
            last = ring[-1] if ring else None
            if last is not None and last["direction"] == direction and last["text"] == text:
                entry = {**last, "seq": self._seq, "time": time.time(),
                         "repeat": last["repeat"] + 1}
                ring[-1] = entry
            else:
                entry = {"seq": self._seq, "time": time.time(), "direction": direction,
                         "text": text, "repeat": 1}
                ring.append(entry)
            flush_now = False
            if self._timer is None and not self._closed:
                delay = self._published_at + self.publish_s - time.monotonic()
                if delay <= 0:
                    flush_now = True
                else:  # lines keep coming: one event for all of them, `delay` from now
                    self._timer = threading.Timer(delay, self.flush)
                    self._timer.daemon = True
                    self._timer.start()
        if flush_now:
            self.flush()
        return entry

    def flush(self) -> None:
        """Publish each printer's lines that no event carried yet (one event per printer).
        Under the lock, so two flushes racing publish their batches in order."""
        with self._lock:
            self._timer = None
            self._published_at = time.monotonic()
            for printer, ring in self._lines.items():
                after = self._published[printer]
                if not ring or ring[-1]["seq"] <= after:
                    continue
                batch = [_public(e) for e in ring if e["seq"] > after]
                self._published[printer] = batch[-1]["seq"]
                self.hub.publish("terminal", printer=printer, lines=batch)

    # a station service (dashboard.install adds it): stopped after the printers
    def start(self) -> None:
        pass

    def stop(self) -> None:
        """No more events (the daemon stops): a pending one is dropped, not sent late."""
        with self._lock:
            self._closed = True
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None

    def lines(self, printer: str, after: int = 0) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self._lines[printer] if e["seq"] > after]


def _public(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in entry.items() if k != "time"}
