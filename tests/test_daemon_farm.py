"""A queue a farm can trust: jobs for any free printer, the bed-cleared gate, cancels that
never start the next job, and the CLI's `adahost clear`."""
from __future__ import annotations

from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import (FakePrinters, RunningDaemon, commands_of, gcode_file,
                            two_printer_settings, wait_until)
from typer.testing import CliRunner

from host.cli import _register_commands, app

_register_commands()


def _submit(daemon, part, **params):
    response = daemon.client.post("/api/v1/jobs", params={"filename": part.name, **params},
                                  content=part.read_bytes())
    assert response.status_code == 201, response.text
    return response.json()


def test_any_printer_picks_the_free_one(daemon, printers, tmp_path):
    alpha = printers.latest("alpha")
    alpha.hold_at = 3
    busy = _submit(daemon, gcode_file(tmp_path / "busy.gcode"), printer="alpha")
    daemon.wait_at_gate("alpha", alpha, "heating")  # M109 is line 4
    part = gcode_file(tmp_path / "any.gcode", moves=7)
    anywhere = _submit(daemon, part, printer="any", profile="generic_marlin")
    done = daemon.wait_job(anywhere["id"], "done")
    assert done["printer"] == "beta"  # alpha was busy
    assert printers.latest("beta").executed == commands_of(part)
    alpha.release.set()
    daemon.wait_job(busy["id"], "done")
    unknown = daemon.client.post("/api/v1/jobs", params={"filename": "x.gcode", "printer": "any",
                                                         "profile": "no_such_profile"},
                                 content=part.read_bytes())
    assert unknown.status_code == 400 and "no_such_profile" in unknown.json()["error"]


def test_next_job_waits_for_bed_cleared_and_the_cli_clears_it(daemon, printers, tmp_path):
    first = _submit(daemon, gcode_file(tmp_path / "one.gcode"), printer="alpha")
    second = _submit(daemon, gcode_file(tmp_path / "two.gcode", moves=4), printer="alpha")
    daemon.wait_job(first["id"], "done")
    status = daemon.client.get("/api/v1/printers/alpha").json()
    assert status["queued"] == 1 and daemon.job(second["id"])["state"] == "queued"
    assert daemon.client.get("/api/printer").json()["state"]["flags"]["ready"] is False
    state = ["--url", daemon.url, "--api-key", daemon.key]
    cleared = CliRunner().invoke(app, ["clear", "alpha", *state])
    assert cleared.exit_code == 0 and "bed cleared" in cleared.output
    assert daemon.wait_job(second["id"], "done")["state"] == "done"
    unknown = CliRunner().invoke(app, ["clear", "gamma", *state])
    assert unknown.exit_code != 0 and "gamma" in unknown.output


def test_a_cancel_never_starts_the_next_job(tmp_path):
    printers = FakePrinters()
    settings = two_printer_settings(require_bed_clear=False)  # even with the gate off
    d = RunningDaemon(settings, tmp_path / "s", session_factory=printers)
    try:
        wait_until(lambda: d.station.workers["alpha"].link == "idle", what="alpha connected")
        session = printers.latest("alpha")
        session.hold_at = 4
        first = _submit(d, gcode_file(tmp_path / "one.gcode"), printer="alpha")
        second = _submit(d, gcode_file(tmp_path / "two.gcode", moves=4), printer="alpha")
        d.wait_at_gate("alpha", session)
        assert d.client.post(f"/api/v1/jobs/{first['id']}/cancel").status_code == 200
        assert d.wait_job(first["id"], "cancelled")["state"] == "cancelled"
        wait_until(lambda: not d.station.workers["alpha"].bed_clear, what="bed marked")
        assert d.job(second["id"])["state"] == "queued"
        assert d.client.get("/api/v1/printers/alpha").json()["state"] == "idle"
        d.client.post("/api/v1/printers/alpha/clear").raise_for_status()
        assert d.wait_job(second["id"], "done")["state"] == "done"
    finally:
        d.close()


def test_a_done_job_with_the_gate_off_lets_the_next_start(tmp_path):
    printers = FakePrinters()
    d = RunningDaemon(two_printer_settings(require_bed_clear=False), tmp_path / "s",
                      session_factory=printers)
    try:
        first = _submit(d, gcode_file(tmp_path / "one.gcode"), printer="alpha")
        second = _submit(d, gcode_file(tmp_path / "two.gcode", moves=4), printer="alpha")
        assert d.wait_job(second["id"], "done")["state"] == "done"
        assert d.job(first["id"])["state"] == "done"
    finally:
        d.close()


