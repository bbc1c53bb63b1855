"""Printing through the simulated printer: the session, the link and the protocol together.

Every shared model is sliced and printed over a real pseudo-terminal (drivers.sim.pty_server,
plain pyserial on the client side) without faults; the fault matrix runs through `sim://` URLs
on the smallest shared model and the shipped bracket (one fault run also over the pty), with
the simulator's record as the judge: every job line executed exactly once and in order, or
the job stopped with a clear reason within one simulated second of the fault.

Budget: the heavy models stream once each at a high speed-up; faults use the small parts.
"""
from __future__ import annotations

import threading
from pathlib import Path

import pytest

from conftest import EXAMPLE_STL, shared_model, shared_model_params
from drivers.marlin_parse import clean_command, command_code
from drivers.printer import JobOutcome, PrinterSession
from host.job import count_lines, file_lines

HOUSEKEEPING = ("M105", "M108", "M110", "M115", "M155")  # the host's own commands
FAST = 20000  # sim seconds per real second for fault-free prints
FAULTY = 2000  # slower, so a lost ok costs little sim time


@pytest.fixture(scope="module")
def sliced(tmp_path_factory):
    """G-code files sliced once per (model, printer) for the whole module."""
    cache: dict[tuple[Path, str], Path] = {}

    def slice_for(stl: Path, printer: str = "generic_marlin") -> Path:
        key = (stl, printer)
        if key not in cache:
            from host.job import sliced_gcode
            from host.slice_options import resolve_settings

            profile, settings = resolve_settings(printer, "paper")
            out = tmp_path_factory.mktemp("gcode") / f"{stl.stem}-{printer}.gcode"
            cache[key] = sliced_gcode(stl, settings, profile.machine, keep=out).path
        return cache[key]
    return slice_for


def expected_commands(path: Path) -> list[str]:
    commands = (clean_command(line) for line in file_lines(path))
    return [c for c in commands if c and command_code(c) != "M110"]


def job_record(simulator) -> list[tuple[int, str]]:
    """(line number, command) of the numbered job lines the printer executed."""
    return [(e.line_number, e.command) for e in simulator.record
            if e.line_number is not None and not e.command.startswith(HOUSEKEEPING)]


def print_file(port: str, gcode: Path, printer: str = "generic_marlin", *,
               timeout: float = 5.0, simulator=None, clock=None):
    from host.config import load_printer

    serial = load_printer(printer).serial
    session = PrinterSession(port, baud=serial.baud, command_buffer=serial.command_buffer,
                             rx_buffer=serial.rx_buffer, firmware=serial.firmware,
                             timeout=timeout)
    session.connect(timeout=20.0)
    sim = simulator or session.link.serial.simulator
    sim_clock = clock or session.link.serial.clock
    ended_at = {}

    def on_event(event):
        if isinstance(event, JobOutcome):
            ended_at["sim"] = sim_clock.now()

    try:
        outcome = session.run_job(file_lines(gcode), total_lines=count_lines(gcode),
                                  on_event=on_event)
    finally:
        session.close()
    return outcome, sim, ended_at.get("sim"), session


def assert_exactly_once_in_order(sim, gcode: Path) -> None:
    record = job_record(sim)
    numbers = [n for n, _ in record]
    assert numbers == sorted(set(numbers)), "a line number executed twice or out of order"
    assert [c for _, c in record] == expected_commands(gcode)


@pytest.mark.parametrize("stl", shared_model_params())
def test_every_shared_model_prints_over_a_pseudo_terminal(stl, sliced):
    from drivers.sim.options import SimOptions
    from drivers.sim.pty_server import PtyServer

    gcode = sliced(stl)
    with PtyServer(SimOptions.parse("generic_marlin", {"speedup": str(FAST)})) as server:
        outcome, sim, _, _ = print_file(server.path, gcode, simulator=server.simulator,
                                        clock=server.clock)
    assert outcome.state == "done", outcome
    assert outcome.last_confirmed_line == count_lines(gcode)
    assert_exactly_once_in_order(sim, gcode)


@pytest.mark.parametrize("printer", ["ultimaker2plus", "raise3d_n2", "generic_marlin"])
def test_the_bracket_prints_on_each_printer_via_sim_url(printer, sliced):
    gcode = sliced(EXAMPLE_STL, printer)
    outcome, sim, _, session = print_file(f"sim://{printer}?speedup={FAST}", gcode, printer)
    assert outcome.state == "done", outcome
    assert_exactly_once_in_order(sim, gcode)
    assert session.temperature_history, "temperatures were reported during the print"
    assert max(r.hotend for r in session.temperature_history) > 150


# Faults the job survives: everything arrives exactly once, in order. Noise stays low: two
# flips of the same bit in one line cancel out in Marlin's XOR checksum, and no host can see
# that (at 0.002 per byte a 9,000-line job gets such a line).
SURVIVABLE = {
    "corrupt": "corrupt=0.02",
    "noise": "noise=0.0005",
    "drop_line": "drop_line=0.01",
    "drop_ok": "drop_ok=0.01",
    "garble": "garble=0.01",
    "spurious_resend": "spurious_resend=0.02",
    "all_at_once": "corrupt=0.005&drop_line=0.003&drop_ok=0.003&garble=0.003"
                   "&spurious_resend=0.005&noise=0.0002",
}


def small_part() -> Path:
    return shared_model("xyz_calibration_cube_20mm.stl")


