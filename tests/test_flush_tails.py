"""A line a receive-buffer flush cut, whose rest Marlin 2 runs unchecked (drivers/flush_tails.py).

Each case is one exact interleaving on the firmware model (tests/marlin_model.py): a line of
the window is corrupted, the firmware flushes its receive buffer while the line behind it is
half there, and the rest of that line arrives without its `N`. Where the rest begins at its
command, Marlin 2 runs it out of order and says only `ok`: the job must then stop and say
where, never end "done". Where it begins anywhere else it is an unknown command, and the job
must run every line once, in order.
"""
from __future__ import annotations

from drivers.marlin import JobEnded
from test_marlin_properties import EXPECTED, JOB, Run, connect


def cut_behind_a_fault(firmware: str, cut_at: bytes) -> Run:
    """The window's second line corrupted; the flush it causes catches the third line with
    its bytes up to `cut_at` (its first occurrence in that line) in the receive buffer."""
    run = Run(4, 128, firmware=firmware)
    run.proto.use_firmware(firmware)
    connect(run)
    run.proto.start_job(JOB)
    run.pump_out()
    fw = run.firmware
    lines = bytes(fw.wire).split(b"\n")
    second = len(lines[0]) + 1
    third = second + len(lines[1]) + 1
    assert lines[2].startswith(b"N") and cut_at in lines[2]
    fw.wire[third - 3] ^= 0x01  # a digit of the second line's checksum: it fails the check
    fw.deliver(third + lines[2].index(cut_at) + len(cut_at))
    while fw.parse():
        pass
    assert fw.cut_tail, "the flush did not cut the third line"
    run.drain()
    return run


def ended(run: Run) -> JobEnded:
    ends = [e for e in run.events if isinstance(e, JobEnded)]
    assert len(ends) == 1, ends
    return ends[0]


def test_a_tail_run_unchecked_stops_the_job_and_says_after_which_line():
    run = cut_behind_a_fault("marlin2", b" ")  # the rest is "G1 X.. Y.. E..*cs": it runs
    assert run.firmware.unchecked_runs == 1
    end = ended(run)
    assert end.state == "cancelled", end
    assert "never sent as a numbered line" in end.reason
    second_job_line = JOB.index(EXPECTED[1]) + 1  # the line the printer asked for again
    assert f"after it asked for job line {second_job_line} again" in end.reason
    executed = run.firmware.job_commands()
    # the third line's rest ran before the second (asked for again) and then once more
    assert executed[0] == EXPECTED[0] and executed[1].startswith(EXPECTED[2] + "*")
    assert executed[2:4] == EXPECTED[1:3]
    assert len(executed) < len(EXPECTED)  # and the job stopped soon after
    # heaters and motors off once the lines in flight ran
    assert executed[-3:] == ["M104 S0", "M140 S0", "M84"]


def test_an_m105_behind_the_lines_sent_again_proves_no_tail_ran():
    run = cut_behind_a_fault("marlin2", b" G")  # the rest is "1 X..": an unknown command
    assert run.firmware.unchecked_runs == 0
    end = ended(run)
    assert (end.state, end.reason) == ("done", ""), end
    assert run.firmware.job_commands() == EXPECTED
    m105s = [c for c in run.sent.values() if c == "M105"]
    assert len(m105s) == 2, "an M105 behind the lines sent again, and the closing one"


def test_firmware_that_refuses_starred_tails_needs_no_check():
    # Marlin 1.x answers such a tail "No Line Number with checksum" and runs nothing
    run = cut_behind_a_fault("marlin1", b" ")
    assert run.firmware.unchecked_runs == 0
    assert ended(run).state == "done"
    assert run.firmware.job_commands() == EXPECTED
    assert list(run.sent.values()).count("M105") == 1  # only the closing one
