"""The serial log (drivers/serial_log.py): `adahost print --serial-log FILE` and the daemon's
per-printer serial.log, off by default and switched from the API."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from drivers.serial_log import SerialLog

ROOT = Path(__file__).resolve().parent.parent
STAMPED = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3} ([<>#]) (.*)$")


def entries(path: Path) -> list[tuple[str, str]]:
    out = []
    for line in path.read_text().splitlines():
        match = STAMPED.match(line)
        assert match, f"not a stamped line: {line!r}"
        out.append((match.group(1), match.group(2)))
    return out


def test_each_line_is_stamped_with_its_direction(tmp_path):
    log = SerialLog(tmp_path / "s.log")
    log.sent(b"N1 M115*39\nN2 M105*37\n")
    log.received("ok\r\n")
    log.note("resending line 2")
    log.close()
    log.received("after close: dropped")
    assert entries(tmp_path / "s.log") == [(">", "N1 M115*39"), (">", "N2 M105*37"),
                                           ("<", "ok"), ("#", "resending line 2")]
    assert log.lines == 4


def test_a_rotating_log_keeps_a_few_files_of_bounded_size(tmp_path):
    log = SerialLog(tmp_path / "serial.log", max_bytes=2000, backups=2)
    for i in range(300):
        log.received(f"ok {i}")
    log.close()
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["serial.log", "serial.log.1", "serial.log.2"]
    assert all((tmp_path / f).stat().st_size <= 2000 for f in files)
    assert entries(tmp_path / "serial.log")[-1] == ("<", "ok 299")


def test_a_full_disk_stops_the_log_with_a_reason_not_a_traceback(capsys):
    log = SerialLog("/dev/full")
    log.received("ok")
    assert log.error is not None and "No space left" in log.error
    log.received("ok")  # dropped, quietly
    assert capsys.readouterr().err == ""


def test_adahost_print_writes_the_serial_log(tmp_path):
    job = tmp_path / "j.gcode"
    job.write_text("G28\nG1 X10 Y10 F3000\nM400\n")
    log = tmp_path / "serial.log"
    done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(job), "--port",
                           "sim://generic_marlin?speedup=50", "--serial-log", str(log)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    seen = entries(log)
    assert seen[0] == (">", "N0 M110 N0*125")
    sent = [text for way, text in seen if way == ">"]
    assert [re.sub(r"^N\d+ |\*\d+$", "", s) for s in sent if "G1" in s or "G28" in s] == [
        "G28", "G1 X10 Y10 F3000"]
    assert ("<", "ok") in seen and any(t.startswith("FIRMWARE_NAME:") for _, t in seen)


def test_a_serial_log_that_cannot_be_written_is_one_line_and_exit_6(tmp_path):
    job = tmp_path / "j.gcode"
    job.write_text("G28\n")
    done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(job), "--port",
                           "sim://generic_marlin", "--serial-log", str(tmp_path / "no" / "x")],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert done.returncode == 6
    assert done.stderr.splitlines()[-1] == (f"adahost: error: --serial-log {tmp_path}/no/x: the "
                                            f"folder {tmp_path}/no does not exist")


def test_the_daemon_logs_a_printer_only_while_switched_on(tmp_path):
    from daemon_helpers import RunningDaemon, wait_until

    from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings

    settings = DaemonSettings(server=ServerSettings(max_upload_mb=5), printers=(
        PrinterSettings(name="marlin", port="sim://generic_marlin?speedup=500",
                        profile="generic_marlin", require_bed_clear=False),))
    d = RunningDaemon(settings, tmp_path / "state", slicer=None)
    path = tmp_path / "state" / "printers" / "marlin" / "serial.log"

    def print_job(name: str, x: int) -> None:
        r = d.client.post("/api/v1/jobs", params={"filename": name, "printer": "marlin"},
                          content=f"G1 X{x} F3000\nM400\n".encode())
        final = d.wait_job(r.json()["id"], "done", "failed", "interrupted", "cancelled")
        assert final["state"] == "done", final

    try:
        wait_until(lambda: d.station.workers["marlin"].link == "idle", what="printer connected")
        assert d.client.get("/api/v1/printers/marlin/serial-log").status_code == 404  # off
        print_job("before.gcode", 11)
        on = d.client.put("/api/v1/printers/marlin/serial-log", json={"enabled": True})
        assert on.status_code == 200 and on.json()["enabled"] is True
        print_job("during.gcode", 22)
        off = d.client.put("/api/v1/printers/marlin/serial-log", json={"enabled": False})
        assert off.json()["enabled"] is False
        print_job("after.gcode", 33)
        text = d.client.get("/api/v1/printers/marlin/serial-log").text
        missing = d.client.put("/api/v1/printers/nope/serial-log", json={"enabled": True})
        bad = d.client.put("/api/v1/printers/marlin/serial-log", json={"on": True})
    finally:
        d.close()
    assert "G1 X22 F3000" in text and "G1 X11" not in text and "G1 X33" not in text
    assert text == path.read_text()
    assert (missing.status_code, bad.status_code) == (404, 400)  # the API answers 400 for a bad body
