"""Streaming throughput: lines/s and host CPU per line against the simulator over a pty.

The simulated printer runs in a child process on a pseudo-terminal at speed-up 1 (so sim time
is real time and the host's CPU is measured alone, in this process); the job is moves that
take no time to execute, so the link and the host are what limit the rate. For each USB
latency it prints the streaming host beside one-line-at-a-time sending, the link's own limit
(bytes/s over mean bytes per line) and the window limit any host that never overruns the
receive buffer must obey (window bytes over the round trip).

    .venv/bin/python bench/bench_stream.py [--lines 2000] [--baud 250000] [--latencies 0,2]
    .venv/bin/python bench/bench_stream.py --cli [--lines 20000] [--tree OTHER_CHECKOUT]

`--cli` measures what a user runs instead: the whole `adahost print job.gcode --port PTY`
process (start-up, the G-code file check, connecting, streaming, the report), its CPU from
wait4's rusage, per job line, at 0 ms latency; the start-up alone (a 20-line job) is printed
beside it. Each tree's bytecode is compiled first (compileall, into its __pycache__), as an
installed adahost has it. `--tree` runs the same measurement, interleaved, with another
checkout's code (e.g. a worktree of main), so both figures come from the same run under the
same load.

    .venv/bin/python bench/bench_stream.py --firmware [--lines 3000]

`--firmware` streams short `G4 P0` lines and tiny relative moves to real Marlin
(../shared/firmware/marlin-linux behind a pty, tests/real_marlin.py starts and stops it)
beside the simulator on a pty (at --baud, and at 2 Mbaud where its link no longer limits),
each streamed and one line at a time. The firmware's own ping-pong limit for `G4 P0` is
about 5,700 lines/s (its README); over a pty no baud rate limits it.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers.flow import PROBE_RESERVE  # noqa: E402
from drivers.marlin_parse import format_line  # noqa: E402
from drivers.printer import PrinterSession  # noqa: E402

SERVER = """
import sys
from drivers.sim.options import SimOptions
from drivers.sim.pty_server import PtyServer
opts = SimOptions.parse("generic_marlin", dict(a.split("=") for a in sys.argv[1:]))
with PtyServer(opts) as server:
    print(server.path, flush=True)
    sys.stdin.read()
