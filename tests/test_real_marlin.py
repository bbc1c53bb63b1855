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

import os
import re
import signal
import subprocess
import sys
import time

import pytest
import serial

from drivers.printer import JobOutcome, LogLine, PrinterSession, Progress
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
                                 f"{session.trace.tail()}\n{protocol_state(session.protocol)}")
    return outcome, events


def run_through_relay(marlin, lines: list[str], timeout: float | None = None, **faults):
    """Run a job on the firmware through a CorruptingRelay with `faults`: (outcome, events,
    relay, session), the session closed."""
    options = {} if timeout is None else {"timeout": timeout}
    with CorruptingRelay(marlin.port, **faults) as relay:
        session = session_on(relay.port, **options)
        try:
            outcome, events = run(session, lines)
        finally:
            session.close()
    return outcome, events, relay, session


def protocol_state(proto) -> str:
    """What a stuck protocol was waiting for, for the failure message."""
    window = [(sent.number, sent.command, sent.origin) for sent in proto.window]
    return (f"state {proto.state}, in flight {window}, next deadline {proto.next_deadline()}, "
            f"queued {list(getattr(proto, '_host_queue', []))}, stats {proto.stats}")


def stopped_for_a_cut_tail(outcome: JobOutcome, events: list) -> bool:
    """Whether the job stopped, safely, because the firmware ran a line's rest unchecked.

    Seen on CI once: the flush after a lost line cut the line behind it just before its G1,
    and this firmware ran the rest unchecked (a move run twice: counts one line long). No
    host that keeps lines in flight can prevent it; it must stop, say so and switch the
    heaters off (drivers/flush_tails.py)."""
    if outcome.state != "cancelled":
        return False
    assert "never sent as a numbered line" in outcome.reason, outcome
    sent = [e.text for e in events if isinstance(e, LogLine) and e.direction == "sent"]
    assert [c for c in ("M104 S0", "M140 S0", "M84") if any(f" {c}*" in s for s in sent)] \
        == ["M104 S0", "M140 S0", "M84"]
    return True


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
    outcome, events, relay, _ = run_through_relay(marlin, lines, every=9)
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


def test_lost_lines_are_asked_for_again_and_run_once(marlin):
    lines, expected = relative_moves(90, start=(30.0, 70.0))
    outcome, events, relay, _ = run_through_relay(marlin, lines, drop_every=11)
    assert len(relay.dropped) >= 5 and outcome.resends >= 1
    if stopped_for_a_cut_tail(outcome, events):
        return
    assert outcome.state == "done", outcome
    assert outcome.resends >= 5
    assert counts(received(events)) == expected


@pytest.mark.slow  # the M400's lost ok waits out the keepalive silence (about 11 s)
def test_lost_oks_are_found_by_a_probe_and_nothing_runs_twice(marlin):
    lines, expected = relative_moves(90, start=(70.0, 30.0))
    # a dwell first, as a print's heating is: the host hears `busy:` and so knows that this
    # firmware keeps saying it while a command blocks (drivers/liveness.py)
    lines = ["G4 S3"] + lines
    outcome, events, relay, session = run_through_relay(marlin, lines, timeout=2.0,
                                                        drop_ok_every=13)
    probes = session.protocol.stats.probes
    assert outcome.state == "done", outcome
    assert relay.dropped_oks >= 5 and probes >= 1
    assert counts(received(events)) == expected


@pytest.mark.slow  # a garbled ok is a lost one: some wait out a probe
def test_garbled_replies_cost_nothing_but_time(marlin):
    lines, expected = relative_moves(90, start=(50.0, 90.0))
    lines = ["G4 S3"] + lines  # busy: heard, as in the lost-ok test above
    outcome, events, relay, _ = run_through_relay(marlin, lines, timeout=2.0, garble_every=29)
    assert outcome.state == "done", outcome
    assert len(relay.garbled) >= 3
    assert counts(received(events)) == expected


