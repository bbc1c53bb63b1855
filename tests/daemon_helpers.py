"""Shared pieces of the daemon tests: a fake PrinterSession, a fake slicer, a running server.

The fake session follows the drivers.printer contract (connect, start_job with on_event,
pause/resume/cancel from other threads) and keeps a record of the commands it "executed",
so the daemon's own logic is tested apart from the real Marlin protocol. Gates (`hold_at`)
let a test act at a known line instead of sleeping and hoping: `wait_at_gate` returns once the
fake printer stands at the gate AND the daemon has recorded every event up to it, so what a
test asks next is answered from a known state. A gate opens only when the test releases it or
the job is cancelled; one nobody opens fails the job loudly (never lets it run on).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from drivers.errors import ConnectionLost
from drivers.printer import FirmwareInfo, JobOutcome, Progress, TemperatureReading
from host.daemon.server import DaemonServer
from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings
from host.daemon.worker import SliceFailed, SliceRequest

WAIT_S = 60.0  # bounds every wait on the daemon; reached only when a test fails (or hangs)
GATE_LIMIT_S = 600.0  # a gate nobody opens ends its job as an error instead of hanging the suite


def wait_until(predicate: Callable[[], object], timeout: float = WAIT_S, what: str = "") -> object:
    """Poll `predicate` until it is truthy; fail the test with `what` when it never is."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what or predicate}")
        time.sleep(0.01)


class FakeSession:
    def __init__(self, port: str):
        self.port = port
        self.executed: list[str] = []
        self.commands: list[str] = []
        self.connect_error: str | None = None
        self.hold_at: int | None = None  # line after which run_job blocks until released
        self.held = threading.Event()
        self.release = threading.Event()
        self.gate_expired = False  # a test forgot to open its gate; the job ended as an error
        self.fault_at: tuple[int, str, str] | None = None  # (line, outcome state, reason)
        self.waiting_paused = threading.Event()
        self._running = threading.Event()
        self._running.set()
        self._cancel = threading.Event()
        self.closed = False
        self.temperatures = TemperatureReading(time.monotonic(), 21.0, 0.0, 20.5, 0.0)
        self.temperature_history = [self.temperatures]

    def connect(self, timeout: float = 10.0) -> FirmwareInfo:
        if self.connect_error:
            raise ConnectionLost(self.connect_error)
        return FirmwareInfo(name="FakeMarlin")

    def start_job(self, lines, total_lines=None, on_event=None) -> "FakeJob":
        """As PrinterSession.start_job: returns a handle at once; the JobOutcome is the last
        event and what the handle's wait() returns."""
        job = FakeJob(self)
        on_event = on_event or (lambda event: None)

        def run() -> None:
            outcome = self.run_job(lines, total_lines, on_event)
            job.outcome = outcome
            job.finished.set()
            on_event(outcome)

        threading.Thread(target=run, daemon=True).start()
        return job

    def run_job(self, lines, total_lines=None, on_event=None) -> JobOutcome:
        self._cancel.clear()
        n, layer = 0, None
        for line in lines:
            while not self._running.is_set() and not self._cancel.is_set():
                self.waiting_paused.set()
                self._running.wait(0.05)
            self.waiting_paused.clear()
            if self._cancel.is_set():
                return JobOutcome("cancelled", n, "cancelled")
            command = line.split(";", 1)[0].strip()
            if command:
                self.executed.append(command)
            n += 1
            if line.startswith(";LAYER:"):
                layer = int(line[7:])
            on_event(Progress(n, total_lines, layer, None, 0.0, None))
            if n == self.hold_at:
                self.held.set()
                if not self.release.wait(GATE_LIMIT_S):
                    self.gate_expired = True
                    return JobOutcome("printer_error", n, "the test's gate was never opened")
            if self.fault_at and n == self.fault_at[0]:
                return JobOutcome(self.fault_at[1], n, self.fault_at[2])  # type: ignore[arg-type]
        return JobOutcome("done", n)

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    def cancel(self) -> None:
        self._cancel.set()
        self._running.set()
        self.release.set()

    def emergency_stop(self) -> None:
        self.cancel()

    def send_command(self, command: str) -> None:
        self.commands.append(command)

    def close(self) -> None:
        self.closed = True


class FakeJob:
    """The handle of a FakeSession job (drivers.print_job.PrintJob's contract, in part)."""

    def __init__(self, session: FakeSession):
        self.session = session
        self.outcome: JobOutcome | None = None
        self.finished = threading.Event()

    @property
    def done(self) -> bool:
        return self.finished.is_set()

    def wait(self, timeout: float | None = None) -> JobOutcome | None:
        self.finished.wait(timeout)
        return self.outcome

    def cancel(self) -> None:
        self.session.cancel()


