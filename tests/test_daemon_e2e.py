"""End to end: the daemon on a real uvicorn server with two simulated printers (`sim://`),
the real PrinterSession and the real slicer, fed exactly as PrusaSlicer feeds OctoPrint.

The simulator's record of what each printer executed is the judge: every line of each job
once, in order. The sim:// ports are opened by the daemon's own sessions; a wrapper around
the simulator's `open` lets the test find each printer's record.
"""
from __future__ import annotations

import pytest
import trimesh
from daemon_helpers import RunningDaemon, commands_of, gcode_file, prusaslicer_upload, wait_until
from host.preheat import heat_commands, preset_targets

from drivers.sim import protocol_sim
from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings

SPEEDUP = 2000
HOST_ONLY = ("M110", "M115", "M105", "M155", "M113")  # what the host adds to keep in touch


@pytest.fixture
def sim_ports(monkeypatch):
    """Every simulated port the daemon opens, keyed by its URL (newest last)."""
    opened: dict[str, list[protocol_sim.Serial]] = {}
    original = protocol_sim.Serial.open

    def recording_open(self):
        original(self)
        opened.setdefault(self.portstr, []).append(self)

    monkeypatch.setattr(protocol_sim.Serial, "open", recording_open)
    return opened


def job_commands(port: protocol_sim.Serial) -> list[str]:
    return [c for c in port.simulator.record.commands() if not c.startswith(HOST_ONLY)]


def settings(um2_port: str, marlin_port: str) -> DaemonSettings:
    return DaemonSettings(server=ServerSettings(max_upload_mb=20), printers=(
        PrinterSettings(name="um2", port=um2_port, profile="ultimaker2plus", preset="uniform"),
        PrinterSettings(name="marlin", port=marlin_port, profile="generic_marlin",
                        reconnect_interval_s=0.2)))


@pytest.fixture
def small_stl(tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(8.0, 6.0, 1.2)).export(path)
    return path


def _daemon(tmp_path, um2_port, marlin_port):
    d = RunningDaemon(settings(um2_port, marlin_port), tmp_path / "state", slicer=None)
    wait_until(lambda: all(w.link == "idle" for w in d.station.workers.values()),
               what="both simulated printers connected")
    return d


def test_prusaslicer_uploads_print_on_two_simulated_printers(tmp_path, sim_ports, small_stl):
    um2, marlin = f"sim://ultimaker2plus?speedup={SPEEDUP}", f"sim://generic_marlin?speedup={SPEEDUP}"
    d = _daemon(tmp_path, um2, marlin)
    try:
        part = gcode_file(tmp_path / "cube.gcode", moves=150)
        stl = prusaslicer_upload(d.client, small_stl, prefix="/printers/um2")
        gcode = prusaslicer_upload(d.client, part, prefix="/printers/marlin")
        assert (stl.status_code, gcode.status_code) == (201, 201)
        assert stl.json()["effectivePrint"] and gcode.json()["effectivePrint"]
        stl_job = d.station.store.list("um2")[0]
        gcode_job = d.station.store.list("marlin")[0]
        for job in (stl_job, gcode_job):
            final = d.wait_job(job.id, "done", "failed", "interrupted", "cancelled")
            assert final["state"] == "done", final["reason"]
        sliced = d.server.state_dir / "gcode" / f"job-{stl_job.id}.gcode"
        assert len(commands_of(sliced)) > 200  # a real sliced part, not an empty job
        # heated while slicing: the preset's targets first, then the job whole
        assert job_commands(sim_ports[um2][-1]) == [*heat_commands(*preset_targets("uniform")),
                                                    *commands_of(sliced)]
        assert job_commands(sim_ports[marlin][-1]) == commands_of(part)
        assert d.job(gcode_job.id)["lines_confirmed"] == len(part.read_text().splitlines())
    finally:
        d.close()