def test_pause_resume_and_cancel_send_the_profile_scripts(daemon, printers, tmp_path):
    from host.daemon.scripts import HeadPosition, render

    session = printers.latest("alpha")
    session.hold_at = 12
    job = _submit(daemon, gcode_file(tmp_path / "p.gcode", moves=60), printer="alpha")
    daemon.wait_at_gate("alpha", session)
    assert daemon.client.post("/api/job", json={"command": "pause",
                                                "action": "pause"}).status_code == 204
    assert daemon.wait_job(job["id"], "paused")["state"] == "paused"
    paused = list(session.commands)
    assert "G1 E-2 F2400" in paused and not any(c.startswith("M104 S0") for c in paused)
    lift = next(c for c in paused if c.startswith("G1 Z"))
    # the lift is absolute, 5 mm over the highest Z sent, inside the volume
    machine = daemon.station.workers["alpha"].profile.machine
    assert 0 < float(lift.split()[1][1:]) <= machine.max_z
    assert daemon.client.post("/api/job", json={"command": "pause",
                                                "action": "resume"}).status_code == 204
    resumed = session.commands[len(paused):]
    # back over the part where the pause found it (the fake runs every line it is sent)
    last_xy = next(c for c in reversed(session.executed[:12]) if c.startswith("G1 X"))
    x, y = last_xy.split()[1:3]
    assert f"G1 {x} {y} F6000" in resumed and "G1 E2 F2400" in resumed
    session.hold_at = None
    assert daemon.client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 200
    assert daemon.wait_job(job["id"], "cancelled")["state"] == "cancelled"
    cancel = session.commands[len(paused) + len(resumed):]
    assert cancel[:2] == ["M104 S0", "M140 S0"] and "M84" in cancel
    # a profile's own script replaces the default, placeholders filled in
    profile = daemon.station.workers["alpha"].profile
    custom = profile.model_copy(update={"scripts": profile.scripts.model_copy(
        update={"cancel_gcode": ["M104 S0", "G1 Z{lift_z}"]})})
    assert render(custom, "cancel", HeadPosition(z=machine.max_z - 1,
                                                 highest_z=machine.max_z - 1)) == [
        "M104 S0", f"G1 Z{machine.max_z:g}"]  # never past the top of the volume


def test_m112_reports_error_at_once_until_reconnected(daemon, printers, tmp_path):
    first = printers.latest("alpha")
    first.hold_at = 5
    job = _submit(daemon, gcode_file(tmp_path / "e.gcode"), printer="alpha")
    daemon.wait_at_gate("alpha", first)
    assert daemon.client.post("/api/printer/command", json={"command": "M112"}).status_code == 204
    # at once, no wait: the answer right after the command already says Error
    assert daemon.client.get("/api/connection").json()["current"]["state"].startswith("Error")
    failed = daemon.wait_job(job["id"], "failed")
    assert "M112" in failed["reason"]
    wait_until(lambda: first.closed, what="the port closed after the emergency stop")
    assert daemon.client.get("/api/connection").json()["current"]["state"].startswith("Error")
    assert daemon.client.get("/api/printer").status_code == 409  # not operational
    assert daemon.client.post("/api/connection", json={"command": "connect"}).status_code == 204
    wait_until(lambda: daemon.station.workers["alpha"].link == "idle", what="reconnected")
    assert daemon.client.get("/api/connection").json()["current"]["state"] == "Operational"


def test_the_log_has_one_line_per_job_start_end_cancel_refusal_and_reconnect(
        daemon, printers, tmp_path, caplog):
    import logging

    caplog.set_level(logging.INFO, logger="adahost")
    session = printers.latest("alpha")
    session.hold_at = 4
    job = _submit(daemon, gcode_file(tmp_path / "logged.gcode"), printer="alpha")
    daemon.wait_at_gate("alpha", session)
    daemon.client.post(f"/api/v1/jobs/{job['id']}/cancel").raise_for_status()
    daemon.wait_job(job["id"], "cancelled")
    assert daemon.client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 409
    daemon.client.post("/printers/beta/api/connection", json={"command": "disconnect"})
    wait_until(lambda: daemon.station.workers["beta"].link == "closed", what="beta closed")
    daemon.client.post("/printers/beta/api/connection", json={"command": "connect"})
    wait_until(lambda: len(printers.sessions["beta"]) >= 2, what="beta reconnected")
    wait_until(lambda: any("printer beta: connected" in r.getMessage() for r in caplog.records),
               what="the reconnect logged")
    lines = [r.getMessage() for r in caplog.records]
    assert all("\n" not in line for line in lines)
    mine = [r.getMessage() for r in caplog.records
            if r.name == "adahost.jobs" and f"job {job['id']} " in r.getMessage()]
    assert [m.split(") ", 1)[1].split(":")[0] for m in mine] == [
        "heating", "cancelling", "cancelled"]
    assert any("refused POST" in line and "409" in line and "already cancelled" in line
               for line in lines)
