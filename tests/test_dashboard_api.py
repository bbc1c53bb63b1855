"""The dashboard's server side: the page and its files, sign-in, trusted networks, and the
API routes it uses (controls, terminal, queue order, moves, history, layers, estimates), on a
real uvicorn server with fake printer sessions. The page itself is driven in a browser by
test_dashboard_browser.py.
"""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

import httpx
import pytest
from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import RunningDaemon, gcode_file, two_printer_settings

from host.config import ConfigError
from host.daemon.dashboard import STATIC_DIR
from host.daemon.settings import DaemonSettings, ServerSettings, load_daemon_settings

ROOT = Path(__file__).resolve().parent.parent
FIRST_LOAD_LIMIT = 300 * 1024


def test_the_page_and_its_files_need_no_key_but_the_api_does(daemon):
    bare = httpx.Client(base_url=daemon.url)
    page = bare.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert 'data-testid="api-key-input"' in page.text
    for name in re.findall(r'(?:src|href)="/ui/([^"]+)"', page.text):
        assert bare.get(f"/ui/{name}").status_code == 200, name
    assert bare.get("/ui/missing.js").json() == {"error": "Not Found"}
    assert bare.get("/api/v1/printers").status_code == 401
    assert bare.get("/ui-session").json() == {"signed_in": False, "trusted": False,
                                              "key": "missing"}
    wrong = bare.get("/ui-session", headers={"X-Api-Key": "nope"})
    assert wrong.status_code == 200 and wrong.json()["key"] == "wrong"
    assert bare.get("/ui-session", headers={"X-Api-Key": daemon.key}).json()["signed_in"]


def test_every_test_hook_of_the_issue_is_in_the_page():
    html = (STATIC_DIR / "index.html").read_text()
    hooks = ("printer-card", "printer-state", "hotend-temp", "bed-temp", "job-progress",
             "job-layer", "upload-input", "upload-start", "queue-list", "history-list",
             "cancel-job", "emergency-stop", "temp-chart", "layer-view", "terminal-input",
             "terminal-log", "api-key-input")
    missing = [h for h in hooks if f'data-testid="{h}"' not in html]
    assert not missing
    assert "node.dataset.printer = name" in (STATIC_DIR / "cards.js").read_text()


def test_first_load_stays_under_300_kb():
    html = (STATIC_DIR / "index.html").read_text()
    css_js = set(re.findall(r'(?:src|href)="/ui/([^"]+)"', html))
    # the modules main.js imports, and theirs
    todo = ["main.js"]
    while todo:
        name = todo.pop()
        css_js.add(name)
        todo += [m for m in re.findall(r'from "\./([^"]+)"', (STATIC_DIR / name).read_text())
                 if m not in css_js]
    total = len(html.encode()) + sum((STATIC_DIR / n).stat().st_size for n in css_js)
    assert total < FIRST_LOAD_LIMIT, f"{total} bytes"
    # nothing from the internet: a station has none
    for n in css_js | {"index.html"}:
        text = (STATIC_DIR / n).read_text().replace('xmlns="http://www.w3.org/2000/svg"', "")
        assert not re.search(r"https?://", text), n


def test_the_static_files_are_package_data():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data = project["tool"]["setuptools"]["package-data"]["host.daemon"]
    assert "static/*" in data
    assert "selenium" in " ".join(project["project"]["optional-dependencies"]["test"])