def test_adahost_print_shows_the_firmwares_warnings_and_logs_the_wire(marlin, tmp_path):
    gcode = tmp_path / "cold.gcode"
    gcode.write_text("M83\n" + "".join(f"G1 X{10 + i} E0.2 F3000\n" for i in range(8))
                     + "M9999\n")
    log = tmp_path / "serial.log"
    done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(gcode), "--port",
                           marlin.port, "--profile", "generic_marlin", "--serial-log", str(log)],
                          capture_output=True, text=True, timeout=JOB_TIMEOUT_S, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    warnings = [w for w in done.stderr.splitlines() if w.startswith("adahost: printer warning")]
    assert [w.split(":")[1] for w in warnings] == [" printer warning at line 2 (G1 X10 E0.2 F3000)",
                                                   " printer warning at line 10 (M9999)"]
    assert "adahost: cold extrusion prevented: 8 times in this job" in done.stderr
    logged = log.read_text()
    assert logged.count("< echo: cold extrusion prevented") == 8
    assert "> N0 M110 N0*125" in logged and '< echo:Unknown command: "M9999"' in logged


def test_the_daemon_prints_on_real_marlin_with_its_serial_log(marlin, tmp_path):
    from daemon_helpers import RunningDaemon, wait_until

    from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings

    lines, expected = relative_moves(60, start=(20.0, 20.0))
    settings = DaemonSettings(server=ServerSettings(max_upload_mb=5), printers=(
        PrinterSettings(name="marlin", port=marlin.port, profile="generic_marlin",
                        require_bed_clear=False, serial_log=True),))
    d = RunningDaemon(settings, tmp_path / "state", slicer=None)
    try:
        wait_until(lambda: d.station.workers["marlin"].link == "idle", what="real Marlin")
        job = "\n".join(["M83", "G1 E0.5"] + lines[:-1]) + "\n"  # M114 read below
        r = d.client.post("/api/v1/jobs", params={"filename": "moves.gcode", "printer": "marlin"},
                          content=job.encode())
        final = d.wait_job(r.json()["id"], "done", "failed", "interrupted", "cancelled")
        log = d.client.get("/api/v1/printers/marlin/serial-log").text
    finally:
        d.close()
    assert final["state"] == "done", final["reason"]
    assert [(w["line"], w["command"]) for w in final["warnings"]] == [(2, "G1 E0.5")]
    assert "< echo: cold extrusion prevented" in log and "> N0 M110 N0*125" in log
    assert m114_counts(marlin.port) == expected


@pytest.mark.slow
def test_a_firmware_that_stops_answering_ends_the_job_and_says_so(marlin):
    lines, _ = relative_moves(400, start=(10.0, 10.0))
    session = session_on(marlin.port, timeout=1.0)
    pid = marlin.firmware_pid()

    def freeze(events):
        deadline = time.monotonic() + JOB_TIMEOUT_S
        while not any(isinstance(e, Progress) and e.lines_confirmed > 20 for e in events[:]):
            assert time.monotonic() < deadline, "the job never got going"
            time.sleep(0.05)
        os.kill(pid, signal.SIGSTOP)  # the firmware hangs: it reads and says nothing

    try:
        outcome, _ = run(session, lines, during=freeze)
    finally:
        os.kill(pid, signal.SIGCONT)
        session.close()
    assert outcome.state == "connection_lost" and "stopped answering" in outcome.reason, outcome
    assert 20 < outcome.last_confirmed_line < len(lines)


def test_a_firmware_that_goes_away_mid_job_ends_it_and_says_where(marlin):
    lines, _ = relative_moves(400, start=(10.0, 100.0))
    session = session_on(marlin.port)

    def unplug(events):
        deadline = time.monotonic() + JOB_TIMEOUT_S
        while not any(isinstance(e, Progress) and e.lines_confirmed > 20 for e in events[:]):
            assert time.monotonic() < deadline, "the job never got going"
            time.sleep(0.05)
        marlin.stop(keep_lock=True)  # the port goes away, as an unplugged cable's does

    try:
        outcome, _ = run(session, lines, during=unplug)
    finally:
        session.close()
        marlin.start()  # a fresh firmware for the tests after this one
    assert outcome.state == "connection_lost", outcome
    assert "went away" in outcome.reason or "disconnected" in outcome.reason, outcome.reason
    assert 20 < outcome.last_confirmed_line < len(lines)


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
