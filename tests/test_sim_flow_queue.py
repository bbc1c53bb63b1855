"""The host's flow rules against the simulator's reading: a job that blocks the firmware.

Fast short moves, then slow 40 s moves that fill the planner (each further G1 waits for a
slot), then M400 with more lines behind it, streamed by PrinterSession over sim://. Under the
"queue" rule the host keeps more than BUFSIZE lines in flight, counting only those beyond the
oldest BUFSIZE against the RX ring; that is safe only because Marlin 1.1/2.x read serial into
free queue slots while a command blocks. The simulator is the judge: no byte lost, no line
error, no resend, every job line executed once and in order.
"""
from __future__ import annotations

import pytest

from drivers.printer import PrinterSession
from host.config import load_printer
from print_helpers import HOUSEKEEPING, sim_url

SPEEDUP = 2000  # ~1,000 sim s of motion in about half a real second


def blocking_job() -> list[str]:
    lines = ["G92 X0 Y0 Z0 E0", "M83"]
    lines += [f"G1 X{50 + (i % 10) * 0.3:.3f} Y{50 + (i % 7) * 0.3:.3f} E0.01 F6000"
              for i in range(300)]
    lines += [f"G1 X{50 if i % 2 else 90} Y60 E0.5 F60" for i in range(20)]  # 40 mm at 1 mm/s
    lines.append("M400")
    lines += [f"G1 X{60 + (i % 10) * 0.3:.3f} Y{60 + (i % 7) * 0.3:.3f} E0.01 F6000"
              for i in range(60)]
    return lines


def most_lines_in_flight(sim) -> int:
    """The most numbered lines the host had written and not yet seen an ok for."""
    in_flight = most = 0
    for _, direction, text in sim.transcript:
        if direction == ">":
            in_flight += sum(1 for line in text.splitlines() if line.startswith("N"))
        else:
            in_flight -= text == "ok" or text.startswith("ok ")
        most = max(most, in_flight)
    return most


@pytest.mark.parametrize("printer, flow", [("generic_marlin", "queue"), ("raise3d_n2", "queue"),
                                           ("ultimaker2plus", None)])
@pytest.mark.parametrize("latency_ms", [0, 8])
def test_a_blocking_job_loses_nothing_under_the_flow_rule(printer, flow, latency_ms):
    serial = load_printer(printer).serial
    session = PrinterSession(sim_url(printer, speedup=SPEEDUP, latency_ms=latency_ms),
                             baud=serial.baud, command_buffer=serial.command_buffer,
                             rx_buffer=serial.rx_buffer, firmware=serial.firmware, flow=flow,
                             poll_interval=1e9)
    session.connect(timeout=20.0)
    sim = session.link.serial.simulator
    lines = blocking_job()
    try:
        outcome = session.run_job(lines, total_lines=len(lines))
    finally:
        session.close()
    assert outcome.state == "done", outcome
    sim.inbound.deliver(sim.now)
    assert sim.inbound.dropped == 0
    assert outcome.resends == 0
    assert [t for _, d, t in sim.transcript if d == "<" and t.startswith(("Error", "Resend"))] \
        == []
    executed = [e.command for e in sim.record
                if e.line_number is not None and not e.command.startswith(HOUSEKEEPING)]
    assert executed == lines
    if flow == "queue":  # the rule was exercised: more lines in flight than the queue holds
        assert most_lines_in_flight(sim) > serial.command_buffer
