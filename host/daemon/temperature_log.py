"""The last half hour of each printer's temperatures, for the dashboard's charts.

The session keeps only its last few hundred readings (about ten minutes at the protocol's
M105 poll), and tells them to a job's callback only while a job runs. One sampler thread
reads every session's latest reading every SAMPLE_S seconds into a ring of WINDOW_S, and
publishes it as a `temperature` event while the printer has no job (during a job the
progress recorder already publishes each reading), so an idle printer heating up is seen
live too. Sampling costs one attribute read per printer per period, nothing per streamed
line.
"""
from __future__ import annotations

import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

from host.daemon.events import EventHub
from host.daemon.recorder import temperature_dict

SAMPLE_S = 2.0
WINDOW_S = 30 * 60


class TemperatureLog:
    def __init__(self, workers: Mapping[str, Any], hub: EventHub, sample_s: float = SAMPLE_S,
                 window_s: float = WINDOW_S):
        self.workers = workers
        self.hub = hub
        self.sample_s = sample_s
        size = int(window_s / sample_s) + 1
        self._rings: dict[str, deque[dict[str, Any]]] = {n: deque(maxlen=size) for n in workers}
        self._last: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="temperature-log", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)

    def history(self, printer: str, since: float = 0.0) -> list[dict[str, Any]]:
        """The readings of `printer` newer than `since` (wall-clock seconds), oldest first."""
        with self._lock:
            ring = list(self._rings.get(printer, ()))
        return [r for r in ring if r["time"] > since]

    def sample(self) -> None:
        """Take one reading per printer (the thread's period; tests call it directly)."""
        for name, worker in self.workers.items():
            session = worker.session
            reading = getattr(session, "temperatures", None) if session is not None else None
            if reading is None or reading is self._last.get(name):
                continue
            self._last[name] = reading
            entry = temperature_dict(reading)
            with self._lock:
                self._rings[name].append(entry)
            if worker.live is None:  # no job streaming: its recorder is not publishing
                self.hub.publish("temperature", printer=name, **entry)

    def _run(self) -> None:
        while not self._stop.wait(self.sample_s):
            try:
                self.sample()
            except Exception:  # a session swapped mid-read; the next period reads again
                pass
