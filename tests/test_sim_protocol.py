"""The simulated printer over its pseudo-terminal, driven with plain pyserial: Marlin's protocol."""
from __future__ import annotations

import re

import pytest

from drivers.sim.lineproto import checksum, numbered
from drivers.sim.options import SimOptions
from drivers.sim.profiles import MARLIN2, UM2
from drivers.sim.pty_server import PtyServer
from sim_helpers import pty_printer, read_until, readline, send, send_numbered, until_ok

TEMP_2DP = r"T:\d+\.\d\d /\d+\.\d\d B:\d+\.\d\d /\d+\.\d\d @:\d+ B@:\d+"
TEMP_1DP = r"T:\d+\.\d /\d+\.\d B:\d+\.\d /\d+\.\d @:\d+ B@:\d+"


@pytest.mark.parametrize("profile, fw", [("marlin2", MARLIN2), ("ultimaker2plus", UM2)])
def test_banner_on_open(profile, fw):
    with pty_printer(profile, wait_banner=False) as (server, port):
        lines = [readline(port) for _ in fw.banner]
        assert lines[0] == "start"
        assert lines == list(fw.banner)


def test_a_client_opening_mid_banner_hears_one_banner():
    """The server's first look at the port can come late, when the board's power-on banner is
    half-way down the wire: the client must hear only the banner of the reset its open causes."""
    server = PtyServer(SimOptions.parse("marlin2", {"speedup": "200"}))  # not started: no thread
    sim = server.simulator
    sim.run_until(sim.next_event_time())  # the power-on boot
    arrivals = [t for t, _ in sim.outbound.lines]
    assert len(arrivals) == len(MARLIN2.banner) and arrivals[0] < arrivals[-1]
    server._client_opened(arrivals[0])
    heard = sim.host_read(arrivals[0] + 3 * sim.boot_time).decode().splitlines()
    assert heard[:len(MARLIN2.banner)] == list(MARLIN2.banner)
    assert heard.count(MARLIN2.banner[-1]) == 1 and heard.count("start") == 1


def test_m115_marlin2_lists_capabilities():
    with pty_printer("marlin2") as (_, port):
        send(port, "M115")
        lines = until_ok(port)
    assert lines[0].startswith("FIRMWARE_NAME:Marlin 2.")
    caps = dict(line[4:].split(":") for line in lines[1:-1])
    assert caps["AUTOREPORT_TEMP"] == "1" and caps["EMERGENCY_PARSER"] == "1"
    assert lines[-1] == "ok"


def test_m115_um2_has_no_cap_lines():
    with pty_printer("um2") as (_, port):
        send(port, "M115")
        lines = until_ok(port)
    assert lines[0].startswith("FIRMWARE_NAME:Marlin Ultimaker2;")
    assert lines[1:] == ["ok"]


@pytest.mark.parametrize("line, error", [
    ("N1 G92 X0*1", "Error:checksum mismatch, Last Line: 0"),
    (numbered(5, "G92 X0"), "Error:Line Number is not Last Line Number+1, Last Line: 0"),
    ("N1 G92 X0", "Error:No Checksum with line number, Last Line: 0"),
])
def test_line_errors_ask_for_the_next_line(line, error):
    assert checksum("N1 G92 X0") != 1
    with pty_printer("marlin2") as (server, port):
        send(port, line)
        assert [readline(port) for _ in range(3)] == [error, "Resend: 1", "ok"]
        send_numbered(port, 1, "G92 X0")
        assert readline(port) == "ok"
        assert server.simulator.record.line_numbers() == [1]


def test_m110_sets_the_line_number():
    with pty_printer("marlin2") as (server, port):
        send(port, numbered(0, "M110 N0"))
        assert readline(port) == "ok"
        send(port, "M110 N41", numbered(42, "G92 X0"))
        assert [readline(port), readline(port)] == ["ok", "ok"]
        send_numbered(port, 42, "G92 X1")
        assert readline(port) == "Error:Line Number is not Last Line Number+1, Last Line: 42"


def test_um2_checksum_without_line_number_gets_neither_resend_nor_ok():
    with pty_printer("um2") as (_, port):
        send(port, "M105*5")
        assert readline(port) == "Error:No Line Number with checksum, Last Line: 0"
        send(port, "M105")
        assert re.fullmatch("ok " + TEMP_1DP, readline(port))


