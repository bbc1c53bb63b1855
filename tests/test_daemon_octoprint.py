"""OctoPrint's connection commands and the answer fields fixed against docs.octoprint.org."""
from __future__ import annotations

from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import gcode_file, wait_until

from host.daemon.store import JobStore


def test_disconnect_closes_the_port_until_connect(daemon, printers):
    first = printers.latest("alpha")
    assert daemon.client.post("/api/connection", json={"command": "disconnect"}).status_code == 204
    wait_until(lambda: daemon.station.workers["alpha"].link == "closed", what="alpha closed")
    assert first.closed
    current = daemon.client.get("/api/connection").json()["current"]
    # OctoPrint names no port or baud rate while closed, and its state text is "Offline"
    assert current == {"state": "Offline", "port": None, "baudrate": None,
                       "printerProfile": "generic_marlin"}
    assert daemon.client.get("/api/printer").status_code == 409
    assert daemon.client.get("/api/v1/printers/beta").json()["state"] == "idle"  # untouched
    assert daemon.client.post("/api/connection", json={"command": "connect"}).status_code == 204
    wait_until(lambda: daemon.station.workers["alpha"].link == "idle", what="alpha reconnected")
    assert len(printers.sessions["alpha"]) == 2 and not printers.latest("alpha").closed


def test_disconnect_is_refused_while_a_job_runs(daemon, printers, tmp_path):
    session = printers.latest("alpha")
    session.hold_at = 5
    part = gcode_file(tmp_path / "busy.gcode")
    job = daemon.client.post("/api/v1/jobs", params={"filename": part.name},
                             content=part.read_bytes()).json()
    daemon.wait_at_gate("alpha", session)
    refused = daemon.client.post("/api/connection", json={"command": "disconnect"})
    assert refused.status_code == 409 and "cancel" in refused.json()["error"]
    session.release.set()
    assert daemon.wait_job(job["id"], "done", "failed")["state"] == "done"
    assert not session.closed


def test_connect_accepts_only_the_offered_options(daemon):
    conn = daemon.client.get("/api/connection").json()
    ok = daemon.client.post("/api/connection", json={
        "command": "connect", "port": conn["options"]["ports"][0],
        "baudrate": conn["options"]["baudrates"][0]})
    assert ok.status_code == 204
    bad = daemon.client.post("/api/connection", json={"command": "connect",
                                                      "port": "/dev/ttyUSB9"})
    assert bad.status_code == 400 and "/dev/ttyUSB9" in bad.json()["error"]
    assert daemon.client.post("/api/connection",
                              json={"command": "fake_ack"}).status_code == 204


def test_job_answer_carries_every_documented_field(daemon):
    job = daemon.client.get("/api/job").json()
    assert set(job) >= {"job", "progress", "state"}
    assert set(job["job"]) == {"file", "estimatedPrintTime", "averagePrintTime",
                               "lastPrintTime", "filament", "user"}
    assert set(job["progress"]) == {"completion", "filepos", "printTime", "printTimeLeft",
                                    "printTimeLeftOrigin"}


def test_recovered_line_never_runs_ahead_of_the_printer(daemon, printers, tmp_path):
    """A hard crash mid-job: what a restart recovers is a line the printer confirmed, and a
    new layer is persisted at once rather than a second later."""
    lines = ["G28", "G92 E0", *(f"G1 X{i} E{i * 0.1:.1f}" for i in range(8)), ";LAYER:1",
             *(f"G1 Y{i} E{i * 0.1:.1f}" for i in range(8))]
    path = tmp_path / "layers.gcode"
    path.write_text("\n".join(lines) + "\n")
    layer_line = lines.index(";LAYER:1") + 1  # where the fake session reports the new layer
    session = printers.latest("alpha")
    session.hold_at = layer_line + 3
    job = daemon.client.post("/api/v1/jobs", params={"filename": path.name},
                             content=path.read_bytes()).json()
    daemon.wait_at_gate("alpha", session)
    stored = lambda: daemon.station.store.get(job["id"]).lines_confirmed  # noqa: E731
    wait_until(lambda: stored() >= layer_line, what="the layer change persisted")
    # a second process opening the record, as a restarted daemon would after a crash
    after_crash = JobStore(daemon.station.store.path)
    try:
        (recovered,) = after_crash.recover()
    finally:
        after_crash.close()
    assert layer_line <= recovered.lines_confirmed <= session.hold_at
    assert f"line {recovered.lines_confirmed} " in recovered.reason
    session.release.set()
