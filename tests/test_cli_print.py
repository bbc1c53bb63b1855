"""`adahost print` as a user meets it: the profile a sim:// port implies, ports that are not
printers, a printer that goes silent, and Ctrl-C while slicing and while printing."""
import os
import re
import signal
import subprocess
import sys

import pytest

from conftest import EXAMPLE_STL, ROOT
from host import exitcodes
from test_cli_slice import run

HOUSEKEEPING = ("M105", "M110", "M115", "M155")


def small_gcode(path, layers=6, moves_per_layer=40, feed=3000):
    """A short job with `;LAYER:` comments, so progress knows the layer."""
    lines = [";FLAVOR:Marlin", f";LAYER_COUNT:{layers}", "G28", "G90", "M82"]
    for layer in range(layers):
        lines += [f";LAYER:{layer}", f"G1 Z{0.2 * (layer + 1):.1f} F600"]
        lines += [f"G1 X{10 + (k % 2) * 20} Y{10 + k % 7} F{feed}" for k in range(moves_per_layer)]
    lines += ["M104 S0", "M84"]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_profile_comes_from_the_sim_port_and_is_named(monkeypatch, capsys, tmp_path):
    kept = tmp_path / "printed.gcode"
    code, stdout, stderr = run(monkeypatch, capsys, "print", EXAMPLE_STL, "--uniform",
                               "--port", "sim://ultimaker2plus?speedup=2000", "-o", kept)
    assert code == exitcodes.OK, stderr
    assert stderr.splitlines()[0] == ("adahost: printer profile ultimaker2plus "
                                      "(from the port sim://ultimaker2plus)")
    assert "done:" in stdout
    sliced = tmp_path / "sliced.gcode"
    code, _, _ = run(monkeypatch, capsys, "slice", EXAMPLE_STL, "--uniform", "-o", sliced,
                     "--profile", "ultimaker2plus")
    assert code == 0 and kept.read_text() == sliced.read_text()  # sliced for that printer


@pytest.mark.parametrize("port, args, says", [
    ("sim://um2?speedup=2000", [], "profile generic_marlin (the default: 'um2' is a firmware"),
    ("sim://raise3d_n2?speedup=2000", ["--profile", "generic_marlin"],
     "profile generic_marlin (given by --profile, though the port simulates raise3d_n2)"),
])
def test_which_profile_is_used_is_always_said(monkeypatch, capsys, tmp_path, port, args, says):
    code, _, stderr = run(monkeypatch, capsys, "print", small_gcode(tmp_path / "job.gcode"),
                          "--port", port, *args)
    assert code == exitcodes.OK and says in stderr.splitlines()[0]


@pytest.mark.parametrize("port, code, says", [
    ("/dev/ttyNOPE", exitcodes.CONNECTION_LOST, "--port /dev/ttyNOPE: no such device"),
    ("/dev/null", exitcodes.BAD_INPUT, "--port /dev/null: not a serial port (a mem device"),
    (str(EXAMPLE_STL), exitcodes.BAD_INPUT, "a file, not a serial device"),
    ("/tmp", exitcodes.BAD_INPUT, "--port /tmp: a directory, not a serial device"),
    ("sim://nope", exitcodes.BAD_INPUT, "--port sim://nope: unknown simulated printer 'nope'"),
    ("sim://generic_marlin?speedup=fast", exitcodes.BAD_INPUT, "'fast' is not a valid value"),
    ("sim://generic_marlin?bogus=1", exitcodes.BAD_INPUT, "unknown fault 'bogus'"),
])
def test_a_port_that_is_no_printer_is_one_line_before_any_slicing(monkeypatch, capsys, port,
                                                                   code, says):
    calls = []
    monkeypatch.setattr("slicer.pipeline.slice_file", lambda *a, **k: calls.append(a))
    monkeypatch.setattr("slicer.pipeline.slice_mesh", lambda *a, **k: calls.append(a))
    monkeypatch.setattr("host.job.load_part", lambda *a, **k: calls.append(a))
    got, stdout, stderr = run(monkeypatch, capsys, "print", EXAMPLE_STL, "--port", port)
    lines = [line for line in stderr.splitlines() if "printer profile" not in line]
    assert got == code and len(lines) == 1 and says in lines[0], stderr
    assert calls == [] and stdout == ""  # refused before slicing


