"""A G-code file sliced elsewhere that heats past the printer profile's maxima is refused by
`adahost print job.gcode` and by the daemon, in one line naming the value and the limit, before
any line reaches the printer (the file read in chunks, not loaded)."""
from __future__ import annotations

import pytest
from daemon_helpers import daemon, printers  # noqa: F401  (fixtures)
from daemon_helpers import commands_of, gcode_file, prusaslicer_upload

from host import exitcodes
from host.config import load_printer
from slicer.limits import gcode_heat_refusal
from test_cli_print import small_gcode
from test_cli_slice import run

MACHINE = load_printer("generic_marlin").machine  # hotend 260 C, bed 110 C


@pytest.mark.parametrize("text, says", [
    (b"M104 S300\n", "M104 S300 sets the hotend to 300 C, above the printer's "
                     "hotend_max_temp 260 C"),
    (b"N12 M109 R290*12\n", "M109 R290 sets the hotend to 290 C"),
    (b"G1 X1\n  m140 s130 ; hot\n", "M140 S130 sets the bed to 130 C, above the printer's "
                                    "bed_max_temp 110 C"),
    (b"M190 S 111\n", "M190 S111 sets the bed"),
    (b"M104 T0 S260.5\n", "M104 S260.5 sets the hotend"),
])
def test_heater_commands_above_the_maxima_are_found(text, says):
    at, why = gcode_heat_refusal(text, MACHINE)
    assert why.startswith(says)
    assert text[at:].lstrip().upper().split(b" ")[0] in (b"M104", b"M109", b"M140", b"M190",
                                                         b"N12")


@pytest.mark.parametrize("text", [b"M104 S260\nM140 S110\n", b"; M104 S999\n", b"M1040 S999\n",
                                  b"M109 S200 ; M109 S999\n", b"G1 X300 S999\n"])
def test_heater_commands_within_the_maxima_and_other_text_pass(text):
    assert gcode_heat_refusal(text, MACHINE) is None


def hot_job(tmp_path, line: str, at: int = 3, name: str = "hot.gcode"):
    path = small_gcode(tmp_path / name)
    lines = path.read_text().splitlines()
    lines.insert(at - 1, line)
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("line, says", [
    ("M109 S300", "line 3: M109 S300 sets the hotend to 300 C, above the printer's "
                  "hotend_max_temp 260 C; nothing was sent"),
    ("M140 S120", "line 3: M140 S120 sets the bed to 120 C, above the printer's bed_max_temp "
                  "110 C; nothing was sent"),
])
def test_print_refuses_a_too_hot_gcode_before_connecting(monkeypatch, capsys, tmp_path, line,
                                                         says):
    job = hot_job(tmp_path, line)
    log = tmp_path / "serial.log"
    code, stdout, stderr = run(monkeypatch, capsys, "print", job, "--port",
                               "sim://generic_marlin?speedup=2000", "--serial-log", log)
    assert code == exitcodes.BAD_INPUT
    assert stderr.strip().splitlines()[-1] == f"adahost: error: {job}: {says}"
    assert "connected" not in stdout + stderr and not log.exists()  # the port was never opened


def test_the_check_streams_and_counts_lines_across_chunks(monkeypatch, capsys, tmp_path):
    import host.files

    monkeypatch.setattr(host.files, "_CHUNK", 37)  # lines straddle every chunk boundary
    job = hot_job(tmp_path, "M104 S275", at=150)
    reads = []
    real_open = type(job).open

    def counting_open(self, *args, **kwargs):
        reads.append(self.name)
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(type(job), "open", counting_open)
    code, _, stderr = run(monkeypatch, capsys, "print", job, "--port",
                          "sim://generic_marlin?speedup=2000")
    assert code == exitcodes.BAD_INPUT
    assert f"{job}: line 150: M104 S275 sets the hotend to 275 C" in stderr
    assert reads.count(job.name) == 1  # read once, to the refusal
    assert host.files.checked_gcode_lines(small_gcode(tmp_path / "ok.gcode"), MACHINE) > 200


def test_the_daemon_refuses_a_too_hot_gcode_job_and_sends_nothing(daemon, printers, tmp_path):
    hot = gcode_file(tmp_path / "hot.gcode")
    hot.write_text(hot.read_text().replace("M109 S200", "M109 S280"))
    for printer in ("alpha", "any"):
        r = daemon.client.post("/api/v1/jobs", params={"filename": hot.name, "printer": printer},
                               content=hot.read_bytes())
        assert r.status_code == 400, r.text
        assert r.json()["error"] == ("hot.gcode: line 4: M109 S280 sets the hotend to 280 C, "
                                     "above the printer's hotend_max_temp 260 C; nothing was "
                                     "sent")
    upload = prusaslicer_upload(daemon.client, hot)  # the OctoPrint way, print=true
    assert upload.status_code == 400 and "M109 S280" in upload.text
    assert daemon.station.store.list("alpha") == [] and printers.latest("alpha").executed == []
    fine = gcode_file(tmp_path / "fine.gcode")  # the printer takes the next job as ever
    r = daemon.client.post("/api/v1/jobs", params={"filename": fine.name, "printer": "alpha"},
                           content=fine.read_bytes())
    assert daemon.wait_job(r.json()["id"], "done", "failed")["state"] == "done"
    assert printers.latest("alpha").executed == commands_of(fine)


def test_the_worker_checks_again_before_streaming(tmp_path):
    from host.daemon.recorder import GcodeRefused, scan_gcode

    hot = gcode_file(tmp_path / "hot.gcode")
    assert scan_gcode(hot, MACHINE)[0] == len(hot.read_text().splitlines())
    hot.write_text(hot.read_text().replace("M190 S60", "N3 M190 S115*7"))
    with pytest.raises(GcodeRefused, match=r"^line 3: M190 S115 sets the bed to 115 C, above "
                                           r"the printer's bed_max_temp 110 C; nothing was sent$"):
        scan_gcode(hot, MACHINE)


def test_a_file_the_worker_refuses_leaves_the_bed_clear(daemon, printers, tmp_path,
                                                         monkeypatch):
    """A file that turned too hot after it was queued (edited, or the profile changed) fails
    in the worker's scan before any line is sent: nothing is on the bed, so the printer does
    not wait for it to be cleared and takes the next job."""
    monkeypatch.setattr("host.daemon.station._refuse_too_hot", lambda *a: None)
    hot = gcode_file(tmp_path / "hot.gcode")
    hot.write_text(hot.read_text().replace("M109 S200", "M109 S280"))
    r = daemon.client.post("/api/v1/jobs", params={"filename": hot.name, "printer": "alpha"},
                           content=hot.read_bytes())
    failed = daemon.wait_job(r.json()["id"], "failed", "done")
    assert failed["state"] == "failed" and "M109 S280" in failed["reason"]
    assert daemon.station.store.bed_clear("alpha") and daemon.station.workers["alpha"].bed_clear
    fine = gcode_file(tmp_path / "fine.gcode")
    r = daemon.client.post("/api/v1/jobs", params={"filename": fine.name, "printer": "alpha"},
                           content=fine.read_bytes())
    assert daemon.wait_job(r.json()["id"], "done", "failed")["state"] == "done"
    assert printers.latest("alpha").executed == commands_of(fine)
