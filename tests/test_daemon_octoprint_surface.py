"""The rest of OctoPrint's surface that farm managers and phone apps use: the control panel
(jog, home, temperatures, offsets, extrusion), settings, downloads as attachments, system
commands, printer profiles, and SockJS's long-polling transport a browser falls back to."""
from __future__ import annotations

import json
import time

from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import gcode_file, prusaslicer_upload, wait_until


def test_control_panel_commands_reach_the_printer(daemon, printers):
    session = printers.latest("alpha")
    post = daemon.client.post
    assert post("/api/printer/printhead", json={"command": "jog", "x": 10, "z": -0.5,
                                                "speed": 3000}).status_code == 204
    assert post("/api/printer/printhead", json={"command": "home",
                                                "axes": ["x", "y"]}).status_code == 204
    assert post("/api/printer/printhead", json={"command": "feedrate",
                                                "factor": 0.9}).status_code == 204
    assert post("/api/printer/tool", json={"command": "offset",
                                           "offsets": {"tool0": 5}}).status_code == 204
    assert post("/api/printer/tool", json={"command": "target",
                                           "targets": {"tool0": 200}}).status_code == 204
    assert post("/api/printer/bed", json={"command": "target", "target": 60}).status_code == 204
    assert post("/api/printer/tool", json={"command": "extrude", "amount": 5}).status_code == 204
    assert session.commands == ["G91", "G1 X10 Z-0.5 F3000", "G90", "G28 X Y", "M220 S90",
                                "M104 S205", "M140 S60", "M83", "G1 E5 F300", "M82"]
    temps = daemon.client.get("/api/printer").json()["temperature"]
    assert temps["tool0"]["offset"] == 5
    bad = post("/api/printer/tool", json={"command": "target", "targets": {"tool7": 200}})
    assert bad.status_code == 400 and "tool7" in bad.json()["error"]
    assert post("/api/printer/printhead", json={"command": "jog"}).status_code == 400
    # the second printer's mount talks to the second printer only
    assert post("/printers/beta/api/printer/printhead",
                json={"command": "home", "axes": ["z"]}).status_code == 204
    assert printers.latest("beta").commands == ["G28 Z"]


def test_jogging_is_refused_while_a_job_streams(daemon, printers, tmp_path):
    session = printers.latest("alpha")
    session.hold_at = 3
    prusaslicer_upload(daemon.client, gcode_file(tmp_path / "busy.gcode"))
    daemon.wait_at_gate("alpha", session, "heating")  # M109 is line 4
    refused = daemon.client.post("/api/printer/printhead", json={"command": "jog", "x": 1})
    assert refused.status_code == 409 and "printing" in refused.json()["error"]
    session.release.set()


def test_settings_downloads_commands_and_profiles(daemon, tmp_path):
    changed = daemon.client.post("/api/settings", json={"appearance": {"name": "Farm bay 3"},
                                                        "webcam": {"x": 1}})
    assert changed.status_code == 200 and changed.json()["appearance"]["name"] == "Farm bay 3"
    assert daemon.client.get("/api/settings").json()["appearance"]["name"] == "Farm bay 3"
    part = gcode_file(tmp_path / "cube.gcode")
    prusaslicer_upload(daemon.client, part, print_=False)
    download = daemon.client.get("/downloads/files/local/cube.gcode")
    assert download.status_code == 200 and download.content == part.read_bytes()
    assert download.headers["content-disposition"].startswith("attachment")
    assert "cube.gcode" in download.headers["content-disposition"]
    assert daemon.client.get("/api/system/commands").json() == {"core": [], "custom": []}
    profiles = daemon.client.get("/api/printerprofiles").json()["profiles"]
    assert profiles["generic_marlin"]["current"] is True
    assert profiles["generic_marlin"]["volume"]["height"] > 0


def test_sockjs_info_and_long_polling(daemon):
    info = daemon.client.get("/sockjs/info")
    assert info.status_code == 200 and info.json()["websocket"] is True
    poll = "/printers/beta/sockjs/000/abcdef/xhr"
    assert daemon.client.post(poll).text == "o\n"
    frame = daemon.client.post(poll).text
    assert frame.startswith("a[") and "connected" in json.loads(frame[1:])[0]
    user = daemon.client.post("/printers/beta/api/login", json={"passive": True}).json()
    auth = json.dumps([json.dumps({"auth": f"{user['name']}:{user['session']}"})])
    assert daemon.client.post("/printers/beta/sockjs/000/abcdef/xhr_send",
                              content=auth).status_code == 204
    got = []

    def polled():
        text = daemon.client.post(poll).text  # "a[...]" frames, or "h" after a quiet while
        got.extend(json.loads(text[1:]) if text.startswith("a") else [])
        return any("history" in m for m in got)

    wait_until(polled, what="history over long polling")
    assert daemon.client.post("/sockjs/000/nosuch/xhr_send", content="[]").status_code == 404
    assert daemon.client.get("/printers/gamma/sockjs/info").status_code == 404


def test_sockjs_xhr_streaming(daemon):
    user = daemon.client.post("/api/login", json={"passive": True}).json()
    frames = []
    with daemon.client.stream("POST", "/sockjs/000/streamed/xhr_streaming") as response:
        assert response.status_code == 200
        lines = response.iter_lines()
        assert next(lines) == "h" * 2048 and next(lines) == "o"
        deadline = time.monotonic() + 60  # heartbeats come every 25 s: the check runs
        for line in lines:
            assert time.monotonic() < deadline, "no history over xhr_streaming"
            if not line.startswith("a"):
                continue
            frames.extend(json.loads(line[1:]))
            if any("connected" in f for f in frames) and len(frames) == 1:
                auth = json.dumps([json.dumps({"auth": f"{user['name']}:{user['session']}"})])
                assert daemon.client.post("/sockjs/000/streamed/xhr_send",
                                          content=auth).status_code == 204
            if any("history" in f for f in frames):
                break
    assert "connected" in frames[0] and any("history" in f for f in frames)