def test_um2_reads_an_n_anywhere_as_a_line_number():
    with pty_printer("um2") as (_, port):
        send(port, "M117 Nice print")
        assert [readline(port) for _ in range(3)] == [
            "Error:Line Number is not Last Line Number+1, Last Line: 0", "Resend: 1", "ok"]


def test_um2_acknowledges_moves_when_queued():
    """G1 says ok on reception (before it runs); G4 says ok after it ran."""
    with pty_printer("um2") as (server, port):
        send(port, "G1 X100 F600", "M105")
        assert readline(port) == "ok"
        assert re.fullmatch("ok " + TEMP_1DP, readline(port))


def test_busy_keepalive_every_two_seconds_while_dwelling():
    with pty_printer("marlin2") as (server, port):
        send(port, "G4 S9")
        lines = until_ok(port)
    assert lines == ["echo:busy: processing"] * 4 + ["ok"]  # at 2, 4, 6 and 8 s


def test_m113_changes_the_keepalive_interval():
    with pty_printer("marlin2") as (_, port):
        send(port, "M113 S4", "G4 S9")
        assert until_ok(port) == ["ok"]
        assert until_ok(port) == ["echo:busy: processing"] * 2 + ["ok"]


def test_um2_has_no_busy_keepalive():
    with pty_printer("um2") as (_, port):
        send(port, "G4 S9")
        assert until_ok(port) == ["ok"]


def test_m105_formats():
    with pty_printer("marlin2") as (_, port):
        send(port, "M105")
        assert re.fullmatch("ok " + TEMP_2DP, readline(port))
    with pty_printer("raise3d_n2") as (_, port):
        send(port, "M105")
        assert re.fullmatch("ok " + TEMP_2DP, readline(port))


def test_m155_auto_reports_without_ok():
    with pty_printer("marlin2") as (_, port):
        send(port, "M155 S1", "G4 S5")
        assert readline(port) == "ok"
        lines = until_ok(port)
    reports = [line for line in lines if line.startswith(" T:")]
    assert len(reports) == 5  # at 1..5 s after M155, all inside the 5 s dwell
    assert all(re.fullmatch(" " + TEMP_2DP, line) for line in reports)


def test_um2_ignores_m155():
    with pty_printer("um2") as (_, port):
        send(port, "M155 S1", "G4 S3")
        assert until_ok(port) == ["ok"]
        assert until_ok(port) == ["ok"]


def _wait_lines(lines):
    return [line for line in lines if " W:" in line]


def test_m109_blocks_and_prints_temperatures_marlin2():
    with pty_printer("marlin2") as (server, port):
        send(port, "M109 S200")
        lines = until_ok(port)
        send(port, "M105")
        report = readline(port)
    waits = _wait_lines(lines)
    assert all(re.fullmatch(" " + TEMP_2DP + r" W:(\?|\d+)", w) for w in waits)
    temps = [float(re.search(r"T:([\d.]+)", w).group(1)) for w in waits]
    assert temps == sorted(temps) and temps[0] < 100 and temps[-1] >= 199
    assert waits[0].endswith("W:?") and waits[-1].endswith("W:0")
    assert abs(float(re.search(r"T:([\d.]+)", report).group(1)) - 200) < 1
    m109 = server.simulator.record[-2]
    assert m109.command == "M109 S200"
    # one line a second (the first at once), as wait_for_hotend() prints them
    assert len(waits) == pytest.approx(m109.end - m109.start, abs=1.01)


def test_m109_um2_prints_w_question_mark():
    with pty_printer("um2") as (_, port):
        send(port, "M109 S180")
        lines = until_ok(port)
    waits = _wait_lines(lines)
    assert waits and all(re.fullmatch(r"T:\d+\.\d E:0 W:(\?|\d+)", w) for w in waits)
    assert waits[0] == re.sub(r"W:.*", "W:?", waits[0])


def test_m190_waits_for_the_bed():
    with pty_printer("marlin2") as (server, port):
        send(port, "M190 S60")
        lines = until_ok(port)
        send(port, "M105")
        report = readline(port)
    assert "busy" in " ".join(lines)  # BUSY_WHILE_HEATING
    assert abs(float(re.search(r"B:([\d.]+)", report).group(1)) - 60) < 1


