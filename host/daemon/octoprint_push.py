"""OctoPrint's push socket (docs.octoprint.org, "Push updates"): what farm managers, phone apps
and OctoPrint's own `octoprint_client` keep open to follow a printer.

    /sockjs/websocket                      raw websocket, one JSON object per text frame
    /sockjs/info                           SockJS's transport probe
    /sockjs/{server}/{session}/websocket   SockJS over a websocket ("o", "h", "a[...]" frames)
    /sockjs/{server}/{session}/xhr         SockJS long polling (and xhr_streaming), with
                                           .../xhr_send
    /printers/{name}/sockjs/...            the same for each printer of the station

A client gets `connected`, authenticates with `{"auth": "name:session"}` (the passive login's
answer), then gets `history` and a `current` frame about every 0.5 s times its `throttle`,
plus a `current` at once for every change of the job's state (so a Finishing or Cancelling
that lasts a few milliseconds is still seen), `event` frames and `reauthRequired` when its
session ends. Each printer's frame is built and serialised once per tick, whatever the
number of clients, so twenty dashboards cost the streaming little.
"""
from __future__ import annotations

import asyncio
import json
import random
import re
import time
from typing import Any

from host.daemon.jobstate import ACTIVE, FINISHED, JobState
from host.daemon.octoprint_state import (OCTOPRINT_VERSION, STATE_IDS, job_file, job_of,
                                         print_events, progress_of, state_of, temps_entry)
from host.daemon.station import Station
from host.daemon.store import Job

TICK_S = 0.5
QUEUE_LIMIT = 200  # frames a slow client may fall behind before its oldest are dropped


def _dumps(message: dict[str, Any]) -> str:
    return json.dumps(message, separators=(",", ":"))


class PushClient:
    """One open socket: its frames (already serialised), its session and throttle."""

    def __init__(self, printer: str, sockjs: bool):
        self.printer, self.sockjs = printer, sockjs
        self.frames: asyncio.Queue[str] = asyncio.Queue(QUEUE_LIMIT)
        self.session: str | None = None
        self.throttle = 1
        self.ticks = 0

    def put(self, text: str) -> None:
        if self.frames.full():
            self.frames.get_nowait()
        self.frames.put_nowait(text)


