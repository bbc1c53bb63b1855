"""A running job's G-code file and progress: what the worker reads before streaming (line
count, the heat-and-wait line, the slicer's estimate) and how progress is recorded.

Progress reaches the job row at most once a second and at each new layer (SD cards wear),
always as a count the printer had already acknowledged (Progress.lines_confirmed is the last
line answered with `ok`); after a hard crash the recovered "last confirmed line" can lag the
truth by up to a second or a layer but never runs ahead of it. Lagging is the safe side: a
restart planned from it repeats a few moves rather than skipping any.
"""
from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from drivers.firmware_warnings import WarningTally, describe
from drivers.session_events import (FirmwareWarning, LogLine, Progress, SessionEvent,
                                    TemperatureReading)

from host.daemon.jobstate import JobState

DB_WRITE_INTERVAL_S = 1.0  # progress rows are rewritten at most this often, between layers
EVENT_INTERVAL_S = 0.25  # progress events at most this often per printer


_CURA_TIME = re.compile(rb"^;TIME:(\d+)")
_PRUSA_TIME = re.compile(rb"^; estimated printing time[^=]*= *(?:(\d+)d )?(?:(\d+)h )?"
                         rb"(?:(\d+)m )?(\d+)s")


def estimated_seconds(raw: bytes) -> float | None:
    """The slicer's own estimate from a header comment (Cura/adahost `;TIME:`, PrusaSlicer)."""
    if m := _CURA_TIME.match(raw):
        return float(m.group(1))
    if m := _PRUSA_TIME.match(raw):
        d, h, mins, secs = (int(g or 0) for g in m.groups())
        return float(((d * 24 + h) * 60 + mins) * 60 + secs)
    return None


class GcodeRefused(Exception):
    """A G-code file the printer must not run (its one-line reason is the job's)."""


def scan_gcode(path: Path, machine=None) -> tuple[int, int, float | None]:
    """(number of lines, 1-based index of the last heat-and-wait line or 0, estimate in s).

    Given the profile's `machine`, GcodeRefused for the first heater command above its
    maxima (slicer.limits.gcode_heat_refusal), before any line is sent."""
    from slicer.limits import gcode_heat_refusal

    count = heat_line = 0
    estimate = None
    with path.open("rb") as fh:
        for count, raw in enumerate(fh, 1):
            if raw[:4] in (b"M109", b"M190"):
                heat_line = count
            elif raw[:1] == b";" and estimate is None:
                estimate = estimated_seconds(raw)
            if machine is not None and raw[:1] not in b"G;" and b"1" in raw:
                refused = gcode_heat_refusal(raw, machine)
                if refused is not None:
                    raise GcodeRefused(f"line {count:,}: {refused[1]}; nothing was sent")
    return count, heat_line, estimate


class ProgressRecorder:
    """The session's on_event callback: keeps the job row and the event stream current."""

    def __init__(self, worker: Any, job_id: int, total: int, heat_line: int):
        self.worker, self.job_id, self.total, self.heat_line = worker, job_id, total, heat_line
        self.latest: Any = None
        self._db_at = self._event_at = 0.0
        self._db_layer: int | None = None
        self.heating = True
        self._finishing = False
        self.warnings = WarningTally()
        self._warnings_dirty = False

    def __call__(self, event: SessionEvent) -> None:
        match event:
            case Progress():
                self._progress(event)
            case TemperatureReading():
                self.worker.hub.publish("temperature", printer=self.worker.name,
                                        **temperature_dict(event))
            case LogLine(direction=direction, text=text):
                self.worker.log.append(f"{direction}: {text}")
            case FirmwareWarning():
                self._warning(event)

    def _warning(self, warning: FirmwareWarning) -> None:
        """The first of each kind goes into the job's record at once (and to watchers); the
        counts of repeats are written with the progress, and at the end."""
        if not self.warnings.add(warning):
            self._warnings_dirty = True
            return
        self.worker.log.append(f"warning: {describe(warning)}")
        self.worker.store.update(self.job_id, warnings=self.warnings.summary())
        self.worker.hub.publish("warning", printer=self.worker.name, job=self.job_id,
                                text=warning.text, line=warning.line, command=warning.command)

    def _progress(self, progress: Any) -> None:
        self.latest = self.worker.live = progress
        now = time.monotonic()
        if self.heating and progress.lines_confirmed >= self.heat_line:
            self.heating = False
            self.worker.change(self.job_id, JobState.PRINTING, expect=JobState.HEATING)
        if not self._finishing and self.total and progress.lines_confirmed >= self.total:
            # every line acknowledged: the printer is doing the last moves (OctoPrint's
            # Finishing); the job is done when the session says so
            self._finishing = True
            self.worker.change(self.job_id, JobState.FINISHING,
                               expect=(JobState.HEATING, JobState.PRINTING))
        if now - self._db_at >= DB_WRITE_INTERVAL_S or progress.layer != self._db_layer:
            self._db_at, self._db_layer = now, progress.layer
            self._write(progress.lines_confirmed)
        if now - self._event_at >= EVENT_INTERVAL_S:
            self._event_at = now
            self.worker.hub.publish(
                "progress", printer=self.worker.name, job=self.job_id,
                lines_confirmed=progress.lines_confirmed, lines_total=self.total,
                layer=progress.layer, layer_count=progress.layer_count,
                remaining_s=progress.remaining_s)

    def _write(self, lines_confirmed: int) -> None:
        p = self.latest
        counts = {"warnings": self.warnings.summary()} if self._warnings_dirty else {}
        self._warnings_dirty = False
        self.worker.store.update(
            self.job_id, **counts, lines_confirmed=lines_confirmed,
            layer=getattr(p, "layer", None), layer_count=getattr(p, "layer_count", None),
            remaining_s=getattr(p, "remaining_s", None))

    def flush(self, last_confirmed_line: int) -> None:
        self._write(last_confirmed_line)


def temperature_dict(reading: Any) -> dict[str, Any]:
    """A TemperatureReading for JSON, its monotonic time turned into wall-clock seconds."""
    return {"time": time.time() - (time.monotonic() - reading.time),
            "hotend": reading.hotend, "hotend_target": reading.hotend_target,
            "bed": reading.bed, "bed_target": reading.bed_target}
