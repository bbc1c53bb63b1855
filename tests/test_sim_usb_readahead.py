"""Native USB: a host write reaches the firmware whole, so Marlin reads lines ahead into its queue.

The race this exposes (issue 17, seen with real Marlin behind a pty): M110's line is checked
(and counted) as it is read, but M110 sets the counter again when it EXECUTES; a line read
behind it was counted against the old counter, and the next line's number is then wrong for
ever. The simulator models both halves (lineproto.check_line at read, commands.m_line_number at
execution); `usb_packet` makes the read-ahead happen as it does on a native USB board.
"""
from __future__ import annotations

from drivers.printer import PrinterSession
from drivers.sim.lineproto import numbered
from drivers.sim.link import InboundLink
from sim_helpers import pty_printer, readline, send, until_ok


def test_a_usb_packet_arrives_whole_and_a_uart_byte_by_byte():
    usb, uart = InboundLink(115200, 0.0, 128, usb_packet=64), InboundLink(115200, 0.0, 128)
    data = b"N0 M110 N0*125\nN1 M115*39\n"
    usb_arrivals, uart_arrivals = usb.send(data, 0.0), uart.send(data, 0.0)
    assert len(set(usb_arrivals)) == 1 and len(set(uart_arrivals)) == len(data)
    assert usb.next_eol_arrival() == usb_arrivals[-1] > uart.next_eol_arrival()
    usb.deliver(uart_arrivals[20])
    assert usb.ring == b""  # the packet is still crossing


def test_two_lines_in_one_packet_are_read_before_m110_runs():
    with pty_printer("marlin2", usb_packet=64) as (server, port):
        send(port, numbered(0, "M110 N0"), numbered(1, "M115"))
        assert until_ok(port) == ["ok"]  # M110's
        assert until_ok(port)[0].startswith("FIRMWARE_NAME:")  # M115's: both lines were good
        send(port, numbered(2, "M105"))
        assert readline(port) == "Error:Line Number is not Last Line Number+1, Last Line: 0"
        assert readline(port) == "Resend: 1"
        assert server.simulator.record.commands() == ["M110 N0", "M115"]


def test_a_session_connects_and_prints_over_native_usb():
    # fails on a host that sends M115 behind the unacknowledged M110 (the printer "keeps asking
    # for line 1, which it already executed")
    session = PrinterSession("sim://generic_marlin?usb_packet=64&speedup=200", baud=115200,
                             command_buffer=4, rx_buffer=128, timeout=5.0)
    session.connect(timeout=20.0)
    try:
        job = [f"G1 X{i % 10} F6000" for i in range(40)]
        outcome = session.run_job(job, total_lines=len(job))
        simulator = session.link.serial.simulator
    finally:
        session.close()
    assert (outcome.state, outcome.reason, outcome.resends) == ("done", "", 0)
    ran = [c for c in simulator.record.commands() if c.startswith("G1")]
    assert ran == job


def test_a_move_of_fewer_steps_than_a_segment_is_folded_into_the_next():
    """Marlin's planner plans no segment under MIN_STEPS_PER_SEGMENT (6) steps: its distance
    goes with the next one, and M114's Count (the planner's position) lags until then (seen
    on the real firmware, tests/test_real_marlin.py)."""
    from drivers.sim.simulator import Simulator

    sim = Simulator("generic_marlin", boot_time=0.0)
    job = ["G92 X0 Y0 Z0", "G91", "G1 X0.05 F6000", "M114", "G1 X0.05", "M114", "G1 X0.0125",
           "M400", "M114"]
    sim.host_write("".join(f"{line}\n" for line in job).encode(), 0.0)
    sim.run_until(10.0)
    counts = [text for _, way, text in sim.transcript if way == "<" and "Count" in text]
    assert [c.split("Count ")[1] for c in counts] == ["X:0 Y:0 Z:0", "X:8 Y:0 Z:0",
                                                        "X:8 Y:0 Z:0"]
    assert [c.split(" Y:")[0] for c in counts] == ["X:0.05", "X:0.10", "X:0.11"]
    planned = [e for e in sim.record if e.command.startswith("G1")]
    assert [e.end > e.start for e in planned] == [False, True, False]