def test_trusted_networks_are_off_by_default_and_checked(tmp_path):
    assert ServerSettings().trusted_networks == ()
    good = tmp_path / "ok.toml"
    good.write_text('[server]\ntrusted_networks = ["127.0.0.0/8"]\n')
    assert str(load_daemon_settings(good).server.trusted_networks[0]) == "127.0.0.0/8"
    bad = tmp_path / "bad.toml"
    bad.write_text('[server]\ntrusted_networks = ["127.0.0.300/8"]\n')
    with pytest.raises(ConfigError, match="trusted_networks"):
        load_daemon_settings(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text('[server]\ntrusted_network = ["127.0.0.0/8"]\n')
    with pytest.raises(ConfigError, match="trusted_network: unknown key"):
        load_daemon_settings(typo)


def test_a_trusted_network_needs_no_key(tmp_path, printers):
    base = two_printer_settings()
    settings = DaemonSettings(server=ServerSettings(trusted_networks=("127.0.0.0/8",)),
                              printers=base.printers)
    d = RunningDaemon(settings, tmp_path / "state", session_factory=printers)
    try:
        bare = httpx.Client(base_url=d.url)
        assert bare.get("/api/v1/printers").status_code == 200
        assert bare.get("/ui-session").json()["signed_in"] is True
    finally:
        d.close()


def test_controls_send_gcode_and_moves_are_refused_while_a_job_runs(daemon, printers, tmp_path):
    session = printers.latest("alpha")
    post = lambda body: daemon.client.post("/api/v1/printers/alpha/control", json=body)  # noqa
    assert post({"action": "temperature", "heater": "hotend", "target": 210}).status_code == 202
    assert post({"action": "jog", "x": 10, "z": -0.5}).status_code == 202
    assert post({"action": "extrude", "amount": -2}).status_code == 202
    assert post({"action": "fan", "speed": 50}).status_code == 202
    assert post({"action": "home", "axes": "xy"}).status_code == 202
    assert post({"action": "motors_off"}).status_code == 202
    assert session.commands == ["M104 S210", "G91", "G1 X10 Z-0.5 F1800", "G90", "M83",
                                "G1 E-2 F600", "M82", "M106 S128", "G28 X Y", "M84"]
    assert post({"action": "temperature", "heater": "hotend", "target": 999}).status_code == 400
    assert post({"action": "jog"}).status_code == 400
    assert post({"action": "dance"}).status_code == 400
    session.hold_at = 5
    job = daemon.client.post("/api/v1/jobs", params={"filename": "a.gcode", "printer": "alpha"},
                             content=gcode_file(tmp_path / "a.gcode").read_bytes()).json()
    assert session.held.wait(20)
    refused = post({"action": "jog", "x": 1})
    assert refused.status_code == 409 and "spoil" in refused.json()["error"]
    assert post({"action": "temperature", "heater": "bed", "target": 65}).status_code == 202
    stop = daemon.client.post("/api/v1/printers/alpha/emergency-stop")
    assert stop.status_code == 202
    daemon.wait_job(job["id"], "cancelled", "failed", "interrupted")
    assert "M140 S65" in session.commands and "G1 X1 F1800" not in session.commands


def test_the_terminal_shows_commands_and_the_firmwares_replies(daemon, printers):
    session = printers.latest("beta")
    sent = daemon.client.post("/api/v1/printers/beta/terminal", json={"command": "M114"})
    assert sent.status_code == 202 and sent.json()["text"] == "M114"
    assert session.commands == ["M114"]
    # the session's hook was set by the terminal: what the firmware says comes back
    from drivers.printer import LogLine

    session.on_log(LogLine("info", "X:0.00 Y:0.00 Z:0.00 E:0.00 Count X:0 Y:0 Z:0"))
    lines = daemon.client.get("/api/v1/printers/beta/terminal").json()
    assert [(e["direction"], e["text"][:6]) for e in lines] == [("sent", "M114"),
                                                                 ("received", "X:0.00")]
    after = daemon.client.get("/api/v1/printers/beta/terminal",
                              params={"after": lines[0]["seq"]}).json()
    assert [e["direction"] for e in after] == ["received"]
    assert daemon.client.post("/api/v1/printers/beta/terminal",
                              json={"command": "M105\nG28"}).status_code == 400


def test_the_temperature_log_keeps_readings_and_serves_them(daemon, printers):
    log = daemon.station.temperature_log
    log.sample()
    readings = daemon.client.get("/api/v1/printers/alpha/temperatures").json()
    assert readings and readings[-1]["hotend"] == 21.0
    since = daemon.client.get("/api/v1/printers/alpha/temperatures",
                              params={"since": readings[-1]["time"]}).json()
    assert since == []


def queued(daemon, printer, tmp_path, n):
    ids = []
    for i in range(n):
        path = gcode_file(tmp_path / f"{printer}{i}.gcode", moves=5)
        ids.append(daemon.client.post("/api/v1/jobs", params={"filename": path.name,
                                                             "printer": printer},
                                      content=path.read_bytes()).json()["id"])
    return ids


@pytest.fixture
def no_bed_gate(tmp_path, printers):
    """A daemon whose printers start the next job without waiting for "bed clear"."""
    d = RunningDaemon(two_printer_settings(require_bed_clear=False), tmp_path / "state",
                      session_factory=printers)
    yield d
    d.close()


def test_queue_reorder_and_move_to_another_printer(no_bed_gate, printers, tmp_path):
    daemon = no_bed_gate
    alpha = printers.latest("alpha")
    alpha.hold_at = 3  # the first job holds the printer; the rest wait in its queue
    first, *waiting = queued(daemon, "alpha", tmp_path, 4)
    assert alpha.held.wait(20)
    order = [j["id"] for j in daemon.client.get("/api/v1/printers/alpha/queue").json()]
    assert order == waiting
    new_order = waiting[::-1]
    put = daemon.client.put("/api/v1/printers/alpha/queue", json={"jobs": new_order})
    assert put.status_code == 200 and [j["id"] for j in put.json()] == new_order
    stale = daemon.client.put("/api/v1/printers/alpha/queue", json={"jobs": new_order[:2]})
    assert stale.status_code == 409
    later = queued(daemon, "alpha", tmp_path, 1)[0]  # a new job still queues last
    order = [j["id"] for j in daemon.client.get("/api/v1/printers/alpha/queue").json()]
    assert order == new_order + [later]
    moved = daemon.client.post(f"/api/v1/jobs/{new_order[0]}/move", json={"printer": "beta"})
    assert moved.status_code == 200 and moved.json()["printer"] == "beta"
    daemon.wait_job(new_order[0], "done")
    assert daemon.client.post(f"/api/v1/jobs/{first}/move",
                              json={"printer": "beta"}).status_code == 409
    alpha.release.set()
    for job_id in (new_order[1], new_order[2], later):
        daemon.wait_job(job_id, "done")
    history = daemon.client.get("/api/v1/ui/history").json()
    started = {j["id"]: j["started"] for j in history}
    assert started[new_order[1]] < started[new_order[2]] < started[later]


def test_history_and_print_again(daemon, printers, tmp_path):
    path = tmp_path / "part.gcode"
    path.write_text(";Filament used: 1.25m\nG28\nG1 X1 E1\n")
    job = daemon.client.post("/api/v1/jobs", params={"filename": path.name, "printer": "beta"},
                             content=path.read_bytes()).json()
    daemon.wait_job(job["id"], "done")
    entry = next(j for j in daemon.client.get("/api/v1/ui/history").json()
                 if j["id"] == job["id"])
    assert entry["filament_m"] == 1.25 and entry["duration_s"] >= 0
    again = daemon.client.post(f"/api/v1/jobs/{job['id']}/again")
    assert again.status_code == 201 and again.json()["name"] == "part.gcode"
    status = daemon.client.get("/api/v1/printers/beta").json()
    assert status["bed_clear"] is False  # the part is still on the bed: it waits
    assert daemon.client.post("/api/v1/printers/beta/clear").status_code == 200
    daemon.wait_job(again.json()["id"], "done")
    assert printers.latest("beta").executed.count("G28") == 2


def test_layers_of_a_job_as_compact_toolpaths(daemon, printers, tmp_path):
    lines = ["G28", "G92 E0"]
    for n in range(3):
        lines += [f";LAYER:{n}", f"G0 Z{0.2 * (n + 1):.1f}", "G0 X10 Y10", ";TYPE:WALL-OUTER",
                  f"G1 X20 Y10 E{3 * n + 1}", f"G1 X20 Y20 E{3 * n + 2}", ";TYPE:FILL",
                  f"G1 X10 Y20 E{3 * n + 3}", "G0 X0 Y0"]
    path = tmp_path / "layers.gcode"
    path.write_text("\n".join(lines) + "\n")
    job = daemon.client.post("/api/v1/jobs", params={"filename": path.name, "printer": "alpha"},
                             content=path.read_bytes()).json()
    daemon.wait_job(job["id"], "done")
    summary = daemon.client.get(f"/api/v1/jobs/{job['id']}/layers").json()
    assert summary["count"] == 3 and summary["layers"] == [0, 1, 2]
    assert summary["z"] == [0.2, 0.4, 0.6] and summary["bounds"] == [10.0, 10.0, 20.0, 20.0]
    layer = daemon.client.get(f"/api/v1/jobs/{job['id']}/layers/1").json()
    assert layer["z"] == 0.4
    # the wall from (10,10) to (20,20) in one polyline, the fill on from where it ended
    assert layer["paths"] == [[1, [10.0, 10.0, 20.0, 10.0, 20.0, 20.0]], [3, [20.0, 20.0, 10.0, 20.0]]]
    assert daemon.client.get(f"/api/v1/jobs/{job['id']}/layers/3").status_code == 404


def test_an_upload_is_estimated_and_printed_from_the_stored_file(daemon, printers, tmp_path):
    import trimesh

    stl = tmp_path / "cube.stl"
    trimesh.creation.box(extents=(10.0, 10.0, 2.0)).export(stl)
    up = daemon.client.post("/api/v1/ui/uploads", params={"filename": "cube.stl"},
                            content=stl.read_bytes())
    assert up.status_code == 201 and up.json()["kind"] == "stl"
    name = up.json()["upload"]
    choice = {"printer": "beta", "preset": "paper",
              "overrides": ['strategy="cusp"', "regions=[{z_min = 0.5, z_max = 1.5, delta = 0.02}]"]}
    estimate = daemon.client.post(f"/api/v1/ui/uploads/{name}/estimate", json=choice, timeout=120)
    assert estimate.status_code == 200, estimate.text
    body = estimate.json()
    assert body["estimate"]["layers"] > 5 and body["estimate"]["print_time_s"] > 0
    assert body["estimate"]["filament_m"] > 0 and body["estimate"]["strategy"] == "cusp"
    plot = daemon.client.get(body["plot"])
    assert plot.status_code == 200 and plot.content.lstrip().startswith(b"<?xml")
    bad = daemon.client.post(f"/api/v1/ui/uploads/{name}/estimate",
                             json={**choice, "overrides": ["infil_density=0.2"]}, timeout=120)
    assert bad.status_code == 400 and "infil_density" in bad.json()["error"]
    printed = daemon.client.post(f"/api/v1/ui/uploads/{name}/print", json=choice)
    assert printed.status_code == 201
    job = printed.json()
    assert job["printer"] == "beta" and job["options"]["overrides"] == choice["overrides"]
    daemon.wait_job(job["id"], "done")
    options = daemon.client.get("/api/v1/ui/options").json()
    assert [p["name"] for p in options["printers"]] == ["alpha", "beta"]
    assert "cusp" in options["strategies"] and "paper" in options["presets"]
    import typing

    from slicer.settings import SliceSettings

    support = SliceSettings.model_fields.get("support")  # the supports work's setting
    assert options["supports"] == (list(typing.get_args(support.annotation)) if support else [])


def test_uploads_nobody_printed_are_removed_a_day_after_their_last_use(daemon, printers,
                                                                        tmp_path):
    import os
    import time

    from host.daemon.ui_uploads import UI_FOLDER, UNUSED_TTL_S, plot_path

    body = gcode_file(tmp_path / "part.gcode", heat=False).read_bytes()

    def upload(name: str) -> str:
        r = daemon.client.post("/api/v1/ui/uploads", params={"filename": name}, content=body)
        assert r.status_code == 201, r.text
        return r.json()["upload"]

    unused, printed = upload("unused.gcode"), upload("printed.gcode")
    job = daemon.client.post(f"/api/v1/ui/uploads/{printed}/print", json={"printer": "alpha"})
    assert job.status_code == 201
    daemon.wait_job(job.json()["id"], "done")
    folder = daemon.station.upload_dir / UI_FOLDER
    plot = plot_path(daemon.station.state_dir, folder / unused)
    plot.parent.mkdir(exist_ok=True)
    plot.write_text("<svg/>")  # what an STL's estimate leaves
    recent = upload("recent.gcode")
    assert {p.name for p in folder.iterdir()} == {unused, printed, recent}  # none old yet
    old = time.time() - UNUSED_TTL_S - 60
    for name in (unused, printed):
        os.utime(folder / name, (old, old))
    upload("next.gcode")  # the sweep runs at an upload
    assert {p.name for p in folder.iterdir()} == {printed, recent, "next.gcode"}
    assert not plot.exists()
    assert daemon.client.post(f"/api/v1/ui/uploads/{unused}/estimate",
                              json={"printer": "alpha"}).status_code == 404
    # the printed one is its job's file: the history can print it again
    again = daemon.client.post(f"/api/v1/jobs/{job.json()['id']}/again")
    assert again.status_code == 201, again.text
    assert daemon.client.post("/api/v1/printers/alpha/clear").status_code == 200
    daemon.wait_job(again.json()["id"], "done")