@pytest.mark.parametrize("fault", list(SURVIVABLE))
@pytest.mark.parametrize("printer", ["generic_marlin", "ultimaker2plus"])
def test_survivable_faults_still_print_exactly_once_in_order(fault, printer, sliced):
    gcode = sliced(small_part(), printer)
    url = f"sim://{printer}?speedup={FAULTY}&seed=7&{SURVIVABLE[fault]}"
    outcome, sim, _, session = print_file(url, gcode, printer, timeout=0.3)
    assert outcome.state == "done", outcome
    assert_exactly_once_in_order(sim, gcode)
    if fault in ("corrupt", "drop_line", "noise"):
        assert outcome.resends > 0, "the fault was expected to cause resends"


def test_faults_over_the_pseudo_terminal(sliced):
    from drivers.sim.options import SimOptions
    from drivers.sim.pty_server import PtyServer

    gcode = sliced(small_part())
    options = SimOptions.parse("generic_marlin", {"speedup": str(FAULTY), "seed": "3",
                                                  "corrupt": "0.01", "drop_ok": "0.005"})
    with PtyServer(options) as server:
        outcome, sim, _, _ = print_file(server.path, gcode, simulator=server.simulator,
                                        clock=server.clock, timeout=0.3)
    assert outcome.state == "done", outcome
    assert outcome.resends > 0
    assert_exactly_once_in_order(sim, gcode)


def fault_time(sim, text: str) -> float:
    return next(t for t, direction, line in sim.transcript if direction == "<" and text in line)


def last_job_write(sim) -> float:
    """Sim time of the host's last write that carried a job line."""
    from marlin_model import numbered

    times = [t for t, direction, data in sim.transcript if direction == ">" and any(
        not c.startswith(HOUSEKEEPING) for _, c in numbered(data.encode("latin-1")))]
    return max(times)


@pytest.mark.parametrize("printer", ["generic_marlin", "ultimaker2plus"])
def test_thermal_runaway_stops_the_job_at_once(printer, sliced):
    gcode = sliced(small_part(), printer)
    outcome, sim, ended, _ = print_file(f"sim://{printer}?speedup={FAULTY}&runaway_line=400",
                                        gcode, printer)
    assert outcome.state == "printer_error" and "Thermal Runaway" in outcome.reason
    t = fault_time(sim, "Thermal Runaway")
    assert last_job_write(sim) <= t + 1.0
    executed = [c for _, c in job_record(sim)]
    assert executed == expected_commands(gcode)[:len(executed)]
    assert 300 < outcome.last_confirmed_line < count_lines(gcode)


def test_a_reset_mid_print_stops_and_never_carries_on(sliced):
    gcode = sliced(small_part())
    outcome, sim, _, _ = print_file(f"sim://generic_marlin?speedup={FAULTY}&reset_line=500",
                                    gcode)
    assert outcome.state == "reset" and "restarted" in outcome.reason
    t = fault_time(sim, "start")  # the first banner is the one on opening the port
    banners = [t for t, d, line in sim.transcript if d == "<" and line.strip() == "start"]
    assert len(banners) == 2
    t = banners[1]
    assert last_job_write(sim) <= t + 1.0
    after = [e for e in sim.record if e.start > t and not e.command.startswith(HOUSEKEEPING)]
    assert after == [], "job lines ran on the printer after it reset"


def test_an_unplugged_port_ends_the_job_as_connection_lost(sliced):
    gcode = sliced(small_part())
    outcome, sim, _, _ = print_file(f"sim://generic_marlin?speedup={FAULTY}&unplug_line=600",
                                    gcode)
    assert outcome.state == "connection_lost" and outcome.reason
    assert 500 < outcome.last_confirmed_line < count_lines(gcode)
    executed = [c for _, c in job_record(sim)]
    assert executed == expected_commands(gcode)[:len(executed)]


def test_silent_firmware_ends_the_job_after_the_probes(sliced):
    gcode = sliced(small_part())
    outcome, sim, _, session = print_file(
        f"sim://generic_marlin?speedup={FAULTY}&silent_line=300", gcode, timeout=0.2)
    assert outcome.state == "connection_lost" and "stopped answering" in outcome.reason
    assert session.protocol.stats.probes >= 1


def test_cancel_mid_print_turns_heaters_and_motors_off(sliced):
    gcode = sliced(small_part())
    session = PrinterSession(f"sim://generic_marlin?speedup={FAULTY}", baud=115200,
                             command_buffer=4, rx_buffer=128)
    session.connect(timeout=20.0)
    cancelled = threading.Event()

    def on_event(event):
        if type(event).__name__ == "Progress" and event.lines_confirmed > 1000 and \
                not cancelled.is_set():
            cancelled.set()
            session.cancel()

    try:
        outcome = session.run_job(file_lines(gcode), total_lines=count_lines(gcode),
                                  on_event=on_event)
    finally:
        session.close()
    sim = session.link.serial.simulator
    assert outcome.state == "cancelled"
    commands = [c for c in sim.record.commands() if not c.startswith(HOUSEKEEPING)]
    assert commands[-3:] == ["M104 S0", "M140 S0", "M84"]
    job = commands[:-3]
    assert job == expected_commands(gcode)[:len(job)]
    assert 1000 < len(job) < len(expected_commands(gcode)) - 1000  # stopped, not finished
    assert outcome.last_confirmed_line > 1000
