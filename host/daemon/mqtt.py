"""Printer state, temperatures, progress and events to an MQTT broker, in the topic layout of
OctoPrint's MQTT plugin, plus Home Assistant discovery.

    {base}event/{Event}         {..., "_event": Event, "_timestamp": t} (PrinterStateChanged
                                retained, so a dashboard that subscribes late sees the state)
    {base}progress/printing     {"progress": percent, "location": "local", "path": ...}
    {base}temperature/{tool0|bed} {"actual", "target", "_timestamp"}
    {base}mqtt                  "online", or the last will "offline" (retained)
    {discovery}/sensor/adahost_{printer}_{what}/config   Home Assistant discovery (retained)

`base_topic` may hold `{printer}` (the default, "octoPrint/{printer}/", gives each printer of
the station its own tree; a one-printer station can use OctoPrint's "octoPrint/").

paho-mqtt's own network thread connects, reconnects with back-off and sends; publishing only
queues a message (QoS 0 while the broker is away drops it), so a broker that goes away never
holds up a print. Each reconnect announces "online" and the retained state again.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

from host.daemon.jobstate import ACTIVE, FINISHED, JobState
from host.daemon.octoprint_state import STATE_IDS, job_file, print_events, state_of
from host.daemon.settings import MqttSettings
from host.daemon.store import Job

log = logging.getLogger("adahost.mqtt")
TEMPERATURE_INTERVAL_S = 2.0  # per printer: the plugin's default rate, about


class MqttPublisher:
    def __init__(self, station: Any, settings: MqttSettings):
        import paho.mqtt.client as mqtt

        self.station, self.settings = station, settings
        self._lock = threading.Lock()
        self._before: dict[int, JobState] = {}
        self._done_job: dict[str, int] = {}  # printer -> the job whose 100 % went out last
        self._state_payload: dict[str, dict[str, Any]] = {}
        self._temps_at: dict[str, float] = {}
        self._connected = False
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2,
                                  client_id=settings.client_id or f"adahost-{id(self):x}")
        if settings.username:
            self.client.username_pw_set(settings.username, settings.password)
        self.client.will_set(self._status_topic(), "offline", qos=1, retain=True)
        self.client.reconnect_delay_set(1, settings.reconnect_max_s)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = self._on_disconnect

    # ---- topics ---------------------------------------------------------------------------

    def base(self, printer: str) -> str:
        base = self.settings.base_topic.replace("{printer}", printer)
        return base if base.endswith("/") else base + "/"

    def _status_topic(self) -> str:
        # one connection, one will: on the station's own tree (the first printer's base)
        return self.base(self.station.settings.default_printer) + "mqtt"

    # ---- lifecycle ------------------------------------------------------------------------

    def start(self) -> None:
        self.station.store.listeners.append(self._job_changed)
        self.station.hub.publish_to.append(self._hub_event)
        self.client.connect_async(self.settings.host, self.settings.port,
                                  keepalive=self.settings.keepalive_s)
        self.client.loop_start()

    def stop(self) -> None:
        """A clean stop sends no will, so "offline" is said here, then the link closes."""
        info = self.client.publish(self._status_topic(), "offline", qos=1, retain=True)
        if self._connected:
            try:
                info.wait_for_publish(timeout=2.0)
            except RuntimeError:  # the broker went meanwhile; the will says offline anyway
                pass
        self.client.disconnect()
        self.client.loop_stop()

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        if reason_code.is_failure:
            log.warning("MQTT broker %s:%d refused the connection: %s", self.settings.host,
                        self.settings.port, reason_code)
            return
        self._connected = True
        log.info("MQTT connected to %s:%d", self.settings.host, self.settings.port)
        self._publish(self._status_topic(), "online", retain=True, raw=True)
        if self.settings.discovery:
            for name in self.station.workers:
                self._discovery(name)
        for name in self.station.workers:
            self._printer_state(name, force=True)

    def _on_disconnect(self, client, userdata, flags, reason_code, properties) -> None:
        if self._connected:
            log.info("MQTT connection to %s:%d lost (%s); retrying", self.settings.host,
                     self.settings.port, reason_code)
        self._connected = False

    def _publish(self, topic: str, payload: Any, retain: bool = False, raw: bool = False):
        text = payload if raw else json.dumps(payload, separators=(",", ":"))
        self.client.publish(topic, text, qos=0, retain=retain)

    # ---- what happens in the station ------------------------------------------------------

    def _event(self, printer: str, kind: str, payload: dict[str, Any],
               retain: bool = False) -> None:
        body = payload | {"_event": kind, "_timestamp": int(time.time())}
        self._publish(f"{self.base(printer)}event/{kind}", body, retain=retain)

    def _printer_state(self, printer: str, job: Job | None = None, force: bool = False,
                       use_row: bool = False) -> None:
        w = self.station.worker(printer)
        if not use_row:
            job = self.station.active_job(printer)
        elif job is not None and job.state not in ACTIVE:
            job = None
        state = state_of(w, job)
        payload = {"state_id": "ERROR" if state["flags"]["error"] else
                   STATE_IDS.get(state["text"], "UNKNOWN"), "state_string": state["text"]}
        with self._lock:
            if not force and self._state_payload.get(printer) == payload:
                return
            self._state_payload[printer] = payload
        self._event(printer, "PrinterStateChanged", payload, retain=True)

    def _job_changed(self, job: Job) -> None:
        if job.printer not in self.station.workers:
            return
        with self._lock:
            before = self._before.get(job.id)
            if before == job.state:
                return
            if job.state in FINISHED:
                self._before.pop(job.id, None)
            else:
                self._before[job.id] = job.state
        if job.state == JobState.DONE:
            # before PrintDone, so a subscriber that sees the event finds the retained 100
            self._progress(job.printer, job, 100)
        self._printer_state(job.printer, job, use_row=True)
        for kind, payload in print_events(self.station, before, job):
            self._event(job.printer, kind, payload)

    def _progress(self, printer: str, job: Job, percent: int) -> None:
        with self._lock:
            # a streaming thread's last figure can come after the job's own 100: not retained
            if percent < 100 and self._done_job.get(printer) == job.id:
                return
            if percent == 100:
                self._done_job[printer] = job.id
        self._publish(f"{self.base(printer)}progress/printing",
                      {"progress": percent, "location": "local",
                       "path": job_file(self.station, job, None)["path"],
                       "_timestamp": int(time.time())}, retain=True)

    def _hub_event(self, event: dict[str, Any]) -> None:
        printer = event.get("printer")
        if printer not in self.station.workers:
            return
        kind = event["type"]
        if kind == "printer":
            self._printer_state(printer)
        elif kind == "temperature":
            now = time.monotonic()
            if now - self._temps_at.get(printer, 0.0) < TEMPERATURE_INTERVAL_S:
                return
            self._temps_at[printer] = now
            base = self.base(printer)
            self._publish(f"{base}temperature/tool0", {
                "actual": event["hotend"], "target": event["hotend_target"],
                "_timestamp": int(event["time"])})
            if event.get("bed") is not None:
                self._publish(f"{base}temperature/bed", {
                    "actual": event["bed"], "target": event["bed_target"],
                    "_timestamp": int(event["time"])})
        elif kind == "progress" and event.get("lines_total"):
            job = self.station.active_job(printer)
            if job is not None:
                percent = int(100 * event["lines_confirmed"] / event["lines_total"])
                self._progress(printer, job, percent)
        elif kind == "file":
            self._event(printer, "Upload", {"name": event["name"], "path": event["path"],
                                            "target": "local"})

    def _discovery(self, printer: str) -> None:
        base, prefix = self.base(printer), self.settings.discovery_prefix.rstrip("/")
        w = self.station.worker(printer)
        device = {"identifiers": [f"adahost_{printer}"], "name": f"adahost {printer}",
                  "manufacturer": "adahost", "model": w.profile.name}
        avail = {"availability_topic": self._status_topic(), "payload_available": "online",
                 "payload_not_available": "offline"}
        sensors = {
            "hotend": (f"{base}temperature/tool0", "{{ value_json.actual }}", "°C",
                       "temperature"),
            "bed": (f"{base}temperature/bed", "{{ value_json.actual }}", "°C", "temperature"),
            "progress": (f"{base}progress/printing", "{{ value_json.progress }}", "%", None),
            "state": (f"{base}event/PrinterStateChanged", "{{ value_json.state_string }}",
                      None, None),
        }
        for what, (topic, template, unit, device_class) in sensors.items():
            config: dict[str, Any] = {
                "name": f"{printer} {what}", "unique_id": f"adahost_{printer}_{what}",
                "state_topic": topic, "value_template": template, "device": device, **avail}
            if unit:
                config["unit_of_measurement"] = unit
            if device_class:
                config["device_class"] = device_class
            self._publish(f"{prefix}/sensor/adahost_{printer}_{what}/config", config,
                          retain=True)
