"""The daemon's HTTP API on a real uvicorn server, with fake printer sessions.

These check the daemon's own rules: authentication, upload limits and names, the OctoPrint
answers slicers rely on, busy printers, cancel/pause/resume, and printers that fail alone.
"""
from __future__ import annotations

import os
import stat

import httpx
import pytest
from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import (FakePrinters, RunningDaemon, commands_of, fake_slicer, gcode_file,
                            prusaslicer_upload, two_printer_settings, wait_until)
from host.daemon.worker import SliceFailed


def test_api_key_is_required_and_checked(daemon):
    bare = httpx.Client(base_url=daemon.url)
    missing = bare.get("/api/version")
    assert missing.status_code == 401 and "API key" in missing.json()["error"]
    assert bare.get("/api/v1/printers", headers={"X-Api-Key": "wrong"}).status_code == 403
    assert bare.get("/api/v1/jobs", headers={"Authorization": "Bearer nope"}).status_code == 403
    ok = [bare.get("/api/version", headers={"X-Api-Key": daemon.key}),
          bare.get("/api/version", headers={"Authorization": f"Bearer {daemon.key}"}),
          bare.get("/api/version", params={"apikey": daemon.key})]
    assert [r.status_code for r in ok] == [200, 200, 200]
    key_file = daemon.server.state_dir / "api_key"
    assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
    assert key_file.read_text().strip() == daemon.key


def test_version_answers_like_octoprint(daemon):
    body = daemon.client.get("/api/version").json()
    assert set(body) == {"api", "server", "text"} and body["text"].startswith("OctoPrint ")
    assert daemon.client.get("/api/server").json()["version"] == body["server"]
    settings = daemon.client.get("/api/settings").json()
    assert settings["feature"]["sdSupport"] is False


def test_upload_prints_gcode_exactly_once_in_order(daemon, printers, tmp_path):
    part = gcode_file(tmp_path / "cube.gcode")
    response = prusaslicer_upload(daemon.client, part)
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["effectivePrint"] is True and body["done"] is True
    assert body["files"]["local"]["name"] == "cube.gcode"
    assert response.headers["location"].endswith("/api/files/local/cube.gcode")
    job = daemon.station.store.list("alpha")[0]
    assert daemon.wait_job(job.id, "done", "failed")["state"] == "done"
    assert printers.latest("alpha").executed == commands_of(part)
    assert printers.latest("beta").executed == []


def test_upload_and_print_to_a_busy_printer_is_queued_and_waits_for_the_bed(daemon, printers,
                                                                           tmp_path):
    printers.latest("alpha").hold_at = 3
    first = prusaslicer_upload(daemon.client, gcode_file(tmp_path / "one.gcode"))
    assert first.status_code == 201 and first.json()["effectivePrint"] is True
    daemon.wait_at_gate("alpha", printers.latest("alpha"), "heating")  # M109 is line 4
    two = gcode_file(tmp_path / "two.gcode", moves=5)
    second = prusaslicer_upload(daemon.client, two)
    assert second.status_code == 201, second.text
    body = second.json()
    assert body["queued"] is True and body["effectivePrint"] is False
    assert daemon.job(body["job"])["state"] == "queued"
    state = daemon.client.get("/api/job").json()
    assert state["state"] == "Printing" and state["job"]["file"]["name"] == "one.gcode"
    printers.latest("alpha").release.set()
    daemon.wait_job(first.json()["job"], "done")
    # the part is on the bed: the queued job waits until someone clears it
    wait_until(lambda: not daemon.station.workers["alpha"].bed_clear, what="bed not clear")
    assert daemon.job(body["job"])["state"] == "queued"
    assert daemon.client.post("/api/printer/bed/clear").json()["bedClear"] is True
    assert daemon.wait_job(body["job"], "done")["state"] == "done"
    assert printers.latest("alpha").executed[-len(commands_of(two)):] == commands_of(two)


def test_oversized_upload_is_413(daemon, tmp_path):
    big = tmp_path / "big.gcode"
    big.write_bytes(b"G1 X1 Y1\n" * 150_000)  # 1.35 MB against a 1 MB limit
    response = prusaslicer_upload(daemon.client, big)
    assert response.status_code == 413 and "limit" in response.json()["error"]
    raw = daemon.client.post("/api/v1/jobs", params={"filename": "big.gcode"},
                             content=big.read_bytes())
    assert raw.status_code == 413
    assert not list((daemon.server.state_dir / "uploads").rglob("big*"))