@pytest.mark.parametrize("args, says", [
    (["--timeout", "0"], "--timeout 0: must be more than 0"),
    (["--connect-timeout", "-1"], "--connect-timeout -1: must be more than 0"),
    (["--baud", "0"], "--baud 0: must be more than 0"),
])
def test_wrong_print_option_values(monkeypatch, capsys, tmp_path, args, says):
    code, _, stderr = run(monkeypatch, capsys, "print", small_gcode(tmp_path / "j.gcode"),
                          "--port", "sim://generic_marlin", *args)
    assert code == exitcodes.BAD_INPUT and stderr.splitlines() == [f"adahost: error: {says}"]


@pytest.mark.parametrize("part, says", [
    ("missing.stl", "missing.stl: no such file"),
    (".", "is a directory, not an STL or a G-code file"),
    ("part.obj", "part.obj: expected an STL or a G-code file"),
])
def test_a_part_that_is_not_there_or_not_a_part(monkeypatch, capsys, tmp_path, part, says):
    (tmp_path / "part.obj").write_text("v 0 0 0\n")
    monkeypatch.chdir(tmp_path)
    code, _, stderr = run(monkeypatch, capsys, "print", part, "--port", "sim://generic_marlin")
    assert code == exitcodes.BAD_INPUT and len(stderr.splitlines()) == 1 and says in stderr


def test_a_pty_nobody_answers_on_is_connection_lost_with_the_wait(monkeypatch, capsys,
                                                                   tmp_path):
    master, slave = os.openpty()
    try:
        code, _, stderr = run(monkeypatch, capsys, "print", small_gcode(tmp_path / "j.gcode"),
                              "--port", os.ttyname(slave), "--connect-timeout", "0.5")
    finally:
        os.close(master)
        os.close(slave)
    assert code == exitcodes.CONNECTION_LOST
    last = stderr.splitlines()[-1]
    assert "no answer from the printer within 0.5 s" in last and "Traceback" not in stderr


def test_flow_option_reaches_the_session_and_a_wrong_one_is_one_line(monkeypatch, capsys,
                                                                     tmp_path):
    from drivers import printer

    rules = []
    real_init = printer.PrinterSession.__init__

    def recording_init(self, *args, **kwargs):
        rules.append(kwargs.get("flow"))
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(printer.PrinterSession, "__init__", recording_init)
    job = small_gcode(tmp_path / "j.gcode", layers=2, moves_per_layer=10)
    port = "sim://generic_marlin?speedup=2000"
    code, _, stderr = run(monkeypatch, capsys, "print", job, "--port", port, "--flow", "queue")
    assert code == exitcodes.OK, stderr
    code, _, stderr = run(monkeypatch, capsys, "print", job, "--port", port)
    assert code == exitcodes.OK, stderr
    code, _, stderr = run(monkeypatch, capsys, "print", job, "--port", port, "--flow",
                          "conservative")
    assert code == exitcodes.OK, stderr
    # without --flow the profile's rule (generic_marlin: conservative); the option overrides it
    assert rules == ["queue", "conservative", "conservative"]
    code, _, stderr = run(monkeypatch, capsys, "print", job, "--port", port, "--flow", "fast")
    assert code == exitcodes.BAD_INPUT and len(rules) == 3
    assert stderr.splitlines()[-1].startswith("adahost: error: --flow fast: must be one of")


def test_silence_mid_print_says_the_line_and_layer(monkeypatch, capsys, tmp_path):
    job = small_gcode(tmp_path / "j.gcode", layers=6, moves_per_layer=40)
    code, stdout, stderr = run(monkeypatch, capsys, "print", job, "--timeout", "0.3",
                               "--port", "sim://generic_marlin?speedup=200&silent_line=130")
    assert code == exitcodes.CONNECTION_LOST and stdout == ""
    last = stderr.splitlines()[-1]
    found = re.match(r"adahost: connection lost at line (\d+) \(layer (\d+) of 6\): the "
                     r"printer stopped answering", last)
    assert found, last
    line, layer = int(found[1]), int(found[2])
    # The printer fell silent on taking N130, so N129 is the last line it can have confirmed.
    # N0 and N1 are the handshake: N129 is at most the job's 128th command (fewer when
    # temperature polls took numbers). The report counts file lines, comments included.
    command_lines = [i for i, row in enumerate(job.read_text().splitlines(), start=1)
                     if row and not row.startswith(";")]
    assert 0 < line <= command_lines[128 - 1]
    text = job.read_text().splitlines()[:line]
    # counted from 1: the layer whose ;LAYER: comment (counted from 0) comes last before it
    assert layer == sum(row.startswith(";LAYER:") for row in text)