def test_thermal_runaway_on_one_printer_leaves_the_other_printing(tmp_path, sim_ports):
    um2 = f"sim://ultimaker2plus?speedup={SPEEDUP}&runaway_line=40"
    marlin = f"sim://generic_marlin?speedup={SPEEDUP}"
    d = _daemon(tmp_path, um2, marlin)
    try:
        part = gcode_file(tmp_path / "p.gcode", moves=200)
        ids = []
        for name in ("um2", "marlin"):
            r = d.client.post("/api/v1/jobs", params={"filename": part.name, "printer": name},
                              content=part.read_bytes())
            ids.append(r.json()["id"])
        failed = d.wait_job(ids[0], "failed", "done", "interrupted")
        assert failed["state"] == "failed" and "Thermal Runaway" in failed["reason"]
        assert d.wait_job(ids[1], "done", "failed", "interrupted")["state"] == "done"
        assert job_commands(sim_ports[marlin][-1]) == commands_of(part)
        executed = job_commands(sim_ports[um2][-1])
        assert executed == commands_of(part)[:len(executed)]  # in order, nothing past the fault
        assert d.client.get("/api/v1/printers/um2").json()["state"] == "error"
    finally:
        d.close()


def test_unplugged_port_interrupts_the_job_and_the_printer_comes_back(tmp_path, sim_ports):
    um2 = f"sim://ultimaker2plus?speedup={SPEEDUP}"
    marlin = f"sim://generic_marlin?speedup={SPEEDUP}&unplug_line=30"
    d = _daemon(tmp_path, um2, marlin)
    try:
        part = gcode_file(tmp_path / "u.gcode", moves=100)
        r = d.client.post("/api/v1/jobs", params={"filename": part.name, "printer": "marlin"},
                          content=part.read_bytes())
        lost = d.wait_job(r.json()["id"], "interrupted", "failed", "done")
        assert lost["state"] == "interrupted" and "confirmed up to line" in lost["reason"]
        first = job_commands(sim_ports[marlin][0])
        assert first == commands_of(part)[:len(first)]
        assert lost["lines_confirmed"] <= 30
        wait_until(lambda: len(sim_ports[marlin]) >= 2, what="the daemon to reopen the port")
        wait_until(lambda: d.station.workers["marlin"].link == "idle", what="marlin idle again")
    finally:
        d.close()


def test_pause_resume_then_cancel_on_the_simulator(tmp_path, sim_ports):
    um2, marlin = "sim://ultimaker2plus?speedup=20", "sim://generic_marlin?speedup=20"
    d = _daemon(tmp_path, um2, marlin)
    try:
        short = gcode_file(tmp_path / "short.gcode", moves=600, heat=False)  # ~1 s at x20
        r = d.client.post("/api/v1/jobs", params={"filename": short.name, "printer": "um2"},
                          content=short.read_bytes())
        job_id = r.json()["id"]
        wait_until(lambda: (j := d.job(job_id))["state"] == "printing"
                   and j["lines_confirmed"] > 20, what="um2 printing")
        assert d.client.post("/printers/um2/api/job", json={"command": "pause"}
                             ).status_code == 204  # no action: toggle, as OctoPrint does
        assert d.job(job_id)["state"] == "paused"
        assert d.client.get("/printers/um2/api/job").json()["state"] == "Paused"
        assert d.client.post("/printers/um2/api/job", json={"command": "pause"}
                             ).status_code == 204
        assert d.job(job_id)["state"] == "printing"
        assert d.wait_job(job_id, "done", "failed")["state"] == "done"
        executed, job = job_commands(sim_ports[um2][-1]), commands_of(short)
        # every job line once, in order, with the pause and resume scripts (retract, lift,
        # park; back and prime) in one piece where the pause stopped the job
        extra = [i for i, c in enumerate(executed) if c not in set(job)]
        assert extra and extra == list(range(extra[0], extra[0] + len(extra)))
        scripted = executed[extra[0]:extra[-1] + 1]
        assert executed[:extra[0]] + executed[extra[-1] + 1:] == job
        assert scripted[:2] == ["G91", "G1 E-2 F2400"] and scripted[-2:] == ["G1 E2 F2400",
                                                                            "G90"]

        long = gcode_file(tmp_path / "long.gcode", moves=3000, heat=False)  # ~5 s at x20
        r = d.client.post("/api/v1/jobs", params={"filename": long.name, "printer": "marlin"},
                          content=long.read_bytes())
        job_id = r.json()["id"]
        wait_until(lambda: d.job(job_id)["state"] == "printing", what="marlin printing")
        assert d.client.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 200
        final = d.wait_job(job_id, "cancelled", "done", "failed")
        assert final["state"] == "cancelled"
        job = commands_of(long)
        executed = job_commands(sim_ports[marlin][-1])
        confirmed = final["lines_confirmed"] - 1  # line 1 of the file is a comment
        assert 0 < confirmed < len(job) and executed[:confirmed] == job[:confirmed]
    finally:
        d.close()