"""


def job(count: int) -> list[str]:
    # zero-length moves at realistic line lengths: executed at once, so the link limits
    return [f"G1 X{100 + (i % 7) * 0.0:.3f} Y{100.0:.3f} F6000" for i in range(count)]


def run(latency_ms: float, baud: int, lines: list[str], one_line: bool,
        flow: str = "conservative") -> dict:
    server = subprocess.Popen([sys.executable, "-c", SERVER, f"latency_ms={latency_ms}",
                               f"baud={baud}", "speedup=1", "boot_ms=200"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        path = server.stdout.readline().strip()
        session = PrinterSession(path, baud=baud, command_buffer=1 if one_line else 4,
                                 rx_buffer=128, learn_buffer=not one_line, poll_interval=60,
                                 flow="conservative" if one_line else flow)
        session.connect(timeout=20)
        cpu0, t0 = time.process_time(), time.perf_counter()
        outcome = session.run_job(lines, total_lines=len(lines))
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        stats = session.protocol.stats
        session.close()
    finally:
        server.stdin.close()
        server.wait(timeout=10)
    assert outcome.state == "done", outcome
    return {"lines_s": len(lines) / wall, "cpu_us": 1e6 * cpu / len(lines),
            "resends": stats.resend_requests}


def server(latency_ms: float, baud: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", SERVER, f"latency_ms={latency_ms}",
                             f"baud={baud}", "speedup=1", "boot_ms=200"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)


def run_cli(tree: Path, gcode: Path, count: int, baud: int) -> dict:
    """Wall and CPU (user + system, from rusage) of one `adahost print` process."""
    sim = server(0, baud)
    try:
        path = sim.stdout.readline().strip()
        env = dict(os.environ, PYTHONPATH=str(tree))
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "host.cli", "print", str(gcode),
                                 "--port", path, "--profile", "generic_marlin", "--baud",
                                 str(baud)], cwd=tree, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        errors = proc.stderr.read().decode()
        proc.stderr.close()
    finally:
        sim.stdin.close()
        sim.wait(timeout=10)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"adahost print failed in {tree}: {errors.strip()[-300:]}")
    cpu = usage.ru_utime + usage.ru_stime
    return {"lines_s": count / wall, "cpu_us": 1e6 * cpu / count, "cpu_s": cpu, "wall_s": wall}


def main_cli(args, lines: list[str], link_limit: float) -> None:
    trees = [("this tree", ROOT)] + ([("--tree", Path(args.tree).resolve())] if args.tree else [])
    for _, tree in trees:
        # bytecode ahead, as an install has it: with PYTHONDONTWRITEBYTECODE set (as on this
        # machine) every run would compile the project's modules again, 0.1 s of its start-up
        subprocess.run([sys.executable, "-m", "compileall", "-q", *(str(tree / d) for d in
                        ("host", "drivers", "slicer"))], check=True)
    with tempfile.TemporaryDirectory(prefix="bench_stream_") as tmp:
        job, tiny = Path(tmp) / "job.gcode", Path(tmp) / "tiny.gcode"
        job.write_text("\n".join(lines) + "\n")
        tiny.write_text("\n".join(lines[:20]) + "\n")
        print(f"`adahost print` over a pty at 0 ms latency, {len(lines)} lines, median of "
              f"{args.repeat}; load average {os.getloadavg()[0]:.1f} at the start")
        print(f"{'code':>10} {'lines/s':>8} {'of link':>8} {'wall s':>7} {'cpu s':>6} "
              f"{'cpu us/l':>9} {'start-up cpu s':>15} {'streaming us/l':>15}")
        results = {name: [] for name, _ in trees}
        for _ in range(args.repeat):  # interleaved, so both see the same load
            for name, tree in trees:
                results[name].append((run_cli(tree, job, len(lines), args.baud),
                                      run_cli(tree, tiny, 20, args.baud)))
        for name, runs in results.items():
            runs.sort(key=lambda r: r[0]["cpu_us"])
            full, start = runs[len(runs) // 2]
            streaming = 1e6 * (full["cpu_s"] - start["cpu_s"]) / len(lines)
            print(f"{name:>10} {full['lines_s']:>8.0f} {full['lines_s'] / link_limit:>8.0%}"
                  f" {full['wall_s']:>7.2f} {full['cpu_s']:>6.2f} {full['cpu_us']:>9.1f}"
                  f" {start['cpu_s']:>15.2f} {streaming:>15.1f}")
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


def firmware_jobs(count: int) -> dict[str, list[str]]:
    # tiny moves: 2 steps each (under MIN_STEPS_PER_SEGMENT, so Marlin's planner folds them
    # into the next and they take no time); the simulator plans each as a very short move
    return {"G4 P0": ["G4 P0"] * count,
            "tiny moves": ["G91"] + [f"G1 X{0.025 if i % 2 else -0.025:.3f} F6000"
                                     for i in range(count - 2)] + ["G90"]}


def run_on(port: str, lines: list[str], one_line: bool) -> dict:
    session = PrinterSession(port, baud=115200, command_buffer=1 if one_line else 4,
                             rx_buffer=128, learn_buffer=not one_line, poll_interval=60,
                             flow="conservative")
    session.connect(timeout=20)
    try:
        t0 = time.perf_counter()
        outcome = session.run_job(lines, total_lines=len(lines))
        wall = time.perf_counter() - t0
        stats = session.protocol.stats
    finally:
        session.close()
    assert outcome.state == "done", outcome
    return {"lines_s": len(lines) / wall, "resends": stats.resend_requests}


def sim_run(baud: int, lines: list[str], one_line: bool) -> dict:
    server = subprocess.Popen([sys.executable, "-c", SERVER, f"baud={baud}", "speedup=1",
                               "boot_ms=200"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, cwd=ROOT)
    try:
        return run_on(server.stdout.readline().strip(), lines, one_line)
    finally:
        server.stdin.close()
        server.wait(timeout=10)


def median_of(runs: list[dict]) -> dict:
    ordered = sorted(runs, key=lambda r: r["lines_s"])
    return {"lines_s": ordered[len(ordered) // 2]["lines_s"],
            "resends": sum(r["resends"] for r in runs)}


def compare_with_firmware(count: int, baud: int, repeats: int = 3) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from real_marlin import RealMarlin, skip_reason

    reason = skip_reason()
    if reason:
        raise SystemExit(f"bench_stream: {reason}")
    print(f"# {count} lines a job, median of {repeats} runs; simulator on a pty (its link at the "
          "baud given), real Marlin on a pty (no baud limit); conservative window, BUFSIZE 4, "
          f"RX 128; load average {os.getloadavg()[0]:.1f}")
    print(f"{'job':>11} {'printer':>22} {'stream l/s':>11} {'1-line l/s':>11} {'resends':>8}")
    for name, lines in firmware_jobs(count).items():
        rows = [(f"simulator {baud}", lambda ln, one: sim_run(baud, ln, one)),
                ("simulator 2000000", lambda ln, one: sim_run(2_000_000, ln, one))]
        for label, runner in rows:
            stream = median_of([runner(lines, False) for _ in range(repeats)])
            single = median_of([runner(lines[:count // 3], True) for _ in range(repeats)])
            print(f"{name:>11} {label:>22} {stream['lines_s']:>11.0f} {single['lines_s']:>11.0f}"
                  f" {stream['resends'] + single['resends']:>8}")
        with tempfile.TemporaryDirectory() as tmp, RealMarlin(Path(tmp)) as marlin:
            stream = median_of([run_on(marlin.port, lines, False) for _ in range(repeats)])
            single = median_of([run_on(marlin.port, lines[:count // 3], True)
                                for _ in range(repeats)])
        print(f"{name:>11} {'real Marlin (pty)':>22} {stream['lines_s']:>11.0f}"
              f" {single['lines_s']:>11.0f} {stream['resends'] + single['resends']:>8}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=2000)
    parser.add_argument("--pingpong-lines", type=int, default=300)
    parser.add_argument("--baud", type=int, default=250000)
    parser.add_argument("--flow", default="conservative", choices=["conservative", "queue", "ring"],
                        help="the window rule (drivers.flow); queue: lines beyond BUFSIZE fit RX")
    parser.add_argument("--latencies", default="0,2,8,16",
                        help="USB latencies in ms, comma-separated")
    parser.add_argument("--cli", action="store_true",
                        help="measure the whole `adahost print` process (0 ms latency)")
    parser.add_argument("--tree", help="with --cli: also measure this checkout's code")
    parser.add_argument("--repeat", type=int, default=3, help="with --cli: runs per tree")
    parser.add_argument("--firmware", action="store_true",
                        help="G4 P0 and tiny moves: real Marlin beside the simulator")
    args = parser.parse_args()
    if args.firmware:
        compare_with_firmware(args.lines, args.baud, args.repeat)
        return
    lines = job(args.lines)
    mean_bytes = sum(len(format_line(1000 + i, c)) for i, c in enumerate(lines)) / len(lines)
    bytes_s = args.baud / 10
    link_limit = bytes_s / mean_bytes
    window = 128 - 1 - PROBE_RESERVE
    if args.flow == "queue":  # BUFSIZE lines in the queue beside the ring's bytes
        window += 4 * mean_bytes
    print(f"# {args.baud} baud = {bytes_s:.0f} B/s, {mean_bytes:.1f} B/line: link limit "
          f"{link_limit:.0f} lines/s; window {window:.0f} B ({args.flow}) of a 128 B receive buffer, BUFSIZE 4")
    if args.cli:
        main_cli(args, lines, link_limit)
        return
    print(f"{'latency':>8} {'stream l/s':>11} {'of link':>8} {'window lim':>11} {'of window':>10}"
          f" {'cpu us/l':>9} {'resends':>8} {'1-line l/s':>11} {'speed-up':>9}")
    for latency in (float(ms) for ms in args.latencies.split(",")):
        stream = run(latency, args.baud, lines, one_line=False, flow=args.flow)
        single = run(latency, args.baud, lines[:args.pingpong_lines], one_line=True)
        rtt = 2 * latency / 1000
        window_limit = min(link_limit, window / (window / bytes_s + rtt) / mean_bytes)
        print(f"{latency:>6g} ms {stream['lines_s']:>11.0f} {stream['lines_s'] / link_limit:>8.0%}"
              f" {window_limit:>11.0f} {stream['lines_s'] / window_limit:>10.0%}"
              f" {stream['cpu_us']:>9.0f} {stream['resends']:>8} {single['lines_s']:>11.0f}"
              f" {stream['lines_s'] / single['lines_s']:>8.1f}x")


if __name__ == "__main__":
    main()