@pytest.mark.parametrize("name, folder", [
    ("../../escape.gcode", ""),
    ("..\\..\\escape.gcode", ""),
    ("/etc/escape.gcode", ""),
])
def test_file_names_never_leave_the_upload_folder(daemon, tmp_path, name, folder):
    part = gcode_file(tmp_path / "x.gcode", moves=2)
    with part.open("rb") as fh:
        response = daemon.client.post("/api/files/local", files={"file": (name, fh)},
                                      data={"print": "false", "path": folder})
    assert response.status_code == 201, response.text
    uploads = (daemon.server.state_dir / "uploads").resolve()
    stored = [p.resolve() for p in uploads.rglob("*.gcode")]
    assert stored == [uploads / "escape.gcode"]
    assert not (daemon.server.state_dir / "escape.gcode").exists()
    assert not (tmp_path / "escape.gcode").exists()


def test_folder_traversal_is_refused(daemon, tmp_path):
    part = gcode_file(tmp_path / "x.gcode", moves=2)
    with part.open("rb") as fh:
        response = daemon.client.post("/api/files/local", files={"file": ("x.gcode", fh)},
                                      data={"path": "../../outside"})
    assert response.status_code == 400 and "leaves the upload folder" in response.json()["error"]


def test_malformed_requests_get_json_4xx(daemon):
    cases = [
        daemon.client.post("/api/job", json={"command": "explode"}),
        daemon.client.post("/api/job", content=b"{not json", headers={"content-type":
                                                                     "application/json"}),
        daemon.client.post("/api/files/local", data={"print": "true"}),
        daemon.client.post("/api/printer/command", json={}),
        daemon.client.get("/api/v1/jobs/not-a-number"),
        daemon.client.get("/api/v1/jobs/999"),
        daemon.client.post("/api/v1/jobs", params={"filename": "part.exe"}, content=b"x"),
        daemon.client.get("/api/v1/printers/nobody"),
        daemon.client.get("/api/files/sdcard"),
    ]
    assert [r.status_code for r in cases] == [400, 400, 400, 400, 400, 404, 415, 404, 404]
    assert all(isinstance(r.json()["error"], str) and r.json()["error"] for r in cases)


def test_cancel_mid_print(daemon, printers, tmp_path):
    session = printers.latest("alpha")
    session.hold_at = 10
    part = gcode_file(tmp_path / "long.gcode", moves=200)
    job = daemon.client.post("/api/v1/jobs", params={"filename": part.name, "printer": "alpha"},
                             content=part.read_bytes()).json()
    daemon.wait_at_gate("alpha", session)
    assert daemon.client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 200
    final = daemon.wait_job(job["id"], "cancelled", "done")
    assert final["state"] == "cancelled" and final["lines_confirmed"] == 10
    assert session.executed == commands_of(part)[:len(session.executed)]
    assert len(session.executed) < len(commands_of(part))
    again = daemon.client.post(f"/api/v1/jobs/{job['id']}/cancel")
    assert again.status_code == 409


def test_pause_and_resume_mid_print_through_octoprint(daemon, printers, tmp_path):
    session = printers.latest("alpha")
    session.hold_at = 12
    part = gcode_file(tmp_path / "p.gcode", moves=60)
    assert prusaslicer_upload(daemon.client, part).status_code == 201
    daemon.wait_at_gate("alpha", session)
    pause = daemon.client.post("/api/job", json={"command": "pause", "action": "pause"})
    assert pause.status_code == 204
    assert daemon.client.get("/api/job").json()["state"] == "Paused"
    session.release.set()
    wait_until(session.waiting_paused.is_set, what="the session to hold at the pause")
    executed_while_paused = len(session.executed)
    job_id = daemon.station.store.list("alpha")[0].id
    assert daemon.job(job_id)["state"] == "paused"
    assert daemon.client.post("/api/job", json={"command": "pause", "action": "toggle"}
                              ).status_code == 204
    assert daemon.wait_job(job_id, "done")["lines_total"] == len(part.read_text().splitlines())
    assert executed_while_paused == 11  # line 1 is a comment: 12 lines, 11 commands
    assert session.executed == commands_of(part)


