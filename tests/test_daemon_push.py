"""A farm manager's view: OctoPrint's own client (`octoprint_client`, from the `octoprint`
package) logs in passively, opens the push socket and follows simulated prints on two
printers' mounts: temperatures and progress change, Finishing then PrintDone, a cancel shows
Cancelling then PrintCancelled, each with the job's file still named.

The printers are the project's Marlin simulator (sim://), so heating and progress are real
streams, not a fake session's constants.
"""
from __future__ import annotations

import threading
import time

import httpx
import pytest
from daemon_helpers import RunningDaemon, wait_until

from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings

octoprint_client = pytest.importorskip(
    "octoprint_client", reason="OctoPrint's client (pip install --no-deps octoprint, plus "
                               "requests and websocket-client) is not installed")
SLOW_S = 120.0  # a simulated print under a loaded 2-core machine


@pytest.fixture
def farm(tmp_path):
    settings = DaemonSettings(server=ServerSettings(), printers=(
        PrinterSettings(name="alpha", port="sim://generic_marlin?speedup=40"),
        PrinterSettings(name="beta", port="sim://generic_marlin?speedup=40")))
    d = RunningDaemon(settings, tmp_path / "state")
    wait_until(lambda: all(w.link == "idle" for w in d.station.workers.values()),
               timeout=SLOW_S, what="both simulated printers connected")
    yield d
    d.close()


def _part(path, moves=400):
    lines = ["M140 S60", "M104 S200", "M190 S60", "M109 S200", "G28", "G92 E0",
             *(f"G1 X{10 + i % 50} Y{20 + i % 7} E{i * 0.05:.2f} F1800" for i in range(moves)),
             "M104 S0", "M140 S0"]
    path.write_text("\n".join(lines) + "\n")
    return path


class Watcher:
    """octoprint_client's socket, with what it received kept in order."""

    def __init__(self, base_url: str, key: str):
        self.client = octoprint_client.Client(base_url, key)
        self.frames: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self.socket = self.client.create_socket(on_message=self._message)

    def _message(self, ws, kind, message) -> None:
        with self._lock:
            self.frames.append((kind, message))

    def of(self, kind: str) -> list[dict]:
        with self._lock:
            return [m for k, m in self.frames if k == kind]

    def events(self) -> list[str]:
        return [e["type"] for e in self.of("event")]

    def wait_event(self, kind: str) -> None:
        wait_until(lambda: kind in self.events(), timeout=SLOW_S, what=f"a {kind} event")

    def states(self) -> list[str]:
        return [c["state"]["text"] for c in self.of("current")]

    def close(self) -> None:
        self.socket.disconnect()


def _follow_a_print_and_a_cancel(farm, tmp_path, prefix: str, name: str) -> None:
    base = farm.url + prefix
    login = httpx.post(f"{base}/api/login", data={"passive": "true"},
                       headers={"X-Api-Key": farm.key})
    assert login.status_code == 200
    user = login.json()
    assert user["name"] == farm.station.owner and user["name"] != "_api"
    assert user["session"] and "admins" in user["groups"] and user["permissions"]
    current = httpx.get(f"{base}/api/currentuser", headers={"X-Api-Key": farm.key}).json()
    assert current["name"] == user["name"]

    watcher = Watcher(base, farm.key)
    try:
        # the client authenticated itself on `connected`; history follows only then
        wait_until(lambda: watcher.of("history"), timeout=SLOW_S, what="history after auth")
        kinds = [k for k, _ in watcher.frames]
        assert kinds.index("connected") < kinds.index("history")
        watcher.socket.throttle(1)

        part = _part(tmp_path / f"{name}-part.gcode")
        upload = watcher.client.upload("/api/files/local", str(part),
                                       additional={"print": "true"})
        assert upload.status_code == 201 and upload.json()["effectivePrint"] is True
        watcher.wait_event("PrintDone")
        currents = watcher.of("current")
        printing = [c for c in currents if c["state"]["text"] == "Printing"]
        tool_temps = {round(t["tool0"]["actual"]) for c in printing for t in c["temps"]}
        completions = {c["progress"]["completion"] for c in printing}
        assert len(tool_temps) >= 2, "the hotend temperature never changed in the frames"
        assert len(completions - {None}) >= 2, "progress never moved in the frames"
        finishing = [c for c in currents if c["state"]["text"] == "Finishing"]
        assert finishing and finishing[0]["state"]["flags"]["finishing"]
        assert finishing[0]["job"]["file"]["path"] == part.name
        events = watcher.events()
        assert events.index("PrintStarted") < events.index("PrintDone")
        assert {"Upload", "FileAdded", "PrinterStateChanged"} <= set(events)
        assert set(currents[-1]) >= {"state", "job", "progress", "currentZ", "offsets",
                                     "resends", "temps", "logs", "messages", "busyFiles"}

        farm.client.post(f"{prefix}/api/printer/bed/clear").raise_for_status()
        long_part = _part(tmp_path / f"{name}-long.gcode", moves=4000)
        assert watcher.client.upload("/api/files/local", str(long_part),
                                     additional={"print": "true"}).status_code == 201
        wait_until(lambda: any(c["state"]["text"] == "Printing"
                               and (c["progress"]["completion"] or 0) > 1
                               for c in watcher.of("current")[len(currents):]),
                   timeout=SLOW_S, what="the second print under way")
        cancel = watcher.client.post_json("/api/job", {"command": "cancel"})
        assert cancel.status_code == 204, cancel.text
        watcher.wait_event("PrintCancelled")
        cancelling = [c for c in watcher.of("current") if c["state"]["text"] == "Cancelling"]
        assert cancelling and cancelling[0]["job"]["file"]["path"] == long_part.name
        events = watcher.events()
        assert events.index("PrintCancelling") < events.index("PrintCancelled")
        assert "PrintDone" not in events[events.index("PrintCancelling"):]
    finally:
        watcher.close()


def test_a_farm_manager_follows_prints_on_the_first_printer(farm, tmp_path):
    _follow_a_print_and_a_cancel(farm, tmp_path, "", "alpha")
    assert farm.station.workers["beta"].active_job is None  # the other printer untouched


def test_the_second_printers_mount_has_its_own_socket(farm, tmp_path):
    _follow_a_print_and_a_cancel(farm, tmp_path, "/printers/beta", "beta")
    assert not farm.station.store.list("alpha")  # nothing went to the default printer


def test_a_wrong_key_is_403_and_a_stale_session_is_told_to_reauth(farm):
    assert httpx.post(f"{farm.url}/api/login", json={"passive": True},
                      headers={"X-Api-Key": "0" * 32}).status_code == 403
    from websocket import create_connection

    ws = create_connection(farm.url.replace("http", "ws") + "/sockjs/websocket", timeout=30)
    try:
        import json

        assert "connected" in json.loads(ws.recv())
        ws.send(json.dumps({"auth": f"{farm.station.owner}:not-a-session"}))
        assert json.loads(ws.recv()) == {"reauthRequired": {"reason": "stale"}}
        session = farm.client.post("/api/login", json={"passive": True}).json()
        ws.send(json.dumps({"auth": f"{session['name']}:{session['session']}"}))
        assert "history" in json.loads(ws.recv())
        farm.client.post("/api/logout", headers={"X-OctoPrint-Session": session["session"]})
        deadline = time.monotonic() + SLOW_S
        while True:  # current frames may come first; the reauth must come
            message = json.loads(ws.recv())
            if "reauthRequired" in message:
                assert message["reauthRequired"]["reason"] == "logout"
                break
            assert time.monotonic() < deadline, "no reauthRequired after the logout"
    finally:
        ws.close()