def test_m108_ends_a_heater_wait_at_once_and_says_only_ok():
    with pty_printer("marlin2") as (server, port):
        send(port, "M109 S200")
        assert "W:" in readline(port)  # waiting
        send(port, "M108")  # the emergency parser ends the wait mid-line-read
        lines = until_ok(port)  # M109's ok
        lines += until_ok(port)  # M108's, from the queue: nothing else
        send(port, "M105")
        report = readline(port)
    assert not [line for line in lines if "Unknown" in line]
    m109 = next(e for e in server.simulator.record if e.command == "M109 S200")
    assert m109.end - m109.start < 3.0  # heating to 200 takes about a minute
    assert float(re.search(r"T:([\d.]+)", report).group(1)) < 150


def test_um2_has_no_m108_to_end_a_heater_wait():
    with pty_printer("um2") as (server, port):
        send(port, "M109 S180", "M108")
        until_ok(port)  # M109's, after the whole heat-up
        assert readline(port) == "ok"  # its Marlin 1.0 skips unknown codes quietly
    m109 = next(e for e in server.simulator.record if e.command == "M109 S180")
    assert m109.end - m109.start > 20.0


def test_m112_halts_until_reset():
    with pty_printer("marlin2") as (server, port):
        send(port, "G4 S30", "M112")  # the emergency parser acts mid-dwell
        assert readline(port) == "echo:M112 Shutdown"  # as the real firmware says
        assert readline(port) == "Error:Printer halted. kill() called!"
        assert server.simulator.state == "halted"
        send(port, "M105")
        port.timeout = 0.3
        assert port.readline() == b""
    with pty_printer("marlin2") as (server, port):  # a new connection resets the board
        send(port, "M105")
        assert readline(port).startswith("ok T:")


def test_um2_m112_runs_from_the_queue():
    with pty_printer("um2") as (server, port):
        send(port, "M112")
        assert readline(port) == "Error:Printer halted. kill() called!"
        assert server.simulator.state == "halted"


def test_m999_asks_for_the_next_line():
    with pty_printer("marlin2") as (_, port):
        send_numbered(port, 1, "M999")
        assert [readline(port) for _ in range(3)] == ["Resend: 2", "ok", "ok"]


def test_advanced_ok_reports_planner_and_queue_space():
    with pty_printer("marlin2", advanced_ok=1) as (_, port):
        send_numbered(port, 1, "G92 X0")
        assert readline(port) == "ok N1 P15 B3"
        send(port, "G92 Y0")
        assert readline(port) == "ok P15 B3"


def test_unknown_command():
    with pty_printer("marlin2") as (_, port):
        send(port, "M9876", "XYZ")
        assert [readline(port) for _ in range(4)] == [
            'echo:Unknown command: "M9876"', "ok", 'echo:Unknown command: "XYZ"', "ok"]
    with pty_printer("um2") as (_, port):  # Marlin 1.0 acknowledges unknown G/M numbers
        send(port, "M9876")
        assert readline(port) == "ok"


def test_rx_overflow_loses_bytes_and_the_firmware_reports_the_broken_line():
    """While the G4 dwells, idle() moves lines into the queue's BUFSIZE-1 free slots; once the
    queue is full the RX ring keeps rx-1 bytes and loses the rest."""
    rx = 128
    with pty_printer("marlin2", rx_buffer=rx) as (server, port):
        lines = [numbered(1, "G4 S1")] + [numbered(n, f"M117 line {n:03d}") for n in range(2, 20)]
        port.write("".join(f"{line}\n" for line in lines).encode())
        queued = MARLIN2.bufsize  # the G4 and the lines after it up to a full queue
        kept, first_lost = 0, None
        for n, line in enumerate(lines[queued:], start=queued + 1):
            kept += len(line) + 1
            if kept > rx - 1:
                first_lost = n
                break
        # the G4 and every complete line after it are acknowledged, the cut line waits
        assert [readline(port) for _ in range(first_lost - 1)] == ["ok"] * (first_lost - 1)
        send_numbered(port, first_lost + 20, "M105")  # completes the truncated line
        reply = [readline(port) for _ in range(3)]
        assert reply[1:] == [f"Resend: {first_lost}", "ok"]
        assert reply[0].startswith("Error:") and reply[0].endswith(f"Last Line: {first_lost - 1}")
        assert server.simulator.inbound.dropped > 0
