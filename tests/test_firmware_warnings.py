"""Firmware warnings a person should see (drivers/firmware_warnings.py): picked out of what
Marlin prints, tied to the job line that caused them, shown once each by `adahost print`.

The firmware lines here are the real firmware's (Marlin bugfix-2.1.x, tests/test_real_marlin.py
prints them); the simulator now says the same for a cold or too long extrusion."""
from __future__ import annotations

import subprocess
import sys

import pytest

from drivers.firmware_warnings import (FirmwareWarning, WarningTally, describe,
                                       parse_firmware_warning)
from drivers.marlin import MarlinProtocol
from drivers.sim.simulator import Simulator
from marlin_model import numbered

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("line, key", [
    ("echo: cold extrusion prevented", "cold extrusion prevented"),
    ("echo: too long extrusion prevented", "too long extrusion prevented"),
    ('echo:Unknown command: "M9999"', "unknown command M9999"),
    ("echo:T3 Invalid extruder", "invalid extruder"),
])
def test_the_real_firmwares_warnings_are_recognised(line, key):
    found = parse_firmware_warning(line)
    assert found is not None and found[0] == key


@pytest.mark.parametrize("line", ["echo:busy: processing", "ok", " T:20.00 /0.00 B:20.00 /0.00",
                                  "echo:Cold extrudes are disabled (min temp 170C)",
                                  "echo:  M92 X80.00 Y80.00 Z400.00 E500.00", "start"])
def test_other_lines_are_no_warnings(line):
    assert parse_firmware_warning(line) is None


def test_a_tally_keeps_the_first_of_each_kind_and_counts_them():
    tally = WarningTally()
    first = FirmwareWarning("cold extrusion prevented", "cold extrusion prevented: ...", 12,
                            "G1 X1 E1")
    assert tally.add(first)
    assert not tally.add(FirmwareWarning(first.key, first.text, 40, "G1 X2 E2"))
    assert tally.summary() == [{"text": first.text, "line": 12, "command": "G1 X1 E1",
                                "count": 2}]
    assert describe(first) == ("printer warning at line 12 (G1 X1 E1): cold extrusion "
                               "prevented: ...")


def test_the_protocol_ties_a_warning_to_the_line_the_firmware_is_running():
    proto = MarlinProtocol(poll_interval=1e9, flow="conservative")
    proto.connect(0.0)
    proto.bytes_to_send(0.0)
    proto.receive_line("ok", 0.0)
    proto.bytes_to_send(0.0)
    proto.receive_line("FIRMWARE_NAME:Marlin", 0.0)
    proto.receive_line("ok", 0.0)
    proto.start_job(["G92 E0", "; a comment", "G1 X5 E2", "M9999", "G1 X6"])
    assert [c for _, c in numbered(proto.bytes_to_send(0.1))] == [
        "G92 E0", "G1 X5 E2", "M9999", "G1 X6"]
    proto.receive_line("ok", 0.1)  # G92's
    proto.events()
    proto.receive_line("echo: cold extrusion prevented", 0.1)
    proto.receive_line("ok", 0.1)
    proto.receive_line('echo:Unknown command: "M9999"', 0.1)
    warnings = [e for e in proto.events() if isinstance(e, FirmwareWarning)]
    assert [(w.key, w.line, w.command) for w in warnings] == [
        ("cold extrusion prevented", 3, "G1 X5 E2"), ("unknown command M9999", 4, "M9999")]


def test_the_simulator_prevents_cold_and_too_long_extrusion_as_marlin_does():
    sim = Simulator("generic_marlin", boot_time=0.0)
    job = ["M83", "G1 X10 E1 F3000", "M302 P1", "G1 X20 E1", "M302 P0", "G1 X30 E250",
           "M104 S200", "M109 S200", "G1 X40 E1", "G1 X50 E201", "M400", "M302"]
    sim.host_write("".join(f"{line}\n" for line in job).encode(), 0.0)
    sim.run_until(1000.0)
    said = [text for _, way, text in sim.transcript if way == "<" and "xtru" in text]
    assert said == ["echo: cold extrusion prevented", "echo: cold extrusion prevented",
                    "echo: too long extrusion prevented", "echo: too long extrusion prevented",
                    "echo:Cold extrudes are disabled (min temp 170C)"]
    assert [c for c in sim.record.commands()][-1] == "M302"  # every line ran


def test_adahost_print_shows_each_warning_once_with_its_line(tmp_path):
    job = tmp_path / "cold.gcode"
    job.write_text("M83\n" + "".join(f"G1 X{i} E0.5 F3000\n" for i in range(1, 11)) + "M9999\n")
    done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(job), "--port",
                           "sim://generic_marlin?speedup=50"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    cold = [line for line in lines if line.startswith("adahost: printer warning") and "cold" in line]
    assert cold == ["adahost: printer warning at line 2 (G1 X1 E0.5 F3000): cold extrusion "
                    "prevented: the hotend is below its minimum extrusion temperature, so the "
                    "move ran without extruding"]
    assert "adahost: cold extrusion prevented: 10 times in this job" in lines
    assert any(line.startswith('adahost: printer warning at line 12 (M9999): unknown command')
               for line in lines), lines
    assert done.stdout.strip().startswith("adahost: done: 12 lines")


def test_the_daemon_keeps_the_warnings_in_the_job_record(tmp_path):
    from daemon_helpers import RunningDaemon, wait_until

    from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings

    settings = DaemonSettings(server=ServerSettings(max_upload_mb=5), printers=(
        PrinterSettings(name="marlin", port="sim://generic_marlin?speedup=500",
                        profile="generic_marlin"),))
    d = RunningDaemon(settings, tmp_path / "state", slicer=None)
    try:
        wait_until(lambda: d.station.workers["marlin"].link == "idle", what="printer connected")
        job = "M83\n" + "".join(f"G1 X{i} E0.5 F3000\n" for i in range(1, 31)) + "M9999\n"
        r = d.client.post("/api/v1/jobs", params={"filename": "cold.gcode", "printer": "marlin"},
                          content=job.encode())
        final = d.wait_job(r.json()["id"], "done", "failed", "interrupted", "cancelled")
    finally:
        d.close()
    assert final["state"] == "done", final["reason"]  # warnings never stop the job
    by_text = {w["text"].split(":")[0]: w for w in final["warnings"]}
    assert by_text["cold extrusion prevented"] == {
        "text": by_text["cold extrusion prevented"]["text"], "line": 2,
        "command": "G1 X1 E0.5 F3000", "count": 30}
    assert by_text['unknown command "M9999"']["line"] == 32
