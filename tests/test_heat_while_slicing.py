"""Heat while slicing: `adahost print part.stl` heats the printer during slicing, and a slicing
that is interrupted leaves the heaters off. Run against the simulator on a pty, in a child
process whose slicing is held at its regions stage until the test lets it go."""
from __future__ import annotations

import subprocess
import sys

from conftest import EXAMPLE_STL, ROOT
from drivers.sim.options import SimOptions
from drivers.sim.pty_server import PtyServer
from host import exitcodes
from host.config import load_preset
from host.preheat import OFF_COMMANDS, heat_commands

HOUSEKEEPING = ("M105", "M108", "M110", "M115", "M155")
# the child's slicing says HELD at its regions stage, then waits for a line on stdin (GO) or
# raises SIGINT on itself (STOP)
# (the regions stage is plan_runs, or plan_regions for a job with support: both are held)
HOLD = ("import os, signal, sys; import slicer.pipeline as p\n"
        "def holding(real):\n"
        "    def held(*a, **k):\n"
        "        print('HELD', file=sys.stderr, flush=True)\n"
        "        if sys.stdin.readline().strip() == 'STOP': os.kill(os.getpid(), signal.SIGINT)\n"
        "        return real(*a, **k)\n"
        "    return held\n"
        "p.plan_regions, p.plan_runs = holding(p.plan_regions), holding(p.plan_runs)\n"
        "from host.cli import main; sys.argv[0] = 'adahost'; main()\n")


def job_commands(server) -> list[str]:
    return [c for c in server.simulator.record.commands() if not c.startswith(HOUSEKEEPING)]


def start_held_print(server, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    """The child, held in slicing, and what it wrote to stderr before that."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, "print", str(EXAMPLE_STL), "--port",
                             server.path, *extra], stdin=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    before = []
    for line in proc.stderr:
        if line.strip() == "HELD":
            return proc, before
        before.append(line.rstrip("\n"))
    proc.wait(timeout=60)
    raise AssertionError(f"the print never reached slicing's regions stage (exit "
                         f"{proc.returncode})")


def test_heat_commands_start_the_bed_first_and_skip_zero_targets():
    assert heat_commands(200, 60) == ["M140 S60", "M104 S200"]
    assert heat_commands(215.5, 0) == ["M104 S215.5"]
    assert heat_commands(0, 0) == []


def test_heating_starts_before_slicing_ends_and_the_print_then_finishes():
    preset = load_preset("paper")
    # 340x keeps the simulated printer just ahead of the host on the bracket's job (2,263 sim s,
    # 26,500 lines; print_helpers.speedup_for): at 2000x it idled ahead of the host, reporting
    # its temperatures every 2 sim s, and the child spent a third of its CPU reading them
    server = PtyServer(SimOptions.parse("generic_marlin", {"speedup": "340"}))
    server.start()
    try:
        proc, before = start_held_print(server)
        # slicing is held mid-way: the printer already has its targets
        heater = server.simulator.firmware
        assert job_commands(server) == heat_commands(preset.hotend_temp, preset.bed_temp)
        assert (heater.hotend.target, heater.bed.target) == (preset.hotend_temp,
                                                             preset.bed_temp)
        out, err = proc.communicate("GO\n", timeout=300)
    finally:
        server.stop()
    assert proc.returncode == 0, err
    commands = job_commands(server)
    assert commands[:2] == heat_commands(preset.hotend_temp, preset.bed_temp)
    assert "M84" in commands[-4:]  # the end G-code ran
    assert "adahost: heating to 200/60 C while slicing bracket.stl" in before


def test_ctrl_c_while_slicing_turns_the_heaters_off_and_sends_no_job_line():
    server = PtyServer(SimOptions.parse("generic_marlin", {"speedup": "50"}))
    server.start()
    try:
        proc, _ = start_held_print(server)
        assert server.simulator.firmware.hotend.target > 0
        out, err = proc.communicate("STOP\n", timeout=120)
        heater = server.simulator.firmware
        targets = (heater.hotend.target, heater.bed.target)
        commands = job_commands(server)
    finally:
        server.stop()
    assert proc.returncode == exitcodes.CANCELLED, err
    assert err.splitlines()[-1] == (
        "adahost: error: interrupted while slicing bracket.stl (at the regions stage); the "
        "heaters are off again and no job line was sent")
    assert targets == (0.0, 0.0)
    assert commands == [*heat_commands(200, 60), *OFF_COMMANDS]


def test_a_broken_stl_is_refused_before_the_printer_is_touched(tmp_path):
    broken = tmp_path / "broken.stl"
    broken.write_bytes(b"solid x\nfacet normal 0 0 1\nendsolid x\n")
    server = PtyServer(SimOptions.parse("generic_marlin", {}))
    server.start()
    try:
        done = subprocess.run([sys.executable, "-m", "host.cli", "print", str(broken), "--port",
                               server.path], capture_output=True, text=True, timeout=60, cwd=ROOT)
        commands = server.simulator.record.commands()
    finally:
        server.stop()
    assert done.returncode == exitcodes.BAD_INPUT, done.stderr
    assert len(done.stderr.strip().splitlines()) <= 2  # the profile line and the error
    assert commands == []
