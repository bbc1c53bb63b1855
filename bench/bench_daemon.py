"""The daemon's own overhead: CPU per streamed line beside `adahost print`, and API latency
under 50 concurrent status requests while a job streams (and whether the stream slows).

    .venv/bin/python bench/bench_daemon.py [--lines 20000] [--speedup 1000] [--clients 50]

Each run streams the same synthetic G-code (short segments, the hard case for a host) to a
simulated printer (`sim://generic_marlin`, in the streaming process itself). CPU is the
streaming process's user+system time from /proc (Linux), so it includes the simulator's
share equally on both sides; the difference is what the daemon adds.
Figures are printed, never asserted.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
ADAHOST = [sys.executable, "-m", "host.cli"]
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


def make_gcode(path: Path, lines: int) -> int:
    body = ["G21", "G90", "M82", "G28", "G92 E0"]
    e = 0.0
    for i in range(lines - len(body) - 1):
        e += 0.02
        body.append(f"G1 X{100 + (i % 40) * 0.5:.2f} Y{100 + (i % 7) * 0.5:.2f} E{e:.4f} F3000")
    body.append("M84")
    path.write_text("\n".join(body) + "\n")
    return len(body)


def bench_print(gcode: Path, port: str) -> tuple[float, float]:
    """(wall s, CPU s) of `adahost print` streaming the file."""
    t0 = time.perf_counter()
    before = os.times()
    result = subprocess.run([*ADAHOST, "print", str(gcode), "--port", port, "--profile",
                             "generic_marlin"], cwd=ROOT, capture_output=True, text=True)
    after = os.times()
    wall = time.perf_counter() - t0
    if result.returncode != 0:
        tail = (result.stderr or result.stdout).strip().splitlines()[-1:]
        raise SystemExit(f"adahost print failed ({result.returncode}): {tail}")
    return wall, (after.children_user - before.children_user) + (
        after.children_system - before.children_system)


class Daemon:
    def __init__(self, state: Path, port: str):
        state.mkdir(parents=True, exist_ok=True)
        config = state / "adahost.toml"
        config.write_text(f'[[printers]]\nname = "sim"\nport = "{port}"\n'
                          'profile = "generic_marlin"\n')
        self.proc = subprocess.Popen([*ADAHOST, "serve", "--config", str(config), "--state-dir",
                                      str(state), "--http-port", "0", "--log-level", "warning"],
                                     cwd=ROOT)
        endpoint = state / "endpoint.json"
        deadline = time.monotonic() + 30
        while not endpoint.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the daemon did not start")
            time.sleep(0.05)
        self.url = json.loads(endpoint.read_text())["url"]
        self.headers = {"X-Api-Key": (state / "api_key").read_text().strip()}
        self.client = httpx.Client(base_url=self.url, headers=self.headers, timeout=60)
        deadline = time.monotonic() + 30
        while self.client.get("/api/v1/printers/sim").json()["state"] != "idle":
            if time.monotonic() > deadline:
                raise SystemExit("the simulated printer did not connect")
            time.sleep(0.05)

    def submit(self, gcode: Path) -> int:
        r = self.client.post("/api/v1/jobs", params={"filename": gcode.name},
                             content=gcode.read_bytes())
        r.raise_for_status()
        return r.json()["id"]

    def job(self, job_id: int) -> dict:
        return self.client.get(f"/api/v1/jobs/{job_id}").json()

    def close(self) -> None:
        self.client.close()
        self.proc.terminate()
        self.proc.wait(30)


def stream_once(daemon: Daemon, gcode: Path, load=None) -> tuple[float, float, list[float]]:
    """(wall s, daemon CPU s, request latencies) of one job, optionally under `load`."""
    cpu0, t0 = cpu_seconds(daemon.proc.pid), time.perf_counter()
    job_id = daemon.submit(gcode)
    latencies: list[float] = []
    if load is not None:
        latencies = asyncio.run(load(daemon, job_id))
    while (state := daemon.job(job_id)["state"]) not in ("done", "failed", "cancelled",
                                                         "interrupted"):
        time.sleep(0.05)
    wall, cpu = time.perf_counter() - t0, cpu_seconds(daemon.proc.pid) - cpu0
    if state != "done":
        raise SystemExit(f"job ended {state}: {daemon.job(job_id)['reason']}")
    return wall, cpu, latencies


def concurrent_status(clients: int):
    async def load(daemon: Daemon, job_id: int) -> list[float]:
        latencies: list[float] = []
        done = asyncio.Event()
        limits = httpx.Limits(max_connections=clients)
        async with httpx.AsyncClient(base_url=daemon.url, headers=daemon.headers,
                                     limits=limits, timeout=60) as client:
            async def one_client(i: int) -> None:
                path = ("/api/v1/printers", "/api/printer", "/api/job")[i % 3]
                while not done.is_set():
                    t = time.perf_counter()
                    r = await client.get(path)
                    latencies.append(time.perf_counter() - t)
                    if r.status_code != 200:
                        raise SystemExit(f"{path}: HTTP {r.status_code}")

            async def watcher() -> None:
                while (await client.get(f"/api/v1/jobs/{job_id}")).json()["state"] in (
                        "queued", "heating", "printing"):
                    await asyncio.sleep(0.1)
                done.set()

            await asyncio.gather(watcher(), *(one_client(i) for i in range(clients)))
        return latencies
    return load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=20000)
    ap.add_argument("--speedup", type=float, default=1000.0)
    ap.add_argument("--clients", type=int, default=50)
    args = ap.parse_args()
    port = f"sim://generic_marlin?speedup={args.speedup:g}"
    with tempfile.TemporaryDirectory(prefix="bench_daemon_") as tmp:
        tmp = Path(tmp)
        gcode = tmp / "segments.gcode"
        lines = make_gcode(gcode, args.lines)
        print(f"job: {lines} lines of short G1 segments, printer {port}")

        # the fixed cost of a process start (imports, connect) comes out as the difference
        # between a tiny job and the real one
        tiny = tmp / "tiny.gcode"
        tiny_lines = make_gcode(tiny, 200)
        wall_0, cpu_0 = bench_print(tiny, port)
        wall_p, cpu_p = bench_print(gcode, port)
        wall_p, cpu_p = wall_p - wall_0, cpu_p - cpu_0
        per_line = lines - tiny_lines
        print(f"adahost print : {per_line / wall_p:8.0f} lines/s  {1e6 * cpu_p / per_line:7.1f} us"
              f" CPU per line (start-up {cpu_0:.2f} s CPU subtracted)")
        cpu_p, wall_p = cpu_p * lines / per_line, wall_p * lines / per_line
        daemon = Daemon(tmp / "state", port)
        try:
            wall_d, cpu_d, _ = stream_once(daemon, gcode)
            print(f"adahost serve : {lines / wall_d:8.0f} lines/s  {1e6 * cpu_d / lines:7.1f} us"
                  f" CPU per line   (x{cpu_d / cpu_p:.2f} CPU of print, x{wall_p / wall_d:.2f}"
                  " speed)")
            wall_l, cpu_l, lat = stream_once(daemon, gcode, concurrent_status(args.clients))
            print(f"  + {args.clients} status clients: {lines / wall_l:8.0f} lines/s "
                  f"({wall_d / wall_l:.2f} of the unloaded rate), {len(lat)} requests, "
                  f"{len(lat) / wall_l:.0f} req/s")
            if lat:
                extra = cpu_l - cpu_d * wall_l / wall_d  # beyond streaming for as long
                print(f"  daemon CPU per status request: {1e3 * extra / len(lat):.2f} ms "
                      f"(the 50 clients run in this benchmark's process, on the same cores)")
                ms = sorted(1000 * x for x in lat)
                p = lambda q: ms[min(len(ms) - 1, int(q * len(ms)))]  # noqa: E731
                print(f"  latency ms: p50 {statistics.median(ms):.1f}  p95 {p(0.95):.1f}  "
                      f"p99 {p(0.99):.1f}  max {ms[-1]:.1f}")
        finally:
            daemon.close()


if __name__ == "__main__":
    main()
