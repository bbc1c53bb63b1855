"""The real-firmware lane: adahost against Marlin's own firmware (bugfix-2.1.x, its Linux HAL)
behind a pty, from ../shared/firmware/marlin-linux (skipped with the reason where it or socat is
absent). tests/real_marlin.py starts and always stops it.

What the simulator models, checked against the firmware it models: the handshake (right after
start and after a reopen, with the firmware still busy from the last session), every line of a
job run exactly once (relative moves whose final M114 step counts say so), checksum errors on
the wire, M109/M190 waits with `busy: processing`, M155 auto-reports, a cancel during a heater
wait (M108 through the emergency parser), M112.

The firmware spins both cores while it runs: one instance for the module, small jobs, the
halting test last. Moves run in real time (about 175 G1 lines/s with the planner full).
"""
from __future__ import annotations

import re
import subprocess
import sys
import time

import pytest
import serial

from drivers.printer import JobOutcome, LogLine, PrinterSession
from drivers.errors import ConnectionLost
from real_marlin import BAUD, ROOT, CorruptingRelay, RealMarlin, Trace, skip_reason

pytestmark = [pytest.mark.firmware, pytest.mark.xdist_group("real_marlin"),
              pytest.mark.skipif(skip_reason() is not None, reason=skip_reason() or "")]

STEPS_PER_MM = (80, 80, 400)  # the stock configuration's DEFAULT_AXIS_STEPS_PER_UNIT
STEP = 1.0 / STEPS_PER_MM[0]  # moves of whole steps, so the step counts are exact
JOB_TIMEOUT_S = 60.0  # a job that has not ended by then is stuck: the test fails
COUNT = re.compile(r"Count X:\s*(-?\d+) Y:\s*(-?\d+) Z:\s*(-?\d+)")


@pytest.fixture(scope="module")
def marlin(tmp_path_factory):
    with RealMarlin(tmp_path_factory.mktemp("marlin")) as firmware:
        yield firmware


def session_on(port: str, **options) -> PrinterSession:
    session = PrinterSession(port, baud=BAUD, command_buffer=4, rx_buffer=128,
                             log_traffic=True, **options)
    session.trace = Trace(session.protocol)
    try:
        session.connect(timeout=20.0)
    except ConnectionLost as exc:
        raise AssertionError(f"{exc}\n{session.trace.tail()}") from None
    return session


def run(session: PrinterSession, lines: list[str], *, during=None) -> tuple[JobOutcome, list]:
    """Run a job, with a watchdog: (outcome, every event). `during(events)` runs meanwhile on
    the test's thread (for a cancel at a known point)."""
    events: list = []
    job = session.start_job(lines, total_lines=len(lines), on_event=events.append)
    if during is not None:
        during(events)
    outcome = job.wait(JOB_TIMEOUT_S)
    assert outcome is not None, (f"the job did not end within {JOB_TIMEOUT_S:.0f} s (stuck):\n"
                                 f"{session.trace.tail()}")
    return outcome, events


def received(events: list) -> list[str]:
    return [e.text for e in events if isinstance(e, LogLine) and e.direction == "received"]


def relative_moves(n: int, start=(50.0, 50.0)) -> tuple[list[str], tuple[int, int]]:
    """A job of `n` tiny relative moves of different sizes (at most 0.125 mm), ending with
    M114; and the step counts it must end at. A line run twice or skipped changes them."""
    lines = ["G90", f"G1 X{start[0]:.4f} Y{start[1]:.4f} F6000", "G91"]
    x, y = round(start[0] * STEPS_PER_MM[0]), round(start[1] * STEPS_PER_MM[1])
    for k in range(n):
        # in steps, at least MIN_STEPS_PER_SEGMENT (6): Marlin's planner drops a shorter
        # move and adds it to the next, so M114's Count would lag the last few; one way only,
        # as a reversal stops the head each time (about 13 lines/s instead of 175)
        dx, dy = k % 5 + 6, k % 3 + 6
        lines.append(f"G1 X{dx * STEP:.4f} Y{dy * STEP:.4f}")
        x, y = x + dx, y + dy
    return lines + ["G90", "M400", "M114"], (x, y)  # M114 reports the planner's position


def counts(texts: list[str]) -> tuple[int, int]:
    found = [COUNT.search(t) for t in texts]
    found = [m for m in found if m]
    assert found, f"no M114 answer among {texts[-10:]}"
    return int(found[-1].group(1)), int(found[-1].group(2))


def test_handshake_right_after_start_and_after_reopens(marlin):
    """Fails on a host that sends M115 behind an unacknowledged M110: Marlin reads both into
    its queue, counting N1, then M110 runs and sets the count back to 0; the next line is
    refused for ever ("keeps asking for line 1, which it already executed")."""
    session = session_on(marlin.port)  # the boot banner is still waiting in the pty
    try:
        assert session.firmware.name.startswith("Marlin bugfix-2.1.x")
        assert session.firmware.capabilities.get("EMERGENCY_PARSER") is True
        outcome, events = run(session, ["G4 P0", "M105", "G4 P0"])
    finally:
        session.close()
    assert (outcome.state, outcome.resends) == ("done", 0), outcome
    for attempt in range(6):
        # reopened while the firmware still runs a dwell from "the last session", so the
        # handshake arrives while its queue reads ahead: the race, every time
        with serial.Serial(marlin.port, BAUD, timeout=1) as port:
            port.write(b"G4 P300\n")
        session = session_on(marlin.port)
        try:
            outcome, events = run(session, ["G4 P0", "M105", "G4 P0"])
        finally:
            session.close()
        assert (outcome.state, outcome.reason, outcome.resends) == ("done", "", 0), attempt
        assert not [t for t in received(events) if t.startswith(("Error", "Resend"))]


