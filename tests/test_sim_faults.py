"""Fault injection (exact replies, seeded replay), the record, the sim:// URL and the CLI."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import pytest
import serial

from drivers.sim.lineproto import numbered
from sim_helpers import pty_printer, read_until, readline, send, send_numbered, until_ok

LINE_ERRORS = re.compile(r"Error:(checksum mismatch|Line Number is not Last Line Number\+1|"
                         r"No Checksum with line number), Last Line: 0")
serial.protocol_handler_packages.append("drivers.sim")


def test_corrupted_bytes_fail_the_line_check():
    with pty_printer("marlin2", corrupt=1, seed=4) as (_, port):
        send_numbered(port, 1, "G92 X0")
        error = readline(port)
        assert LINE_ERRORS.fullmatch(error)
        assert [readline(port), readline(port)] == ["Resend: 1", "ok"]


def test_noise_replays_with_the_same_seed():
    def replies(seed):
        port = serial.serial_for_url(f"sim://marlin2?speedup=500&noise=0.03&seed={seed}",
                                     timeout=5)
        # lines written while the board boots are eaten by the bootloader, and how many that
        # is depends on real timing: the replay starts once the banner is over
        read_until(port, lambda line: line == port.simulator.spec.firmware.banner[-1])
        out = []
        for n in range(1, 30):
            port.write((numbered(n, f"G92 X{n}") + "\n").encode())
            out.append(readline(port))
            if out[-1].startswith("Error:"):
                out += [readline(port), readline(port)]
                break
        return out

    first = replies(11)
    assert first[-2].startswith("Resend:") or first[-1] == "ok"
    assert replies(11) == first


def test_lost_ok():
    with pty_printer("marlin2", drop_ok=1) as (server, port):
        send(port, "G92 X0", "M115")
        assert readline(port).startswith("FIRMWARE_NAME:")  # the G92's ok never came
        assert server.simulator.record.commands() == ["G92 X0", "M115"]


def test_garbled_reply():
    with pty_printer("marlin2", wait_banner=False, garble=1, seed=2) as (server, port):
        for _ in server.simulator.spec.firmware.banner:
            readline(port)
        send(port, "G92 X0")
        reply = readline(port)
    assert reply != "ok" and len(reply) == 2


def test_spurious_resend():
    with pty_printer("marlin2", spurious_resend=1) as (_, port):
        send_numbered(port, 1, "G92 X0")
        assert [readline(port) for _ in range(3)] == ["ok", "Resend: 1", "ok"]


def test_reset_mid_print_forgets_line_numbers():
    with pty_printer("marlin2", reset_line=2) as (server, port):
        send_numbered(port, 1, "G92 X0")
        assert readline(port) == "ok"
        send_numbered(port, 2, "G92 X1")
        assert readline(port) == "ok"  # line 2 was taken and run, then the board reset
        assert readline(port) == "start"
        until = server.simulator.spec.firmware.banner[-1]
        while readline(port) != until:
            pass
        send_numbered(port, 3, "G92 X2")
        assert readline(port) == "Error:Line Number is not Last Line Number+1, Last Line: 0"
        assert server.simulator.record.line_numbers() == [1, 2]


def test_thermal_runaway():
    with pty_printer("marlin2", runaway_line=1) as (server, port):
        send_numbered(port, 1, "G4 S60")
        lines = [readline(port) for _ in range(2)]
        assert lines == ["Error:Thermal Runaway, system stopped! Heater_ID: 0",
                         "Error:Printer halted. kill() called!"]
        assert server.simulator.state == "halted"


def test_unplugged_port_raises():
    with pty_printer("marlin2", unplug_line=2) as (server, port):
        send_numbered(port, 1, "G92 X0")
        assert readline(port) == "ok"
        send_numbered(port, 2, "G92 X1")
        with pytest.raises(serial.SerialException):
            for _ in range(3):
                port.readline()
                port.write(b"M105\n")


def test_unplugged_url_port_raises():
    port = serial.serial_for_url("sim://um2?speedup=500&unplug_at=5&boot_ms=100", timeout=5)
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            port.readline()


def test_firmware_falls_silent():
    with pty_printer("marlin2", silent_line=2) as (server, port):
        send_numbered(port, 1, "G92 X0")
        assert readline(port) == "ok"
        send_numbered(port, 2, "G92 X1")
        assert readline(port) == "ok"  # line 2 ran, then the firmware hung
        send_numbered(port, 3, "G92 X2")
        port.timeout = 0.3
        assert port.readline() == b""
        assert server.simulator.state == "silent"
        assert server.simulator.record.line_numbers() == [1, 2]


def test_record_proves_exactly_once_in_order_through_lost_lines_and_oks():
    """A minimal host (one line in flight, resend on request, retry on silence) gets every line
    executed exactly once despite lost lines and lost oks."""
    total = 25
    with pty_printer("marlin2", drop_line=0.2, drop_ok=0.2, seed=5) as (server, port):
        port.timeout = 0.3
        n = 1
        for _ in range(20 * total):
            if n > total:
                break
            send_numbered(port, n, f"G92 X{n}")
            raw = port.readline().decode().strip()
            while raw.startswith("Error:"):  # its Resend follows
                raw = port.readline().decode().strip()
            if raw.startswith("Resend:"):
                n = int(raw.split(":")[1])
                port.readline()  # its ok
            elif raw == "ok":
                n += 1
            # silence: the line or its ok was lost; send it again
        assert server.simulator.faults.config.drop_line > 0
        executed = server.simulator.record.line_numbers()
    assert executed == list(range(1, total + 1))


def test_url_read_honours_timeout_and_exposes_the_simulator():
    port = serial.serial_for_url("sim://ultimaker2plus?speedup=100&reset_on_open=0", timeout=0.1)
    assert port.read(1) == b""  # the board has been running: no banner, nothing to say
    port.write(b"M105\n")
    assert port.readline().startswith(b"ok T:")
    assert port.simulator.record.commands() == ["M105"]
    assert port.simulator.spec.serial.baud == 250000


@pytest.mark.parametrize("url, word", [("sim://nosuch", "nosuch"),
                                       ("sim://marlin2?bogus=1", "bogus"),
                                       ("sim://marlin2?speedup=fast", "speedup")])
def test_url_errors_are_one_line(url, word):
    with pytest.raises(serial.SerialException) as info:
        serial.serial_for_url(url)
    assert word in str(info.value) and "\n" not in str(info.value)


def _adahost():
    return [sys.executable, "-c", "from host.cli import main; main()"]


def test_cli_simulate_prints_a_device_any_serial_program_can_open(tmp_path):
    link = tmp_path / "printer"
    proc = subprocess.Popen(_adahost() + ["simulate", "--profile", "um2", "--speedup", "100",
                                          "--link", str(link), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/") and os.path.realpath(link) == path
        port = serial.Serial(str(link), timeout=5)
        assert readline(port) == "start"
        while not readline(port).startswith("echo: Free Memory"):  # the rest of the banner
            pass
        send(port, "M115")
        assert until_ok(port)[0].startswith("FIRMWARE_NAME:Marlin Ultimaker2")
        port.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()  # a simulator that ignored Ctrl-C must not outlive the failed test
            proc.wait()
            raise
    assert proc.returncode == 0


def test_cli_simulate_bad_fault_is_one_line():
    proc = subprocess.run(_adahost() + ["simulate", "--fault", "sparks=1"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1 and "sparks" in proc.stderr
