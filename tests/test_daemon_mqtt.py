"""The daemon publishes to a real Mosquitto broker (Debian's `mosquitto`, started here on a
free port): state, temperatures, progress and events of a print in the OctoPrint MQTT
plugin's layout, Home Assistant discovery, and the retained "offline" once it stops."""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import threading
from pathlib import Path

import pytest
from daemon_helpers import RunningDaemon, wait_until

from host.daemon.settings import DaemonSettings, MqttSettings, PrinterSettings, ServerSettings

mqtt = pytest.importorskip("paho.mqtt.client", reason="paho-mqtt is not installed")
MOSQUITTO = shutil.which("mosquitto") or next(
    (p for p in ("/usr/sbin/mosquitto",) if Path(p).exists()), None)
pytestmark = pytest.mark.skipif(MOSQUITTO is None,
                                reason="mosquitto is not installed (apt-get install mosquitto)")
SLOW_S = 120.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_mosquitto(tmp_path: Path, port: int) -> subprocess.Popen:
    conf = tmp_path / f"mosquitto-{port}.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    proc = subprocess.Popen([MOSQUITTO, "-c", str(conf)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)

    def accepting():
        assert proc.poll() is None, proc.stderr.read().decode()
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return True
        except OSError:
            return False

    wait_until(accepting, timeout=30, what="mosquitto accepting connections")
    return proc


def stop_mosquitto(proc: subprocess.Popen) -> None:
    proc.terminate()
    proc.wait(10)


@pytest.fixture
def broker(tmp_path):
    port = _free_port()
    proc = start_mosquitto(tmp_path, port)
    try:
        yield port
    finally:
        stop_mosquitto(proc)


class Subscriber:
    def __init__(self, port: int, topic: str = "#"):
        self.messages: list[tuple[str, str, bool]] = []
        self._lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.on_message = self._message
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe(topic)
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()

    def _message(self, client, userdata, message) -> None:
        with self._lock:
            self.messages.append((message.topic, message.payload.decode(), message.retain))

    def on(self, topic: str) -> list[str]:
        with self._lock:
            return [p for t, p, _ in self.messages if t == topic]

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def test_a_print_is_published_and_offline_is_retained_after_stop(broker, tmp_path):
    settings = DaemonSettings(
        server=ServerSettings(),
        mqtt=MqttSettings(port=broker, base_topic="octoPrint/{printer}/"),
        printers=(PrinterSettings(name="alpha", port="sim://generic_marlin?speedup=40"),))
    watch = Subscriber(broker)
    d = RunningDaemon(settings, tmp_path / "state")
    base = "octoPrint/alpha/"
    try:
        wait_until(lambda: "online" in watch.on(f"{base}mqtt"), timeout=SLOW_S,
                   what="the daemon online")
        wait_until(lambda: watch.on("homeassistant/sensor/adahost_alpha_hotend/config"),
                   timeout=SLOW_S, what="Home Assistant discovery")
        config = json.loads(watch.on("homeassistant/sensor/adahost_alpha_hotend/config")[-1])
        assert config["state_topic"] == f"{base}temperature/tool0"
        assert config["availability_topic"] == f"{base}mqtt"
        lines = ["M104 S200", "M109 S200", "G28",
                 *(f"G1 X{10 + i % 50} Y{i % 9} F1800" for i in range(600)), "M104 S0"]
        part = tmp_path / "part.gcode"
        part.write_text("\n".join(lines) + "\n")
        d.client.post("/api/v1/jobs", params={"filename": part.name},
                      content=part.read_bytes()).raise_for_status()
        wait_until(lambda: watch.on(f"{base}event/PrintDone"), timeout=SLOW_S,
                   what="PrintDone on the broker")
        states = [json.loads(p)["state_string"]
                  for p in watch.on(f"{base}event/PrinterStateChanged")]
        assert "Printing" in states and "Finishing" in states
        assert json.loads(watch.on(f"{base}event/PrintStarted")[0])["path"] == part.name
        temps = [json.loads(p) for p in watch.on(f"{base}temperature/tool0")]
        assert temps and {"actual", "target", "_timestamp"} <= set(temps[-1])
        assert len({round(t["actual"]) for t in temps}) >= 2, "the hotend never heated"
        progress = [json.loads(p)["progress"] for p in watch.on(f"{base}progress/printing")]
        assert progress[-1] == 100 and len(set(progress)) >= 2
    finally:
        d.close()
        watch.close()
    # a client that subscribes after the stop still learns the station is offline
    late = Subscriber(broker, f"{base}mqtt")
    try:
        wait_until(lambda: late.on(f"{base}mqtt"), timeout=30, what="the retained status")
        assert late.on(f"{base}mqtt") == ["offline"]
        assert late.messages[0][2] is True  # retained
    finally:
        late.close()


def test_no_broker_never_holds_up_a_print(tmp_path):
    settings = DaemonSettings(
        server=ServerSettings(), mqtt=MqttSettings(port=_free_port(), reconnect_max_s=1),
        printers=(PrinterSettings(name="alpha", port="sim://generic_marlin?speedup=100"),))
    d = RunningDaemon(settings, tmp_path / "state")
    try:
        part = tmp_path / "p.gcode"
        part.write_text("G28\n" + "".join(f"G1 X{i % 40} F3000\n" for i in range(100)))
        job = d.client.post("/api/v1/jobs", params={"filename": part.name},
                            content=part.read_bytes()).json()
        assert d.wait_job(job["id"], "done", "failed")["state"] == "done"
        assert not d.station.services[0]._connected
    finally:
        d.close()


def test_a_broker_that_goes_away_is_retried(tmp_path):
    port = _free_port()
    first = start_mosquitto(tmp_path, port)
    settings = DaemonSettings(
        server=ServerSettings(), mqtt=MqttSettings(port=port, reconnect_max_s=1),
        printers=(PrinterSettings(name="alpha", port="sim://generic_marlin?speedup=100"),))
    d = RunningDaemon(settings, tmp_path / "state")
    publisher = d.station.services[0]
    try:
        wait_until(lambda: publisher._connected, timeout=SLOW_S, what="the first connection")
        stop_mosquitto(first)
        wait_until(lambda: not publisher._connected, timeout=SLOW_S, what="the loss noticed")
        second = start_mosquitto(tmp_path, port)
        try:
            watch = Subscriber(port, "octoPrint/alpha/#")
            try:
                # back by itself, saying online and the retained state again
                wait_until(lambda: "online" in watch.on("octoPrint/alpha/mqtt"),
                           timeout=SLOW_S, what="online again after the broker came back")
                wait_until(lambda: watch.on("octoPrint/alpha/event/PrinterStateChanged"),
                           timeout=SLOW_S, what="the state published again")
            finally:
                watch.close()
        finally:
            d.close()
            d = None
            stop_mosquitto(second)
    finally:
        if d is not None:
            d.close()
