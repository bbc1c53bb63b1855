"""`adahost print part.stl|part.gcode --port PORT` and `adahost ports`.

The part and the port are checked before anything slow (host/ports.py); without --profile the
printer profile is the one a `sim://PRINTER` port simulates (else generic_marlin), and the
first line says which was used. An STL is sliced with the same options as `slice`; then the
G-code file is streamed to the printer with a live display (progress, layer n/N, elapsed and
remaining time, hotend and bed). Ctrl-C while slicing or connecting stops before anything is
sent; Ctrl-C while printing cancels safely: no more job lines, heaters and motors off, and it
says where it stopped; a second Ctrl-C sends M112. The exit code says how the job ended
(host/exitcodes).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from host.slice_options import (DEFAULT_PRESET, AdaptiveOpt, AxisOpt, JobsOpt,
                                LayerHeightOpt, LayersBudgetOpt, MaxCuspOpt, MaxErrorOpt,
                                OrientOpt, PresetOpt, PrintProfileOpt, RegionOpt, RotateOpt,
                                SetOpt, StrategyOpt, SupportOpt, TimeBudgetOpt)

_REFRESH_S = 0.25


def register(app: typer.Typer) -> None:
    app.command("print", help="Slice (if STL) and print a part on a printer or sim:// URL.")(
        print_command)
    app.command("ports", help="List serial ports with their stable /dev/serial/by-id names.")(
        ports_command)


def print_command(
    part: Annotated[Path, typer.Argument(help="An STL to slice and print, or a G-code file.",
                                         show_default=False)],
    port: Annotated[str, typer.Option("--port", help="Serial device (/dev/ttyUSB0, "
                                      "/dev/serial/by-id/...) or sim://PRINTER[?options].",
                                      show_default=False)],
    profile: PrintProfileOpt = None,
    preset: PresetOpt = DEFAULT_PRESET,
    layer_height: LayerHeightOpt = None,
    axis: AxisOpt = None,
    rotate: RotateOpt = None,
    adaptive: AdaptiveOpt = None,
    strategy: StrategyOpt = None,
    region: RegionOpt = None,
    set_: SetOpt = None,
    support: SupportOpt = None,
    orient: OrientOpt = None,
    layers: LayersBudgetOpt = None,
    time_budget: TimeBudgetOpt = None,
    max_cusp: MaxCuspOpt = None,
    max_error: MaxErrorOpt = None,
    jobs: JobsOpt = None,
    gcode_out: Annotated[Optional[Path], typer.Option(
        "--gcode-out", "-o", help="Keep the sliced G-code here (default: a temporary file).",
        show_default=False)] = None,
    baud: Annotated[Optional[int], typer.Option(help="Override the profile's baud rate.",
                                                show_default=False)] = None,
    one_line: Annotated[bool, typer.Option(
        "--one-line", help="Send one line at a time (for firmware that cannot take more).")
    ] = False,
    connect_timeout: Annotated[float, typer.Option(
        "--connect-timeout", metavar="S", help="Seconds to wait for the firmware to answer.")
    ] = 15.0,
    timeout: Annotated[float, typer.Option(
        "--timeout", metavar="S", help="Seconds without an answer before probing the printer.")
    ] = 5.0,
    flow: Annotated[Optional[str], typer.Option(
        "--flow", metavar="RULE", help="How many lines may be in flight: conservative, queue "
        "(Marlin 1.1/2: about twice the rate over a slow USB link) or ring (the UM2's). "
        "Default: the profile's, else the firmware's.", show_default=False)] = None,
    serial_log: Annotated[Optional[Path], typer.Option(
        "--serial-log", metavar="FILE", help="Write every line sent to and received from the "
        "printer, with the time, to FILE (appended).", show_default=False)] = None,
) -> None:
    from drivers.flow import RULES
    from host.errors import BadInput
    from host.files import check_output, check_part, checked_gcode_lines, is_gcode
    from host.job import GcodeFile, load_part
    from host.ports import check_port, profile_for_port
    from host.slice_options import (budget_sets, check_orient, oriented_settings,
                                    resolve_settings)

    check_part(part)
    for name, value in (("--baud", baud), ("--connect-timeout", connect_timeout),
                        ("--timeout", timeout)):
        if value is not None and value <= 0:
            raise BadInput(f"{name} {value:g}: must be more than 0")
    if flow is not None and flow not in RULES:
        raise BadInput(f"--flow {flow}: must be one of {', '.join(RULES)}")
    profile, why = profile_for_port(port, profile)
    sets = list(set_ or ()) + budget_sets(layers, time_budget, max_cusp, max_error)
    printer, settings = resolve_settings(profile, preset, layer_height, axis, rotate, adaptive,
                                         strategy, region, sets, support=support)
    check_orient(orient, part)
    check_port(port)
    if gcode_out is not None:
        check_output(gcode_out, "--gcode-out")
    if serial_log is not None:
        check_output(serial_log, "--serial-log")
    print(f"adahost: printer profile {printer.id} ({why})", file=sys.stderr)
    # bad G-code or a broken STL: one line and exit 1 before the printer is touched
    gcode = GcodeFile(part, checked_gcode_lines(part, printer.machine), temporary=False) \
        if is_gcode(part) else None
    mesh = None if gcode else load_part(part)
    if orient is not None and mesh is not None:
        settings, choice = oriented_settings(part, settings, printer.machine, orient, mesh=mesh)
        print(f"adahost: {choice.describe()}", file=sys.stderr)
    log = _open_serial_log(serial_log)
    try:
        session, info = _connect(port, baud, one_line, connect_timeout, timeout, flow, printer,
                                 log)
        try:
            if gcode is None:
                gcode = _heat_and_slice(session, part, mesh, settings, printer, gcode_out, jobs)
            try:
                display = _Display(gcode, printer.name)
                outcome = _run(session, gcode, display, f"connected to "
                               f"{info.name or 'the printer'} on {port}; printing "
                               f"{gcode.lines:,} lines")
            finally:
                gcode.remove_if_temporary()
        finally:
            session.close()
    finally:
        if log is not None:
            log.close()
            if log.error:
                print(f"adahost: the serial log stopped: {log.error}", file=sys.stderr)
    _report(outcome, display.progress)


def _open_serial_log(path: Path | None):
    if path is None:
        return None
    from drivers.serial_log import SerialLog
    from host.errors import FileError

    try:
        return SerialLog(path)
    except OSError as exc:
        raise FileError(f"--serial-log {path}: {exc.strerror or exc}") from None


def _heat_and_slice(session, part, mesh, settings, printer, gcode_out, jobs):
    """Slice while the printer heats to the preset's targets (host/preheat.py); heaters off
    again when slicing fails or is interrupted."""
    from host.job import SliceStage, interrupted_while_slicing, sliced_gcode
    from host.preheat import heat_targets, heat_while

    hotend, bed = heat_targets(settings)
    print(f"adahost: heating to {hotend:g}/{bed:g} C while slicing {part.name}",
          file=sys.stderr)
    stage = SliceStage()
    try:
        return heat_while(session, hotend, bed,
                          lambda: sliced_gcode(part, settings, printer.machine, keep=gcode_out,
                                               progress=stage, jobs=jobs, mesh=mesh))
    except KeyboardInterrupt:
        raise interrupted_while_slicing(part, stage.name, "the heaters are off again and no "
                                        "job line was sent") from None


def _connect(port, baud, one_line, connect_timeout, timeout, flow, printer, serial_log=None):
    """(session, firmware info) of a connected printer; one line and an exit for a port that
    never became one."""
    from drivers.errors import ConnectionLost
    from drivers.printer import PrinterSession
    from host.errors import BadInput, Interrupted
    from host.ports import explain_open_failure

    serial = printer.serial
    session = PrinterSession(port, baud=baud or serial.baud,
                             command_buffer=1 if one_line else serial.command_buffer,
                             rx_buffer=serial.rx_buffer, firmware=serial.firmware,
                             timeout=timeout, learn_buffer=not one_line,
                             flow="conservative" if one_line else flow or serial.flow)
    session.serial_log = serial_log
    try:
        return session, session.connect(timeout=connect_timeout)
    except ConnectionLost as exc:
        better = explain_open_failure(port, str(exc))
        if better:
            raise BadInput(better) from None
        raise
    except KeyboardInterrupt:
        session.close()
        raise Interrupted(f"interrupted while connecting to {port}; nothing was sent to the "
                          "printer") from None


def _report(outcome, progress) -> None:
    from host.job import EXIT_CODES, outcome_message

    layer = progress.layer if progress else None
    count = progress.layer_count if progress else None
    message = outcome_message(outcome, layer, count)
    print(f"adahost: {message}", file=sys.stderr if outcome.state != "done" else sys.stdout)
    code = EXIT_CODES[outcome.state]
    if code:
        raise typer.Exit(code)


def _run(session, gcode, display, announce: str):
    """Start the job and, while the session streams it, draw and catch Ctrl-C here.

    `announce` goes out once the Ctrl-C handling is in place, so whoever reads it may cancel.
    """
    from host.job import file_lines

    lines = file_lines(gcode.path)
    try:
        job = session.start_job(lines, total_lines=gcode.lines, on_event=display.on_event)
        interrupts = 0
        with display:
            while not job.done:
                try:
                    if announce:
                        print(announce, file=sys.stderr, flush=True)
                        announce = ""
                    job.wait(_REFRESH_S)
                    display.refresh(session)
                except KeyboardInterrupt:
                    interrupts += 1
                    if interrupts == 1:
                        display.note("cancelling: no more lines; heaters and motors off "
                                     "(Ctrl-C again for an emergency stop)")
                        job.cancel()
                    else:
                        display.note("emergency stop (M112)")
                        job.emergency_stop()
        return job.outcome
    finally:
        lines.close()


class _Display:
    """The live view on stderr; silent when stderr is not a terminal."""

    def __init__(self, gcode, printer_name: str) -> None:
        self.gcode = gcode
        self.printer_name = printer_name
        self.progress = None
        self.enabled = sys.stderr.isatty()
        self._live = None
        self._note = ""
        from collections import deque

        from drivers.firmware_warnings import WarningTally

        self.warnings = WarningTally()
        self._unshown: deque = deque()

    def on_event(self, event) -> None:  # the session's thread: only keep the latest
        from drivers.session_events import FirmwareWarning, Progress

        match event:
            case Progress():
                self.progress = event
            case FirmwareWarning():
                if self.warnings.add(event):
                    self._unshown.append(event)  # shown by the main thread, at its refresh

    def show_warnings(self) -> None:
        """Each kind of firmware warning once, with the line, above the live view."""
        from drivers.firmware_warnings import describe

        while self._unshown:
            text = f"adahost: {describe(self._unshown.popleft())}"
            if self._live is not None:
                self._live.console.print(text, markup=False, highlight=False)
            else:
                print(text, file=sys.stderr, flush=True)

    def note(self, text: str) -> None:
        self._note = text
        if not self.enabled:
            print(f"adahost: {text}", file=sys.stderr)

    def __enter__(self) -> "_Display":
        if self.enabled:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(console=Console(stderr=True), auto_refresh=False, transient=False)
            self._live.start()
        return self

    def __exit__(self, *exc) -> None:
        self.show_warnings()
        if self._live is not None:
            self._live.stop()
        for key, count in self.warnings.counts.items():
            if count > 1:
                print(f"adahost: {self.warnings.first[key].text.split(':')[0]}: {count:,} "
                      "times in this job", file=sys.stderr)

    def refresh(self, session) -> None:
        self.show_warnings()
        if self._live is not None:
            self._live.update(self._render(session), refresh=True)

    def _render(self, session):
        from rich.progress_bar import ProgressBar
        from rich.table import Table

        from host.job import hms, layer_text

        p = self.progress
        done = p.lines_confirmed if p else 0
        total = self.gcode.lines or 1
        table = Table.grid(padding=(0, 2))
        table.add_column(style="bold")
        table.add_column()
        table.add_row(self.printer_name, ProgressBar(total=total, completed=done, width=40))
        table.add_row("progress", f"{100 * done / total:5.1f} %  ({done:,} / {total:,} lines)")
        if p and p.layer is not None:
            table.add_row("layer", layer_text(p.layer, p.layer_count).removeprefix("layer "))
        table.add_row("time", f"{hms(p.elapsed_s if p else 0)} elapsed, "
                      f"{hms(p.remaining_s if p else None)} left")
        t = session.temperatures
        if t is not None:
            bed = "" if t.bed is None else f"   bed {t.bed:.1f} / {t.bed_target or 0:.0f} °C"
            table.add_row("temps", f"hotend {t.hotend:.1f} / {t.hotend_target:.0f} °C{bed}")
        if self._note:
            table.add_row("", self._note)
        return table


def ports_command() -> None:
    from drivers.serial_link import list_ports

    ports = list_ports()
    if not ports:
        print("no serial ports found (a simulated printer is always there: --port "
              "sim://generic_marlin)")
        return
    from rich.console import Console
    from rich.table import Table

    table = Table("device", "by-id (stable name)", "description")
    for info in ports:
        table.add_row(info.device, info.by_id or "-", info.description or info.hwid)
    Console().print(table)
