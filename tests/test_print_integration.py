"""Printing through the simulated printer: the session, the link and the protocol together.

The fault matrix (the stopping faults are in test_print_stopping_faults.py):

- every shared model, sliced with the default settings, prints (its job's first 30,000 lines)
  over a real pseudo-terminal with ALL the recoverable faults switched on together, at rates scaled to the job so each
  fires about a dozen times (the FaultWatch proves each did);
- each recoverable fault on its own, at stress rates, on the smallest model on the generic
  Marlin and the Ultimaker 2+ firmware (whose replies and line reading differ most);
- a small part built here fault-free on each printer profile, and a cancelled print of the
  shipped bracket (the two that need no ../shared).

The simulator's record is the judge: every job line executed exactly once and in order.
Budget: the shared models' job heads (at most 30,000 lines each, about 150,000 in all), printed
once each wherever pytest-xdist runs their test (two at a time), most of this file's time.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import EXAMPLE_STL, shared_model, shared_model_params
from host.job import count_lines
from print_helpers import (HOUSEKEEPING, RANDOM_FAULTS, assert_exactly_once_in_order,
                           expected_commands, print_file, print_over_pty, sim_url, sliced,
                           speedup_for)

__all__ = ["sliced"]  # the session fixture, imported to be found

# Sim seconds per real second. The prints are CPU-bound, so a higher speed-up only makes sim
# time run ahead while the printer idles (and floods the host with 1 auto-report per 2 sim s);
# this keeps a whole print below 2**20 sim s, where the simulated link loses a byte to float
# rounding (see test_a_long_run_keeps_every_byte_past_two_to_the_twenty_sim_seconds).
SPEEDUP = 2000
EVENTS_PER_FAULT = 12  # expected firings of each fault per job (P(none) = e**-12 each)
PTY_WORKERS = 2  # prints at once: each waits on the link about half the time
# The shared models' jobs are 9,000-205,000 lines (577,000 in all, a third of the whole suite's
# CPU printed whole). A fault is handled the same whichever line it hits, and its rate is
# scaled to the job printed, so each model's first 30,000 lines (its start, heating and first
# layers; the whole job when shorter) carry each fault its dozen times at a quarter of the cost.
MIXED_FAULT_LINES = 30_000


def mixed_fault_rates(gcode) -> dict[str, float]:
    """Per-line (per-byte for noise) rates that make each fault fire ~EVENTS_PER_FAULT times."""
    commands = [c for _, c in expected_commands(gcode)]
    wire_bytes = sum(len(c) + len(f"N{len(commands)} *255\n") for c in commands)
    rates = {kind: EVENTS_PER_FAULT / len(commands) for kind in RANDOM_FAULTS}
    rates["noise"] = EVENTS_PER_FAULT / wire_bytes
    return rates


# A lost ok is probed after TIMEOUT_S; the job gives up after MAX_PROBES unanswered probes.
# The probe comes early so a dozen lost oks cost seconds, not minutes; the give-up comes late
# (8 s) because an in-process simulator starved by a loaded machine is no lost printer (the
# stopping faults, where giving up is the point, are in test_print_stopping_faults.py).
TIMEOUT_S, MAX_PROBES = 0.5, 15


def print_with_mixed_faults(gcode):
    return print_over_pty(gcode, timeout=TIMEOUT_S, max_probes=MAX_PROBES,
                          speedup=speedup_for(gcode, most=SPEEDUP), seed=5,
                          **mixed_fault_rates(gcode))


def job_head(gcode, folder, lines: int = MIXED_FAULT_LINES):
    """The first `lines` lines of a job (the whole job when shorter), as a file of its own."""
    with gcode.open("rb") as source:
        head = [raw for _, raw in zip(range(lines), source)]
    if len(head) < lines:
        return gcode
    path = folder / f"{gcode.stem}-head.gcode"
    path.write_bytes(b"".join(head))
    return path


@pytest.fixture(scope="module")
def mixed_fault_prints(sliced, tmp_path_factory):
    """start(stl) -> (the job printed, Future of its PrintRun): a model's job head prints over
    the pty with all recoverable faults when its own test asks, never for a model another
    xdist worker takes, so each prints once per run (starting them all here printed every
    model on every worker)."""
    pool = ThreadPoolExecutor(PTY_WORKERS, thread_name_prefix="pty-print")
    folder = tmp_path_factory.mktemp("heads")
    futures = {}

    def start(stl):
        if stl not in futures:
            job = job_head(sliced(stl), folder)
            futures[stl] = (job, pool.submit(print_with_mixed_faults, job))
        return futures[stl]
    try:
        yield start
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.parametrize("stl", shared_model_params())
def test_every_shared_model_prints_exactly_once_through_all_recoverable_faults(
        stl, mixed_fault_prints):
    gcode, started = mixed_fault_prints(stl)
    run = started.result()
    assert run.outcome.state == "done", run.outcome
    assert run.outcome.last_confirmed_line == count_lines(gcode)
    assert_exactly_once_in_order(run.sim, gcode)
    missing = [kind for kind in RANDOM_FAULTS if run.watch.counts[kind] == 0]
    assert not missing, f"faults that never fired: {missing} (fired: {dict(run.watch.counts)})"
    assert run.outcome.resends > 0


# Stress rates, one fault at a time. Noise stays low: two flips of the same bit in one line
# cancel out in Marlin's XOR checksum, and no host can see that (at 0.002 per byte a
# 9,000-line job gets such a line).
SINGLE = {
    "corrupt": 0.02,
    "noise": 0.0005,
    "drop_line": 0.01,
    "drop_ok": 0.004,  # each lost ok costs a probe's wait
    "garble": 0.004,
    "spurious_resend": 0.02,
}
REFUSED_LINES = ("corrupt", "noise", "drop_line")  # the firmware asks for these again


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(SINGLE))
@pytest.mark.parametrize("printer", ["generic_marlin", "ultimaker2plus"])
def test_each_recoverable_fault_alone_still_prints_exactly_once_in_order(fault, printer,
                                                                        sliced):
    gcode = sliced(shared_model("xyz_calibration_cube_20mm.stl"), printer)
    url = sim_url(printer, speedup=speedup_for(gcode, most=SPEEDUP), seed=7,
                  **{fault: SINGLE[fault]})
    run = print_file(url, gcode, printer, timeout=0.3)
    assert run.outcome.state == "done", run.outcome
    assert_exactly_once_in_order(run.sim, gcode)
    # at least once: the UM2 firmware acknowledges moves on receipt, where no spurious
    # resend follows, so on it that fault can only hit the few other commands
    assert run.watch.counts[fault] >= 1, f"{fault} never fired"
    assert set(run.watch.counts) == {fault}, "only the fault asked for fired"
    if fault in REFUSED_LINES:
        assert run.outcome.resends > 0, "a line the firmware refused must be sent again"


@pytest.fixture(scope="module")
def puck_stl(tmp_path_factory):
    """A 16 mm disc 5 mm tall: a whole job (~4,800 lines) that needs no ../shared."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=8.0, height=5.0, sections=48)
    mesh.apply_translation([0.0, 0.0, 2.5])
    path = tmp_path_factory.mktemp("parts") / "puck.stl"
    mesh.export(path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("printer", ["ultimaker2plus", "raise3d_n2", "generic_marlin"])
def test_a_part_prints_on_each_printer_profile(printer, puck_stl, sliced):
    gcode = sliced(puck_stl, printer)
    run = print_file(sim_url(printer, speedup=speedup_for(gcode, most=SPEEDUP)), gcode, printer)
    assert run.outcome.state == "done", run.outcome
    assert_exactly_once_in_order(run.sim, gcode)
    history = run.session.temperature_history
    assert history, "temperatures were reported during the print"
    assert max(r.hotend for r in history) > 150


def test_cancel_mid_print_turns_heaters_and_motors_off(sliced):
    gcode = sliced(EXAMPLE_STL)
    run = print_file(sim_url("generic_marlin", speedup=SPEEDUP), gcode, cancel_if=lambda e: (
        type(e).__name__ == "Progress" and e.lines_confirmed > 1000))
    outcome, sim = run.outcome, run.sim
    assert outcome.state == "cancelled"
    commands = [c for c in sim.record.commands() if not c.startswith(HOUSEKEEPING)]
    assert commands[-3:] == ["M104 S0", "M140 S0", "M84"]
    job = commands[:-3]
    expected = [c for _, c in expected_commands(gcode)]
    assert job == expected[:len(job)]
    # the cancel came once more than 1000 FILE lines were confirmed: every command on them ran
    # (comments make them fewer than 1000 commands; a loaded host cancels right at line 1001)
    confirmed_commands = sum(1 for n, _ in expected_commands(gcode) if n <= 1000)
    assert confirmed_commands < len(job) < len(expected) - 1000  # stopped, not finished
    assert outcome.last_confirmed_line > 1000


def test_cancel_while_heating_breaks_the_wait_with_m108(sliced):
    """Cancelled in the start G-code's heater waits: the emergency parser ends the wait, the
    job stops without heating up, and the ok M108 earns in the queue is no line's."""
    gcode = sliced(EXAMPLE_STL)
    # a report with the bed's target set: M140 S60 went out, M190 is next or running
    run = print_file(sim_url("generic_marlin", speedup=10), gcode, cancel_if=lambda e: (
        type(e).__name__ == "TemperatureReading" and bool(e.bed_target)))
    outcome, sim = run.outcome, run.sim
    assert outcome.state == "cancelled", outcome
    record = list(sim.record)
    waits = [e for e in record if e.command.startswith(("M190", "M109"))]
    assert waits and all(e.end - e.start < 20.0 for e in waits), \
        "a wait ran on (heating the bed from cold takes minutes)"
    commands = [e.command for e in record if not e.command.startswith(HOUSEKEEPING)]
    assert commands[-3:] == ["M104 S0", "M140 S0", "M84"]
    assert not any(e.command.startswith("G1 ") and " E" in e.command for e in record), \
        "nothing was extruded"