def test_two_printers_stream_independently(daemon, printers, tmp_path):
    a, b = printers.latest("alpha"), printers.latest("beta")
    a.hold_at = 5
    part_a = gcode_file(tmp_path / "a.gcode", moves=30)
    part_b = gcode_file(tmp_path / "b.gcode", moves=45)
    assert prusaslicer_upload(daemon.client, part_a).status_code == 201
    daemon.wait_at_gate("alpha", a)
    assert prusaslicer_upload(daemon.client, part_b, prefix="/printers/beta").status_code == 201
    job_b = daemon.station.store.list("beta")[0]
    assert daemon.wait_job(job_b.id, "done")["state"] == "done"  # while alpha is held
    a.release.set()
    job_a = daemon.station.store.list("alpha")[0]
    assert daemon.wait_job(job_a.id, "done")["state"] == "done"
    assert a.executed == commands_of(part_a) and b.executed == commands_of(part_b)


def test_a_printer_that_faults_leaves_the_other_printing(daemon, printers, tmp_path):
    a, b = printers.latest("alpha"), printers.latest("beta")
    a.fault_at = (8, "printer_error", "Error:Thermal Runaway, system stopped! Heater_ID: 0")
    b.hold_at = 4
    part = gcode_file(tmp_path / "both.gcode", moves=30)
    ids = {}
    for name in ("alpha", "beta"):
        r = daemon.client.post("/api/v1/jobs", params={"filename": part.name, "printer": name},
                               content=part.read_bytes())
        assert r.status_code == 201
        ids[name] = r.json()["id"]
    failed = daemon.wait_job(ids["alpha"], "failed")
    assert "Thermal Runaway" in failed["reason"] and "line 8" in failed["reason"]
    b.release.set()
    assert daemon.wait_job(ids["beta"], "done")["state"] == "done"
    assert b.executed == commands_of(part)
    status = daemon.client.get("/api/v1/printers/alpha").json()
    assert status["state"] == "error" and "Thermal Runaway" in status["error"]
    assert daemon.client.get("/api/printer").status_code == 409  # alpha is the default


def test_stl_job_is_sliced_then_printed(daemon, printers, example_stl):
    r = daemon.client.post("/api/v1/jobs", params={"filename": "bracket.stl", "printer": "beta"},
                           content=example_stl.read_bytes())
    assert r.status_code == 201 and r.json()["kind"] == "stl"
    done = daemon.wait_job(r.json()["id"], "done", "failed")
    assert done["state"] == "done", done["reason"]
    executed = printers.latest("beta").executed
    # the preset's targets went to the printer before slicing, then the job ran whole
    assert executed == ["M140 S60", "M104 S200",
                        *commands_of(daemon.server.state_dir / "gcode" / f"job-{done['id']}.gcode")]


def test_the_printer_heats_while_an_stl_is_sliced_and_cools_when_slicing_fails(tmp_path,
                                                                               example_stl):
    seen_while_slicing = []

    def slicer(request, cancel):
        seen_while_slicing.append(list(printers.latest("alpha").executed))
        if request.source.read_bytes().startswith(b"broken"):
            raise SliceFailed("the part does not fit")
        fake_slicer(request, cancel)

    printers = FakePrinters()
    d = RunningDaemon(two_printer_settings(), tmp_path / "state", session_factory=printers,
                      slicer=slicer)
    try:
        wait_until(lambda: d.station.workers["alpha"].link == "idle", what="alpha connected")
        good = d.client.post("/api/v1/jobs", params={"filename": "a.stl", "printer": "alpha"},
                             content=example_stl.read_bytes()).json()["id"]
        assert d.wait_job(good, "done", "failed")["state"] == "done"
        assert d.client.post("/api/v1/printers/alpha/clear").status_code == 200
        bad = d.client.post("/api/v1/jobs", params={"filename": "b.stl", "printer": "alpha"},
                            content=b"broken" + example_stl.read_bytes()).json()["id"]
        failed = d.wait_job(bad, "failed", "done")
    finally:
        d.close()
    assert seen_while_slicing[0] == ["M140 S60", "M104 S200"]
    assert failed["state"] == "failed" and "does not fit" in failed["reason"]
    executed = printers.latest("alpha").executed
    assert executed[-4:] == ["M140 S60", "M104 S200", "M104 S0", "M140 S0"]


def test_bad_preset_override_is_refused_at_submit(daemon, example_stl):
    r = daemon.client.post("/api/v1/jobs", params={"filename": "b.stl", "set": "infil=0.2"},
                           content=example_stl.read_bytes())
    assert r.status_code == 400 and "infil" in r.json()["error"]
    assert daemon.station.store.list() == []


