"""Helpers for the print integration tests: G-code sliced once per session, a job printed
through the simulated printer, and the simulator's record and transcript read as the judge.

The judge is always the simulator, never the host's own account: `record` says what the
firmware executed (line number, command, sim time), `transcript` what crossed the wire and when
(`>` as the host wrote it, before the link's faults; `<` as the host received it, after them).
`FaultWatch` counts the faults the simulator really injected, so a test that asks for a fault
can prove it happened rather than trust a rate.
"""
from __future__ import annotations

import collections
import threading
from dataclasses import dataclass
from pathlib import Path

import pytest

from drivers.marlin_parse import clean_command, command_code
from drivers.printer import JobOutcome, PrinterSession
from host.job import count_lines, file_lines
from marlin_model import numbered

HOUSEKEEPING = ("M105", "M108", "M110", "M115", "M155")  # the host's own commands
RANDOM_FAULTS = ("noise", "corrupt", "drop_line", "drop_ok", "garble", "spurious_resend")

_SLICED: dict[tuple[Path, str], Path] = {}


@pytest.fixture(scope="session")
def sliced(tmp_path_factory):
    """slice_for(stl, printer) -> G-code path, sliced once per session with the default
    (adaptive, `paper`) settings of that printer's profile."""
    def slice_for(stl: Path, printer: str = "generic_marlin") -> Path:
        key = (stl, printer)
        if key not in _SLICED:
            from host.job import sliced_gcode
            from host.slice_options import resolve_settings

            profile, settings = resolve_settings(printer)
            out = tmp_path_factory.mktemp("gcode") / f"{stl.stem}-{printer}.gcode"
            _SLICED[key] = sliced_gcode(stl, settings, profile.machine, keep=out).path
        return _SLICED[key]
    return slice_for


# -- what the job is, what the printer did -------------------------------------------------------

def expected_commands(path: Path) -> list[tuple[int, str]]:
    """(1-based file line, command) of every line that carries a command, M110 aside."""
    out = []
    for index, raw in enumerate(file_lines(path), start=1):
        command = clean_command(raw)
        if command and command_code(command) != "M110":
            out.append((index, command))
    return out


def job_record(sim) -> list[tuple[int, str, float]]:
    """(line number, command, sim start) of the numbered job lines the printer executed."""
    return [(e.line_number, e.command, e.start) for e in sim.record
            if e.line_number is not None and not e.command.startswith(HOUSEKEEPING)]


def assert_exactly_once_in_order(sim, gcode: Path) -> None:
    record = job_record(sim)
    numbers = [n for n, _, _ in record]
    assert numbers == sorted(set(numbers)), "a line number executed twice or out of order"
    executed = [c for _, c, _ in record]
    expected = [c for _, c in expected_commands(gcode)]
    assert len(executed) == len(expected), \
        f"{len(executed)} job lines executed, the job has {len(expected)}"
    first_wrong = next((i for i, (a, b) in enumerate(zip(executed, expected)) if a != b), None)
    assert first_wrong is None, (f"job command {first_wrong + 1}: executed "
                                 f"{executed[first_wrong]!r}, the job says "
                                 f"{expected[first_wrong]!r}")


def assert_prefix_once_in_order(sim, gcode: Path) -> int:
    """The executed job lines are the job's first k commands, each once, in order; returns k."""
    record = job_record(sim)
    numbers = [n for n, _, _ in record]
    assert numbers == sorted(set(numbers)), "a line number executed twice or out of order"
    executed = [c for _, c, _ in record]
    assert executed == [c for _, c in expected_commands(gcode)][:len(executed)]
    return len(executed)


def host_writes_after(sim, t: float) -> list[tuple[float, int | None, str]]:
    """(sim time, line number or None, command) of every line the host wrote after `t`."""
    out = []
    for at, direction, data in sim.transcript:
        if direction != ">" or at <= t:
            continue
        lines = numbered(data.encode("latin-1"))
        plain = [raw for raw in data.splitlines() if raw and not raw.startswith("N")]
        out += [(at, n, c) for n, c in lines] + [(at, None, c) for c in plain]
    return out


def is_job_command(command: str) -> bool:
    return not command.startswith(HOUSEKEEPING)


# -- counting the faults that really happened ---------------------------------------------------

class FaultWatch:
    """Counts the random faults the simulator injects and the sim time of each one-shot fault.

    Wraps the simulator's own fault decisions (its seeded streams are untouched, so a run with
    the watch fires exactly the faults a run without it would)."""

    def __init__(self, sim, lock):
        self.counts: collections.Counter[str] = collections.Counter()
        self.times: dict[str, float] = {}
        faults = sim.faults
        decide, inject = faults._hit, sim._fault
        names = {"spurious": "spurious_resend"}

        def counted_hit(kind: str, p: float) -> bool:
            hit = decide(kind, p)
            if hit:
                self.counts[names.get(kind, kind)] += 1
            return hit

        def timed_fault(kind: str) -> None:
            self.times.setdefault(kind, sim.now)
            inject(kind)

        with lock:
            faults._hit = counted_hit
            faults._rng["noise"] = _CountingStream(faults._rng["noise"], faults.config.noise,
                                                   lambda: self.counts.update(["noise"]))
            sim._fault = timed_fault