class PushHub:
    def __init__(self, station: Station, sessions: Any, limit: int):
        self.station, self.sessions, self.limit = station, sessions, limit
        self.clients: set[PushClient] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ticker: asyncio.Task | None = None
        self._last_state: dict[int, JobState] = {}
        self._temps_seen: dict[str, float] = {}
        self._logs_seen: dict[str, Any] = {}
        self._state_text: dict[str, str] = {}
        station.store.listeners.append(self._job_changed_threadsafe)
        sessions.ended.append(self._session_ended_threadsafe)

    # ---- clients --------------------------------------------------------------------------

    def open(self, printer: str, sockjs: bool) -> PushClient | None:
        """A new client (None past the limit), sent `connected` at once."""
        if len(self.clients) >= self.limit:
            return None
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
            self.station.hub.publish_to.append(self._hub_event_threadsafe)
        if self._ticker is None or self._ticker.done():
            self._ticker = asyncio.get_running_loop().create_task(self._tick())
        client = PushClient(printer, sockjs)
        self.clients.add(client)
        client.put(_dumps({"connected": {
            "version": OCTOPRINT_VERSION, "display_version": OCTOPRINT_VERSION,
            "branch": None, "plugin_hash": "adahost", "config_hash": "adahost",
            "debug": False, "safe_mode": False, "online": True, "wizard": False,
            "permissions": [], "apikey": None}}))
        return client

    def close(self, client: PushClient) -> None:
        self.clients.discard(client)

    def receive(self, client: PushClient, message: Any) -> None:
        """A message from the client: auth or throttle; anything else is ignored."""
        if not isinstance(message, dict):
            return
        if "auth" in message:
            name, _, token = str(message["auth"]).partition(":")
            if self.sessions.valid(name, token):
                client.session = token
                client.put(_dumps({"history": self._payload(client.printer, history=True)}))
            else:
                client.session = None
                client.put(_dumps({"reauthRequired": {"reason": "stale"}}))
        elif "throttle" in message:
            try:
                client.throttle = max(1, min(10, int(message["throttle"])))
            except (TypeError, ValueError):
                pass

    # ---- frames ---------------------------------------------------------------------------

    def _payload(self, printer: str, job: Job | None = None, use_row: bool = False,
                 history: bool = False) -> dict[str, Any]:
        station = self.station
        w = station.worker(printer)
        if not use_row:
            job = station.active_job(printer)
        elif job is not None:
            job = station.live(job) if job.state in ACTIVE else None
        session = w.session
        readings = list(getattr(session, "temperature_history", None) or ()) if session else []
        if history:
            temps = [temps_entry(r) for r in readings]
            logs = list(w.log)[-50:]
        elif use_row:
            temps, logs = [], []
        else:
            seen = self._temps_seen.get(printer, 0.0)
            temps = [temps_entry(r) for r in readings if r.time > seen]
            if readings:
                self._temps_seen[printer] = readings[-1].time
            logs = self._new_logs(printer, w.log)
        state = state_of(w, job)
        busy = []
        if job is not None:
            busy = [{"origin": "local", "path": job_file(station, job, None)["path"]}]
        return {"state": state, "job": job_of(station, w, job), "progress": progress_of(job),
                "currentZ": w.current_z if job is not None else None,
                "offsets": dict(w.offsets),
                "resends": {"count": 0, "transmitted": job.lines_confirmed if job else 0,
                            "ratio": 0},
                "temps": temps, "logs": logs, "messages": [], "busyFiles": busy,
                "serverTime": _now()}

    def _new_logs(self, printer: str, log: Any) -> list[str]:
        entries = list(log)
        last = self._logs_seen.get(printer)
        self._logs_seen[printer] = entries[-1] if entries else None
        if last is None:
            return entries[-20:]
        for i in range(len(entries) - 1, -1, -1):
            if entries[i] is last:
                return entries[i + 1:]
        return entries[-20:]

    def _send(self, printer: str, text: str, authed_only: bool = True,
              tick: bool = False) -> None:
        for client in list(self.clients):
            if client.printer != printer or (authed_only and client.session is None):
                continue
            if tick:
                client.ticks += 1
                if client.ticks % client.throttle:
                    continue
            client.put(text)

    async def _tick(self) -> None:
        while self.clients:
            await asyncio.sleep(TICK_S)
            printers = {c.printer for c in self.clients if c.session is not None}
            for printer in printers:
                text = _dumps({"current": self._payload(printer)})
                self._send(printer, text, tick=True)

    # ---- what happens in the station (from its threads) -----------------------------------

    def _call(self, fn, *args) -> None:
        loop = self._loop
        if loop is None or not self.clients:
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the server's loop has closed
            pass

    def _job_changed_threadsafe(self, job: Job) -> None:
        self._call(self._job_changed, job)

    def _hub_event_threadsafe(self, event: dict[str, Any]) -> None:
        if event["type"] in ("printer", "file"):
            self._call(self._hub_event, event)

    def _session_ended_threadsafe(self, token: str) -> None:
        self._call(self._session_ended, token)

    def _job_changed(self, job: Job) -> None:
        before = self._last_state.get(job.id)
        if before == job.state:
            return  # a progress write, not a change of state
        if job.state in FINISHED:
            self._last_state.pop(job.id, None)
        else:
            self._last_state[job.id] = job.state
        if job.printer not in self.station.workers:
            return  # an any-printer job still waiting for its printer
        self._send(job.printer, _dumps({"current": self._payload(job.printer, job,
                                                                 use_row=True)}))
        w = self.station.worker(job.printer)
        self._state_changed(job.printer, state_of(w, job if job.state in ACTIVE else None))
        for kind, payload in print_events(self.station, before, job):
            self._event(job.printer, kind, payload)

    def _hub_event(self, event: dict[str, Any]) -> None:
        printer = event.get("printer")
        if printer not in self.station.workers:
            return
        if event["type"] == "printer":
            self._send(printer, _dumps({"current": self._payload(printer)}))
            self._state_changed(printer, state_of(self.station.worker(printer),
                                                  self.station.active_job(printer)))
        elif event["type"] == "file":
            self._event(printer, "Upload", {"name": event["name"], "path": event["path"],
                                            "target": "local", "select": event["select"],
                                            "print": event["print"]})
            self._event(printer, "FileAdded", {"storage": "local", "path": event["path"],
                                               "name": event["name"], "type": event["file_type"]})

    def _state_changed(self, printer: str, state: dict[str, Any]) -> None:
        text = state["text"]
        if self._state_text.get(printer) == text:
            return
        self._state_text[printer] = text
        state_id = "ERROR" if state["flags"]["error"] else STATE_IDS.get(text, "UNKNOWN")
        self._event(printer, "PrinterStateChanged", {"state_id": state_id,
                                                     "state_string": text})

    def _event(self, printer: str, kind: str, payload: dict[str, Any]) -> None:
        self._send(printer, _dumps({"event": {"type": kind, "payload": payload}}))

    def _session_ended(self, token: str) -> None:
        for client in list(self.clients):
            if client.session == token:
                client.session = None
                client.put(_dumps({"reauthRequired": {"reason": "logout"}}))


def _now() -> float:
    return time.time()


_PATH = re.compile(r"^(?:/printers/(?P<printer>[a-z0-9][a-z0-9_-]{0,31}))?/sockjs"
                   r"(?:/(?P<rest>.*))?$")
_SOCKJS = re.compile(r"^(?P<server>[^/.]+)/(?P<session>[^/.]+)/(?P<transport>websocket|xhr|"
                     r"xhr_send|xhr_streaming)$")


def match_push_path(path: str) -> tuple[str | None, str] | None:
    """(printer or None, what follows /sockjs/) for a push socket path, else None."""
    m = _PATH.match(path)
    return (m["printer"], m["rest"] or "") if m else None


def sockjs_info() -> dict[str, Any]:
    return {"websocket": True, "cookie_needed": False, "origins": ["*:*"],
            "entropy": random.getrandbits(31)}


def sockjs_route(rest: str) -> tuple[str, str] | None:
    """(session id, transport) of a SockJS transport path."""
    m = _SOCKJS.match(rest)
    return (m["session"], m["transport"]) if m else None