def test_printer_status_and_commands(daemon, printers):
    status = daemon.client.get("/api/v1/printers").json()
    assert [p["name"] for p in status] == ["alpha", "beta"]
    assert all(p["state"] == "idle" and p["temperature"]["hotend"] == 21.0 for p in status)
    octo = daemon.client.get("/api/printer", params={"history": "true", "limit": 5}).json()
    assert octo["temperature"]["tool0"] == {"actual": 21.0, "target": 0.0, "offset": 0}
    assert octo["state"]["flags"]["ready"] is True and len(octo["temperature"]["history"]) == 1
    sent = daemon.client.post("/api/printer/command", json={"commands": ["M105", "M115"]})
    assert sent.status_code == 204
    assert printers.latest("alpha").commands == ["M105", "M115"]
    conn = daemon.client.get("/printers/beta/api/connection").json()
    assert conn["current"] == {"state": "Operational", "port": "fake://b", "baudrate": 115200,
                               "printerProfile": "generic_marlin"}


def test_delete_refuses_an_active_job_and_removes_a_finished_one(daemon, printers, tmp_path):
    session = printers.latest("beta")
    session.hold_at = 6
    part = gcode_file(tmp_path / "d.gcode")
    job = daemon.client.post("/api/v1/jobs", params={"filename": part.name, "printer": "beta"},
                             content=part.read_bytes()).json()
    daemon.wait_at_gate("beta", session)
    assert daemon.client.delete(f"/api/v1/jobs/{job['id']}").status_code == 409
    assert daemon.client.post(f"/api/v1/jobs/{job['id']}/pause").json()["state"] == "paused"
    assert daemon.client.post(f"/api/v1/jobs/{job['id']}/resume").json()["state"] == "printing"
    session.release.set()
    daemon.wait_job(job["id"], "done")
    assert daemon.client.delete(f"/api/v1/jobs/{job['id']}").status_code == 204
    assert daemon.client.get(f"/api/v1/jobs/{job['id']}").status_code == 404


def test_upload_to_an_offline_printer_is_stored_but_not_started(tmp_path):
    printers = FakePrinters()
    printers.setup["alpha"] = lambda s: setattr(s, "connect_error", "unplugged")
    d = RunningDaemon(two_printer_settings(), tmp_path / "s", session_factory=printers)
    try:
        response = prusaslicer_upload(d.client, gcode_file(tmp_path / "later.gcode"))
        assert response.status_code == 201
        assert response.json()["effectivePrint"] is False
        assert d.station.store.list() == []
        listed = d.client.get("/api/files").json()["files"]
        assert [f["name"] for f in listed] == ["later.gcode"]
        assert d.client.get("/api/job").json()["state"] == "Offline"
    finally:
        d.close()


def test_select_then_start_through_octoprint(daemon, printers, tmp_path):
    part = gcode_file(tmp_path / "sel.gcode", moves=8)
    assert prusaslicer_upload(daemon.client, part, print_=False).status_code == 201
    assert daemon.station.store.list() == []
    selected = daemon.client.post("/api/files/local/sel.gcode", json={"command": "select"})
    assert selected.status_code == 204
    assert daemon.client.get("/api/job").json()["job"]["file"]["name"] == "sel.gcode"
    assert daemon.client.post("/api/job", json={"command": "start"}).status_code == 204
    job = daemon.station.store.list("alpha")[0]
    daemon.wait_job(job.id, "done")
    assert printers.latest("alpha").executed == commands_of(part)
    download = daemon.client.get("/downloads/files/local/sel.gcode")
    assert download.status_code == 200 and download.content == part.read_bytes()


def test_same_name_twice_through_v1_keeps_both_files(daemon, printers, tmp_path):
    printers.latest("beta").hold_at = 2
    (tmp_path / "first").mkdir()
    first = gcode_file(tmp_path / "first" / "same.gcode", moves=3)
    second = gcode_file(tmp_path / "same.gcode", moves=9)
    names = []
    for part in (first, second):
        r = daemon.client.post("/api/v1/jobs", params={"filename": "same.gcode",
                                                        "printer": "beta"},
                               content=part.read_bytes())
        names.append(r.json()["name"])
    assert names == ["same.gcode", "same-2.gcode"]
    uploads = daemon.server.state_dir / "uploads"
    assert (uploads / "same.gcode").read_bytes() == first.read_bytes()
    assert (uploads / "same-2.gcode").read_bytes() == second.read_bytes()
    printers.latest("beta").release.set()
