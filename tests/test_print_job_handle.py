"""PrinterSession.start_job: the job runs on the session's thread and the caller keeps a handle."""
from __future__ import annotations

import threading

import pytest

from drivers.printer import PrinterSession
from drivers.session_events import JobOutcome, Progress
from host.config import load_printer
from print_helpers import HOUSEKEEPING, sim_url


def session_on(printer: str = "generic_marlin", **options) -> PrinterSession:
    serial = load_printer(printer).serial
    session = PrinterSession(sim_url(printer, **options), baud=serial.baud,
                             command_buffer=serial.command_buffer, rx_buffer=serial.rx_buffer,
                             firmware=serial.firmware)
    session.connect(timeout=20.0)
    return session


def moves(count: int) -> list[str]:
    return [f"G1 X{10 + i % 50} Y{20 + i % 7} F3000" for i in range(count)]


def executed(session: PrinterSession) -> list[str]:
    return [c for c in session.link.serial.simulator.record.commands()
            if not c.startswith(HOUSEKEEPING)]


def test_start_job_returns_a_handle_whose_last_event_is_the_outcome():
    session = session_on(speedup=2000)
    events = []
    try:
        job = session.start_job(moves(200), total_lines=200, on_event=events.append)
        outcome = job.wait(timeout=120)
        assert outcome is not None, "the job did not end"
        assert job.done and job.outcome is outcome and outcome.state == "done"
        assert events[-1] is outcome and isinstance(outcome, JobOutcome)
        progress = [e for e in events if isinstance(e, Progress)]
        assert progress and progress[-1].lines_confirmed == 200 and job.progress == progress[-1]
        assert executed(session) == moves(200)
        # the session is free again as soon as the outcome is known
        again = session.start_job(moves(3), total_lines=3)
        assert again.wait(timeout=60).state == "done"
    finally:
        session.close()


def test_a_second_job_while_one_runs_is_refused_and_the_handle_cancels_its_own_job():
    session = session_on(speedup=5)  # slow enough that the job is still running
    first_progress = threading.Event()
    try:
        job = session.start_job(moves(2000), total_lines=2000,
                                on_event=lambda e: isinstance(e, Progress) and first_progress.set())
        with pytest.raises(RuntimeError, match="already running"):
            session.start_job(moves(1))
        assert first_progress.wait(60), "no progress from the job"
        job.cancel()
        outcome = job.wait(timeout=120)
        assert outcome is not None and outcome.state == "cancelled", outcome
        assert executed(session)[-3:] == ["M104 S0", "M140 S0", "M84"]
        assert len(executed(session)) < 2000 + 3
        # a stale handle steers nothing: the next job is not cancelled by it
        job.cancel()
        assert session.start_job(moves(5)).wait(timeout=60).state == "done"
    finally:
        session.close()


def test_a_job_on_a_closed_session_ends_at_once_as_connection_lost():
    session = session_on(speedup=2000)
    session.close()
    job = session.start_job(moves(5))
    assert job.done and job.wait(0).state == "connection_lost"