class _CountingStream:
    """A random stream that counts the draws below `p` (a noise bit flip each)."""

    def __init__(self, rng, p: float, on_hit):
        self._rng, self._p, self._on_hit = rng, p, on_hit

    def random(self) -> float:
        value = self._rng.random()
        if value < self._p:
            self._on_hit()
        return value

    def __getattr__(self, name):
        return getattr(self._rng, name)


# -- printing a file ----------------------------------------------------------------------------

@dataclass
class PrintRun:
    outcome: JobOutcome
    sim: object  # drivers.sim.Simulator
    session: PrinterSession
    watch: FaultWatch
    ended_at: float | None  # sim time when the host reported the outcome
    command_buffer: int  # the profile's BUFSIZE, the flow window's line limit


WATCHDOG_S = 900.0  # real seconds; the longest job here takes a minute on a quiet machine


def print_file(port: str, gcode: Path, printer: str = "generic_marlin", *,
               timeout: float = 5.0, max_probes: int = 3, server=None,
               cancel_if=None) -> PrintRun:
    """Connect to `port` (a sim:// URL, or the pty of `server`), print `gcode`, close; with
    `cancel_if`, cancel at the first session event it accepts."""
    from host.config import load_printer

    serial = load_printer(printer).serial
    session = PrinterSession(port, baud=serial.baud, command_buffer=serial.command_buffer,
                             rx_buffer=serial.rx_buffer, firmware=serial.firmware,
                             timeout=timeout, max_probes=max_probes)
    session.connect(timeout=20.0)
    port_object = session.link.serial
    if server is not None:
        sim, clock, lock = server.simulator, server.clock, server.lock
    else:
        sim, clock, lock = port_object.simulator, port_object.clock, port_object._lock
    watch = FaultWatch(sim, lock)
    ended_at = {}
    cancelled = threading.Event()

    def on_event(event):
        if isinstance(event, JobOutcome):
            ended_at["sim"] = clock.now()
        elif cancel_if is not None and not cancelled.is_set() and cancel_if(event):
            cancelled.set()
            session.cancel()

    # a job that stops making progress must fail its test, never hang the suite: after
    # WATCHDOG_S the session is closed, which ends run_job with "connection_lost"
    watchdog = threading.Timer(WATCHDOG_S, session.close)
    watchdog.daemon = True
    watchdog.start()
    try:
        outcome = session.run_job(file_lines(gcode), total_lines=count_lines(gcode),
                                  on_event=on_event)
    finally:
        watchdog.cancel()
        session.close()
    return PrintRun(outcome, sim, session, watch, ended_at.get("sim"), serial.command_buffer)


def print_over_pty(gcode: Path, printer: str = "generic_marlin", *, timeout: float = 5.0,
                   max_probes: int = 3, **options: str) -> PrintRun:
    """Print through a simulated printer on a real pseudo-terminal (plain pyserial both ends)."""
    from drivers.sim.options import SimOptions
    from drivers.sim.pty_server import PtyServer

    opts = SimOptions.parse(printer, {k: str(v) for k, v in options.items()})
    with PtyServer(opts) as server:
        return print_file(server.path, gcode, printer, timeout=timeout, max_probes=max_probes,
                          server=server)


HOST_LINES_PER_S = 4000  # about what the host streams on a quiet 2-core machine


def speedup_for(gcode: Path, most: float = 2000, least: float = 100) -> float:
    """A sim speed-up that keeps the simulated printer just ahead of the host on this job.

    A print is host-bound: whatever sim time runs past the job's own (its `;TIME:` estimate)
    is the printer idling, and an idle simulated Marlin still ticks its heaters and reports
    its temperatures every 2 sim s, which the host must read. At 2000x a 200,000-line job
    spent more CPU on those reports than on its lines."""
    seconds = None
    with gcode.open("rb") as fh:
        for _, raw in zip(range(50), fh):
            if raw.startswith(b";TIME:"):
                seconds = float(raw[6:])
                break
    if not seconds:
        return most
    host_seconds = count_lines(gcode) / HOST_LINES_PER_S
    return max(least, min(most, round(seconds / host_seconds)))


def sim_url(printer: str, **options) -> str:
    return f"sim://{printer}?" + "&".join(f"{k}={v}" for k, v in options.items())
