"""The faults a job cannot survive, on every shared model: the job must stop safely and say why.

Each model (sliced with the default settings) is printed via `sim://` with one stopping fault
triggered a few hundred lines in, past the heat-up and into the first layer's moves, so each
run is short. The simulator is the judge:

- the outcome names the fault (thermal runaway, reset, unplugged port, a printer gone silent);
- what the printer executed is the job's first k lines, each once, in order, and the last of
  them started within one simulated second of the fault;
- after the fault the host sent at most the lines the flow window allowed, no heater on, and
  no job line at all once it had reported the outcome;
- the printer is left with its heaters off where it can still be reached (runaway, reset);
- `last_confirmed_line` never claims a line the printer did not execute.
"""
from __future__ import annotations

import pytest

from conftest import shared_model, shared_model_params
from drivers.marlin_parse import command_code
from print_helpers import (assert_prefix_once_in_order, expected_commands, host_writes_after,
                           is_job_command, job_record, print_file, print_over_pty, sim_url,
                           sliced)

__all__ = ["sliced"]  # the session fixture, imported to be found

FAULT_LINE = 400  # a line number past the heat-up (the first ten commands), among the moves
SPEEDUP = 2000
HEATERS = ("M104", "M109", "M140", "M190")
TIMEOUT = 0.2  # real s; a silent printer is given up after (1 + max_probes) of these

# fault -> (outcome state, words the reason must contain)
STOPPING = {
    "runaway": ("printer_error", "Thermal Runaway"),
    "reset": ("reset", "restarted"),
    "unplug": ("connection_lost", "disconnected"),
    "silent": ("connection_lost", "stopped answering"),
}


@pytest.mark.parametrize("fault", list(STOPPING))
@pytest.mark.parametrize("stl", shared_model_params())
def test_a_stopping_fault_ends_every_model_safely(stl, fault, sliced):
    gcode = sliced(stl)
    url = sim_url("generic_marlin", speedup=SPEEDUP, **{f"{fault}_line": FAULT_LINE})
    assert_stopped_safely(print_file(url, gcode, timeout=TIMEOUT), gcode, fault)


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(STOPPING))
def test_a_stopping_fault_over_the_pseudo_terminal(fault, sliced):
    """The same over a real pty, where an unplugged printer is a closed device, not an
    exception the URL handler raises."""
    gcode = sliced(shared_model("xyz_calibration_cube_20mm.stl"))
    run = print_over_pty(gcode, timeout=TIMEOUT, speedup=SPEEDUP,
                         **{f"{fault}_line": FAULT_LINE})
    # a vanished tty reads as EOF ("device disconnected") or, if an ioctl notices first, as
    # "[Errno 5] Input/output error"; both are told as "disconnected" (drivers/serial_link.py)
    assert_stopped_safely(run, gcode, fault)


def assert_stopped_safely(run, gcode, fault: str, words: str | None = None) -> None:
    sim, outcome = run.sim, run.outcome

    state, usual_words = STOPPING[fault]
    words = usual_words if words is None else words
    assert outcome.state == state and words in outcome.reason, outcome
    if fault == "unplug":
        assert run.session.port in outcome.reason, "the reason names the port"
    assert fault in run.watch.times, f"the {fault} fault never fired"
    t_fault = run.watch.times[fault]

    executed = assert_prefix_once_in_order(sim, gcode)
    record = job_record(sim)
    last_number, _, last_start = record[-1]
    assert FAULT_LINE - 2 * run.command_buffer <= last_number <= FAULT_LINE, \
        "the printer ran up to the fault, not past it"
    assert last_start <= t_fault + 1.0, \
        f"a job line ran {last_start - t_fault:.2f} sim s after the {fault}"

    # The host cannot know before the printer says so (or falls silent): the oks already on
    # the wire may each free a slot, so one window's worth of new lines on top of the window
    # in flight is allowed; a host that kept streaming would send thousands.
    after_fault = [(at, n, c) for at, n, c in host_writes_after(sim, t_fault)
                   if is_job_command(c)]
    new_numbers = {n for _, n, _ in after_fault if n is not None and n > last_number}
    assert len(new_numbers) <= 2 * run.command_buffer, \
        f"the host kept streaming after the {fault}: {len(new_numbers)} new job lines"
    assert not [c for at, _, c in after_fault if at > run.ended_at], \
        "job lines (moves among them) were sent after the host reported the outcome"
    heating = [c for _, _, c in after_fault if command_code(c) in HEATERS
               and not c.split()[1:2] == ["S0"]]
    assert not heating, f"heaters switched on after the {fault}: {heating}"
    if fault in ("runaway", "reset"):  # the printer is still there: it must be left cold
        assert sim.firmware.hotend.target == 0 and sim.firmware.bed.target == 0

    confirmed = sum(1 for index, _ in expected_commands(gcode)
                    if index <= outcome.last_confirmed_line)
    assert 0 < confirmed <= executed, "the outcome claims a line the printer did not run"
    # lines run whose ok never came: the queue's and the oks lost on the wire (unplug)
    assert executed - confirmed <= 2 * run.command_buffer


@pytest.mark.parametrize("message", [
    "device reports readiness to read but returned no data (device disconnected or multiple "
    "access on port?)",
    "read failed: [Errno 5] Input/output error",
    "[Errno 5] Input/output error",  # os.write on a pty whose firmware end is gone
])
def test_a_vanished_port_is_told_as_disconnected_however_it_fails(message):
    import serial

    from drivers.serial_link import _port_failure

    told = _port_failure(serial.SerialException(message))
    assert told.startswith("disconnected (the port went away") and message in told
    assert _port_failure(serial.SerialException("read failed: parity")) == "read failed: parity"
