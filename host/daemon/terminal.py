"""The dashboard's terminal: commands typed by a person and what the firmware answers.

Commands go out through the worker like the API's other commands (between job lines when a
job runs). Replies come from the session's `on_log` hook, which this module sets on the
printer's current session when the terminal is used (a reconnect makes a new session, so it
is set again then); each line is numbered, kept in a short ring for clients that poll, and
published as a `terminal` event for those on the event stream.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from host.daemon.events import EventHub

KEEP_LINES = 300


class Terminal:
    def __init__(self, workers: Mapping[str, Any], hub: EventHub):
        self.workers = workers
        self.hub = hub
        self._lines: dict[str, deque[dict[str, Any]]] = {
            n: deque(maxlen=KEEP_LINES) for n in workers}
        self._seq = 0
        self._lock = threading.Lock()
        self._hooks: dict[str, Any] = {}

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
        with self._lock:
            self._seq += 1
            entry = {"seq": self._seq, "time": time.time(), "direction": direction,
                     "text": text}
            self._lines[printer].append(entry)
        self.hub.publish("terminal", printer=printer, **{k: v for k, v in entry.items()
                                                        if k != "time"})
        return entry

    def lines(self, printer: str, after: int = 0) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self._lines[printer] if e["seq"] > after]