class FakePrinters:
    """A session factory that hands out one FakeSession per printer and remembers them."""

    def __init__(self) -> None:
        self.sessions: dict[str, list[FakeSession]] = {}
        self.setup: dict[str, Callable[[FakeSession], None]] = {}

    def __call__(self, printer: PrinterSettings, profile) -> FakeSession:
        session = FakeSession(printer.port)
        if printer.name in self.setup:
            self.setup[printer.name](session)
        self.sessions.setdefault(printer.name, []).append(session)
        return session

    def latest(self, name: str) -> FakeSession:
        return wait_until(lambda: self.sessions.get(name, [None])[-1], what=f"{name} session")


def fake_slicer(request: SliceRequest, cancel: threading.Event) -> None:
    """G-code derived from the STL's bytes, so each part gives different, checkable lines."""
    data = request.source.read_bytes()
    if not data.strip():
        raise SliceFailed("empty STL")
    moves = [f"G1 X{i % 100} Y{(i * 7) % 100} E{i * 0.01:.2f}" for i in range(len(data) % 50 + 20)]
    request.output.write_text("\n".join(["G28", "M109 S200", ";LAYER:0", *moves, "M104 S0"])
                              + "\n")


def two_printer_settings(ports=("fake://a", "fake://b"), max_upload_mb: float = 1.0,
                         **printer_options) -> DaemonSettings:
    return DaemonSettings(
        server=ServerSettings(max_upload_mb=max_upload_mb),
        printers=(PrinterSettings(name="alpha", port=ports[0], **printer_options),
                  PrinterSettings(name="beta", port=ports[1], **printer_options)))


class RunningDaemon:
    """A DaemonServer on a free loopback port and an httpx client that carries the key."""

    def __init__(self, settings: DaemonSettings, state_dir: Path, session_factory=None,
                 slicer=fake_slicer):
        self.server = DaemonServer(settings, state_dir, host="127.0.0.1", port=0,
                                   session_factory=session_factory, slicer=slicer)
        self.url = self.server.start()
        self.key = self.server.api_key
        self.client = httpx.Client(base_url=self.url, headers={"X-Api-Key": self.key},
                                   timeout=WAIT_S)

    @property
    def station(self):
        return self.server.station

    def job(self, job_id: int) -> dict:
        response = self.client.get(f"/api/v1/jobs/{job_id}")
        assert response.status_code == 200, response.text
        return response.json()

    def wait_job(self, job_id: int, *states: str) -> dict:
        return wait_until(lambda: (j := self.job(job_id))["state"] in states and j,
                          what=f"job {job_id} to reach {states}")

    def wait_at_gate(self, printer: str, session: "FakeSession", state: str = "printing") -> dict:
        """The job on `printer` once its fake session is held at `hold_at` and the daemon has
        recorded it there: the job's state is `state` and its confirmed line is the gate's."""
        wait_until(session.held.is_set, what=f"{printer} to reach line {session.hold_at}")
        worker = self.station.workers[printer]

        def recorded():
            job_id = worker.job_id
            if job_id is None:
                return None
            job = self.job(job_id)
            return job["state"] == state and job["lines_confirmed"] == session.hold_at and job

        return wait_until(recorded, what=f"the daemon to record {printer}'s job {state} at line "
                                         f"{session.hold_at}")

    def close(self) -> None:
        self.client.close()
        self.server.stop()


def gcode_file(path: Path, moves: int = 40, heat: bool = True) -> Path:
    lines = ["; a hand-written job", "G28", *(["M190 S60", "M109 S200"] if heat else []),
             "G92 E0"]
    lines += [f"G1 X{10 + i} Y{20 + (i % 5)} E{i * 0.05:.2f} F1800" for i in range(moves)]
    lines += ["M104 S0", "M140 S0", "M84"]
    path.write_text("\n".join(lines) + "\n")
    return path


def commands_of(path: Path) -> list[str]:
    """What a printer must execute for this G-code file: each command once, in order."""
    out = []
    for line in path.read_text().splitlines():
        command = line.split(";", 1)[0].strip()
        if command:
            out.append(command)
    return out


def prusaslicer_upload(client: httpx.Client, path: Path, print_: bool = True,
                       prefix: str = "") -> httpx.Response:
    """What PrusaSlicer's OctoPrint host does: version check, then the multipart upload."""
    version = client.get(f"{prefix}/api/version")
    assert version.status_code == 200 and "api" in version.json()
    assert version.json()["text"].startswith("OctoPrint")
    with path.open("rb") as fh:
        return client.post(f"{prefix}/api/files/local",
                           files={"file": (path.name, fh, "application/octet-stream")},
                           data={"print": "true" if print_ else "false", "path": ""})


# fixtures shared by the daemon API tests (import them by name into a test module)
@pytest.fixture
def printers():
    return FakePrinters()


@pytest.fixture
def daemon(tmp_path, printers):
    d = RunningDaemon(two_printer_settings(), tmp_path / "state", session_factory=printers)
    wait_until(lambda: all(w.link == "idle" for w in d.station.workers.values()),
               what="both printers connected")
    yield d
    d.close()
    assert_gates_opened(printers)


def assert_gates_opened(printers: FakePrinters) -> None:
    expired = [name for name, sessions in printers.sessions.items()
               if any(s.gate_expired for s in sessions)]
    assert not expired, f"a gate on {expired} was never opened"