def test_ctrl_c_while_slicing_stops_before_the_printer_hears_anything(tmp_path):
    """A real SIGINT, raised from inside the regions stage of the subprocess's slicing."""
    # the regions stage is plan_runs (plan_regions for a job with support): both raise it
    hook = ("import os, signal, sys; import slicer.pipeline as p\n"
            "def raising(real):\n"
            "    return lambda *a, **k: (os.kill(os.getpid(), signal.SIGINT), real(*a, **k))[1]\n"
            "p.plan_regions, p.plan_runs = raising(p.plan_regions), raising(p.plan_runs)\n"
            "from host.cli import main; sys.argv[0] = 'adahost'; main()")
    for args, after in ((["print", "--port", "sim://generic_marlin"], "the heaters are off "
                         "again and no job line was sent"), (["slice", "-o", tmp_path / "x.gcode"],
                                          "no G-code was written")):
        done = subprocess.run([sys.executable, "-c", hook, *map(str, args), EXAMPLE_STL],
                              capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert done.returncode == exitcodes.CANCELLED, done.stderr
        assert done.stderr.splitlines()[-1] == (
            f"adahost: error: interrupted while slicing bracket.stl (at the regions stage); "
            f"{after}")
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_while_printing_cancels_safely_and_says_where(tmp_path):
    from drivers.sim.options import SimOptions
    from drivers.sim.pty_server import PtyServer

    job = small_gcode(tmp_path / "j.gcode", layers=40, moves_per_layer=50, feed=600)
    server = PtyServer(SimOptions.parse("generic_marlin", {"speedup": "20"}))
    server.start()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "host.cli", "print", str(job),
                                 "--port", server.path], stderr=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True, cwd=ROOT)
        for line in proc.stderr:  # the announcement comes once Ctrl-C is handled
            if line.startswith("connected to"):
                break
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        proc.wait(timeout=60)
        commands = [c for c in server.simulator.record.commands()
                    if not c.startswith(HOUSEKEEPING)]
    finally:
        server.stop()
    assert proc.returncode == exitcodes.CANCELLED, rest
    last = rest.splitlines()[-1]
    assert last.startswith("adahost: cancelled at line ") and "of 40)" in last
    assert "heaters and motors were turned off" in last
    assert commands[-3:] == ["M104 S0", "M140 S0", "M84"]
    assert len(commands) < 40 * 50  # stopped, not finished


@pytest.mark.parametrize("content, says", [
    (b"", "empty G-code file, nothing to print"),
    (b"G28\nG1 X1\x00\x07\nG1 X2\n", "binary data (NUL bytes)"),
    (b"G28\n; a long comment is fine " + b"x" * 200 + b"\nG1 X1 " + b"Y1 " * 40 + b"\n",
     "line 3 is a command of 125 characters"),  # it would never fit the firmware's buffer
])
def test_gcode_no_printer_can_take_is_refused_before_connecting(monkeypatch, capsys, tmp_path,
                                                                content, says):
    job = tmp_path / "job.gcode"
    job.write_bytes(content)
    monkeypatch.setattr("drivers.printer.PrinterSession.connect",
                        lambda *a, **k: pytest.fail("connected"))
    code, stdout, stderr = run(monkeypatch, capsys, "print", job, "--port", "sim://um2")
    assert code == exitcodes.BAD_INPUT and stdout == ""
    assert stderr.splitlines()[-1].startswith(f"adahost: error: {job}: {says}")


def test_where_a_job_stopped_names_the_layer_even_before_the_first():
    from drivers.printer import JobOutcome
    from host.job import where

    stopped = JobOutcome(state="cancelled", last_confirmed_line=1234)
    assert where(stopped, 11, 80) == "line 1,234 (layer 12 of 80)"
    assert where(stopped, None, 80) == "line 1,234 (before layer 1 of 80)"
    assert where(stopped, None, None) == "line 1,234"