def test_each_line_of_a_relative_job_runs_exactly_once(marlin):
    lines, expected = relative_moves(80)
    session = session_on(marlin.port)
    try:
        outcome, events = run(session, lines)
    finally:
        session.close()
    assert (outcome.state, outcome.last_confirmed_line) == ("done", len(lines)), outcome
    assert counts(received(events)) == expected


def m114_counts(port: str) -> tuple[int, int]:
    session = session_on(port)
    try:
        outcome, events = run(session, ["M114"])
    finally:
        session.close()
    assert outcome.state == "done", outcome
    return counts(received(events))


def test_adahost_print_streams_a_file_to_real_marlin(marlin, tmp_path):
    lines, expected = relative_moves(50, start=(40.0, 60.0))
    gcode = tmp_path / "moves.gcode"
    gcode.write_text("\n".join(lines) + "\n")
    done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(gcode), "--port",
                           marlin.port, "--profile", "generic_marlin"], capture_output=True,
                          text=True, timeout=JOB_TIMEOUT_S, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("adahost: done: 56 lines"), done.stdout
    assert m114_counts(marlin.port) == expected  # the firmware keeps its position


def test_checksum_errors_on_the_wire_are_resent_and_run_once(marlin):
    lines, expected = relative_moves(110, start=(60.0, 40.0))
    with CorruptingRelay(marlin.port, every=9) as relay:
        session = session_on(relay.port)
        try:
            outcome, events = run(session, lines)
        finally:
            session.close()
    assert outcome.state == "done", outcome
    assert len(relay.corrupted) >= 10
    texts = received(events)
    mismatches = [t for t in texts if t.startswith("Error:checksum mismatch")]
    assert mismatches, texts[-20:]
    assert outcome.resends >= len(mismatches) > 0
    assert counts(texts) == expected


def test_m155_auto_reports_come_while_the_host_asks_nothing(marlin):
    session = session_on(marlin.port)  # M155 S2 goes out at the handshake (AUTOREPORT_TEMP)
    try:
        outcome, events = run(session, ["G4 S3", "M105"])
    finally:
        session.close()
    assert outcome.state == "done", outcome
    sent = [e.text for e in events if isinstance(e, LogLine) and e.direction == "sent"]
    # heater states with no ok and no W: (M109's wait lines have one) are the auto-reports
    reports = [t for t in received(events)
               if re.search(r"T:[\d.]+ /[\d.]+ B:", t) and not t.startswith("ok")
               and "W:" not in t]
    assert reports, received(events)


def heater_wait_running(events: list) -> None:
    """Returns once the firmware has said both `busy: processing` and a wait line."""
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while True:
        texts = received(events[:])
        if any("busy: processing" in t for t in texts) and any(
                re.search(r"T:[\d.]+ /[\d.]+ B:.* W:", t) for t in texts):
            return
        assert time.monotonic() < deadline, "the heater wait never began"
        time.sleep(0.05)


@pytest.mark.parametrize("heat, wait", [("M140 S120", "M190 S120"), ("M104 S250", "M109 S250")],
                         ids=["M190", "M109"])
def test_a_heater_wait_says_busy_and_a_cancel_ends_it_through_the_emergency_parser(
        marlin, heat, wait):
    # targets this board's crude heaters do not reach within the test: without M108 the wait
    # would go on until the heating watchdog stopped the firmware
    session = session_on(marlin.port)

    def cancel_in_wait(events):
        heater_wait_running(events)
        session.cancel()

    try:
        job = [heat, wait] + ["G4 P0"] * 10
        outcome, events = run(session, job, during=cancel_in_wait)
        after, after_events = run(session, ["M105"])
    finally:
        session.close()
    assert outcome.state == "cancelled", outcome
    assert 2 <= outcome.last_confirmed_line < len(job)  # the wait, and what was in flight
    sent = [e.text for e in events if isinstance(e, LogLine) and e.direction == "sent"]
    assert "M108" in sent
    assert [c for c in ("M104 S0", "M140 S0", "M84") if any(f" {c}*" in s for s in sent)] == [
        "M104 S0", "M140 S0", "M84"]
    targets = [t for t in received(after_events) if t.startswith("ok T:")]
    assert targets, received(after_events)
    assert re.search(r"T:[\d.]+ /0\.00 B:[\d.]+ /0\.00", targets[-1]), targets  # heaters off


def test_m112_halts_the_firmware(marlin):
    """Last: the firmware stays halted until it is restarted."""
    session = session_on(marlin.port)

    def stop_in_wait(events):
        heater_wait_running(events)
        session.emergency_stop()

    try:
        outcome, events = run(session, ["M104 S250", "M109 S250", "G4 P0"],
                              during=stop_in_wait)
    finally:
        session.close()
    assert outcome.state == "cancelled" and "M112" in outcome.reason, outcome
    with serial.Serial(marlin.port, BAUD, timeout=2) as port:
        port.write(b"M105\n")
        said = port.read(4096).decode(errors="replace").splitlines()
    # it answered M105 until M112 (the session's handshake and the wait lines); not now
    assert any(t.startswith(" T:") for t in received(events))
    assert not any(t.startswith("ok") for t in said), said
    marlin.stop()
