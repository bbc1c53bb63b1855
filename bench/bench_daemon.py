"""The daemon's own overhead: CPU per streamed line beside `adahost print`, and API latency
under 50 concurrent status requests while a job streams (and whether the stream slows).

    .venv/bin/python bench/bench_daemon.py [--lines 60000] [--speedup 1000] [--clients 50]
        [--window 4] [--load auto|wrk|python] [--interval 0.5] [--printer inproc|pty]
        [--profile daemon.html|.pyisession|.txt]
    .venv/bin/python bench/bench_daemon.py --dashboard [--speedup 10]   (bench_dashboard.py)
    .venv/bin/python bench/bench_daemon.py --push 20 [--printers 4] [--speedup 50] [--pairs 3]

`--push N` measures the OctoPrint push socket instead: PRINTERS simulated printers stream at
once while N socket clients (spread over the printers' mounts, each logged in passively and
authenticated, in a child process) receive `current` frames; it prints the daemon's CPU per
streamed line without and with the clients, and their ratio.

`--farm` measures the daemon's CPU per line with one printer streaming against all of
PRINTERS at once (bench/bench_farm.py).

Each run streams the same synthetic G-code (short segments, the hard case for a host) to a
simulated printer: `sim://generic_marlin` inside the streaming process (the default, so it
competes with the API for the same interpreter: harder than a real printer), or with
`--printer pty` `adahost simulate` in a child process on a pseudo-terminal, as a printer on
USB would be. CPU is the streaming process's user+system time from /proc (Linux).

The load runs in its own process - `wrk` when it is on PATH (apt-get install wrk), else a
small asyncio + httpx client in a child interpreter - so its CPU is not charged to the
daemon and its latencies are the daemon's, not the load generator's. The stream's rate is
taken from the job's own confirmed-line count over a window of `--window` seconds without
load, then over an equal window under load, both in the middle of one job. `--profile`
runs the daemon under pyinstrument (its event-loop thread) and writes the report there.
Figures are printed, never asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
ADAHOST = [sys.executable, "-m", "host.cli"]
TICKS = os.sysconf("SC_CLK_TCK")
STATUS_PATHS = ("/api/v1/printers", "/api/printer", "/api/job")  # what dashboards poll
FINISHED = ("done", "failed", "cancelled", "interrupted")
RENDERERS = {".html": "html", ".pyisession": "pyisession"}  # reload: pyinstrument --load

WRK_SCRIPT = """
local paths = {%s}
local pause_ms = %d
local i = 0
if pause_ms > 0 then
  delay = function() return pause_ms end
end
request = function()
  i = i + 1
  return wrk.format("GET", paths[(i %% #paths) + 1])
end
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format("RESULT %%d %%d %%d %%d %%d %%d\\n", summary.requests,
    latency:percentile(50), latency:percentile(95), latency:percentile(99), latency.max,
    e.connect + e.read + e.write + e.timeout + e.status))
end
"""

PYTHON_LOAD = """
import asyncio, json, sys, time
import httpx
url, key, clients, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
paths, interval = sys.argv[5].split(","), float(sys.argv[6])
async def main():
    lat, errors = [], 0
    limits = httpx.Limits(max_connections=clients)
    async with httpx.AsyncClient(base_url=url, headers={"X-Api-Key": key}, limits=limits,
                                 timeout=60) as client:
        end = time.perf_counter() + seconds
        async def one(i):
            nonlocal errors
            path = paths[i % len(paths)]
            while time.perf_counter() < end:
                t = time.perf_counter()
                r = await client.get(path)
                lat.append(time.perf_counter() - t)
                errors += r.status_code != 200
                await asyncio.sleep(max(0.0, interval - (time.perf_counter() - t)))
        await asyncio.gather(*(one(i) for i in range(clients)))
    print(json.dumps({"latencies": lat, "errors": errors}))
asyncio.run(main())
"""


@contextmanager
def simulated_printer(kind: str, speedup: float, tmp: Path) -> Iterator[str]:
    """The port to stream to: a sim:// URL, or a pty served by a child `adahost simulate`."""
    if kind == "inproc":
        yield f"sim://generic_marlin?speedup={speedup:g}"
        return
    link = tmp / "sim-pty"
    proc = subprocess.Popen([*ADAHOST, "simulate", "--profile", "generic_marlin", "--speedup",
                             f"{speedup:g}", "--link", str(link), "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    try:
        proc.stdout.readline()  # the device path: the link exists from here on
        yield str(link)
    finally:
        proc.send_signal(2)
        proc.wait(10)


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
    def __init__(self, state: Path, port: str, profile: Path | None = None, count: int = 1,
                 ports: list[str] | None = None):
        state.mkdir(parents=True, exist_ok=True)
        config = state / "adahost.toml"
        ports = ports or [port] * count
        self.names = ["sim"] + [f"sim{i}" for i in range(1, len(ports))]
        config.write_text("".join(f'[[printers]]\nname = "{n}"\nport = "{p}"\n'
                                  'profile = "generic_marlin"\n'
                                  for n, p in zip(self.names, ports)))
        prefix = ADAHOST
        if profile is not None:
            prefix = [sys.executable, "-m", "pyinstrument", "-o", str(profile),
                      "-r", RENDERERS.get(profile.suffix, "text"), "-m", "host.cli"]
        self.proc = subprocess.Popen([*prefix, "serve", "--config", str(config), "--state-dir",
                                      str(state), "--http-port", "0", "--log-level", "warning"],
                                     cwd=ROOT)
        endpoint = state / "endpoint.json"
        deadline = time.monotonic() + 30
        while not endpoint.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the daemon did not start")
            time.sleep(0.05)
        self.url = json.loads(endpoint.read_text())["url"]
        self.key = (state / "api_key").read_text().strip()
        self.client = httpx.Client(base_url=self.url, headers={"X-Api-Key": self.key},
                                   timeout=60)
        deadline = time.monotonic() + 30
        while any(self.client.get(f"/api/v1/printers/{n}").json()["state"] != "idle"
                  for n in self.names):
            if time.monotonic() > deadline:
                raise SystemExit("the simulated printer did not connect")
            time.sleep(0.05)

    @property
    def cpu(self) -> float:
        return cpu_seconds(self.proc.pid)

    def submit(self, gcode: Path, printer: str = "sim") -> int:
        r = self.client.post("/api/v1/jobs", params={"filename": gcode.name,
                                                     "printer": printer},
                             content=gcode.read_bytes())
        r.raise_for_status()
        return r.json()["id"]

    def job(self, job_id: int) -> dict:
        return self.client.get(f"/api/v1/jobs/{job_id}").json()

    def wait_done(self, job_id: int) -> dict:
        while (job := self.job(job_id))["state"] not in FINISHED:
            time.sleep(0.05)
        if job["state"] != "done":
            raise SystemExit(f"job ended {job['state']}: {job['reason']}")
        return job

    def close(self) -> None:
        self.client.close()
        self.proc.send_signal(2)  # SIGINT: pyinstrument writes its report on the way out
        self.proc.wait(30)


def run_load(daemon: Daemon, kind: str, clients: int, seconds: float, tmp: Path,
             interval: float = 0.0) -> dict:
    """Load from another process: requests, latency percentiles (ms), errors. Closed loop
    (each client asks again at once) unless `interval` paces each client (wrk waits that
    long after each answer; the python client to that long after each request began)."""
    if kind == "wrk":
        script = tmp / "status.lua"
        script.write_text(WRK_SCRIPT % (", ".join(f'"{p}"' for p in STATUS_PATHS),
                                        round(interval * 1000)))
        out = subprocess.run(["wrk", "-t1", f"-c{clients}", f"-d{seconds:g}s", "--timeout", "30s",
                              "-s", str(script), "-H", f"X-Api-Key: {daemon.key}", daemon.url],
                             capture_output=True, text=True, check=True).stdout
        line = next(x for x in out.splitlines() if x.startswith("RESULT"))
        n, p50, p95, p99, worst, errors = (int(v) for v in line.split()[1:])
        return {"requests": n, "p50": p50 / 1e3, "p95": p95 / 1e3, "p99": p99 / 1e3,
                "max": worst / 1e3, "errors": errors}
    out = subprocess.run([sys.executable, "-c", PYTHON_LOAD, daemon.url, daemon.key,
                          str(clients), str(seconds), ",".join(STATUS_PATHS), str(interval)],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    data = json.loads(out)
    ms = sorted(1000 * x for x in data["latencies"])
    pick = lambda q: ms[min(len(ms) - 1, int(q * len(ms)))]  # noqa: E731
    return {"requests": len(ms), "p50": pick(0.5), "p95": pick(0.95), "p99": pick(0.99),
            "max": ms[-1], "errors": data["errors"]}


def confirmed(daemon: Daemon, job_id: int) -> tuple[float, int]:
    return time.perf_counter(), daemon.job(job_id)["lines_confirmed"]


def stream_window(daemon: Daemon, job_id: int, seconds: float, load=None) -> tuple:
    """(lines/s, daemon CPU s, load result) over one window of the running job."""
    (t0, n0), cpu0 = confirmed(daemon, job_id), daemon.cpu
    result = load() if load is not None else time.sleep(seconds)
    (t1, n1), cpu1 = confirmed(daemon, job_id), daemon.cpu
    return (n1 - n0) / (t1 - t0), cpu1 - cpu0, result


def show_latency(label: str, r: dict, seconds: float) -> None:
    print(f"  {label}: {r['requests'] / seconds:6.0f} req/s, latency ms p50 {r['p50']:.1f}  "
          f"p95 {r['p95']:.1f}  p99 {r['p99']:.1f}  max {r['max']:.1f}"
          + (f"  ({r['errors']} errors)" if r["errors"] else ""))


PUSH_CLIENTS = """
import asyncio, json, sys, time
import httpx, websockets
url, key, count, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
mounts = sys.argv[5].split(",")
async def one(i, ready, go):
    prefix = mounts[i % len(mounts)]
    async with httpx.AsyncClient(headers={"X-Api-Key": key}) as http:
        user = (await http.post(url + prefix + "/api/login", json={"passive": True})).json()
    async with websockets.connect(url.replace("http", "ws") + prefix + "/sockjs/websocket",
                                  max_size=None) as ws:
        await ws.recv()
        await ws.send(json.dumps({"auth": user["name"] + ":" + user["session"]}))
        await ws.recv()
        ready.append(i)
        await go.wait()
        frames, end = 0, time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:
            try:
                await asyncio.wait_for(ws.recv(), left)
                frames += 1
            except asyncio.TimeoutError:
                break
        return frames
async def main():
    ready, go = [], asyncio.Event()
    tasks = [asyncio.create_task(one(i, ready, go)) for i in range(count)]
    while len(ready) < count:
        await asyncio.sleep(0.05)
    print("READY", flush=True)
    sys.stdin.readline()
    go.set()
    print(json.dumps({"frames": sum(await asyncio.gather(*tasks))}), flush=True)
asyncio.run(main())
"""


def bench_push(args, tmp: Path, port: str) -> None:
    gcode = tmp / "segments.gcode"
    lines = make_gcode(gcode, args.lines)
    daemon = Daemon(tmp / "state", port, args.profile, count=args.printers)
    print(f"push: {args.printers} printers each streaming {lines} lines ({port}), "
          f"{args.push} socket clients, {args.window:g} s windows")
    try:
        jobs = [daemon.submit(gcode, name) for name in daemon.names]

        def streamed() -> int:
            return sum(daemon.job(j)["lines_confirmed"] for j in jobs)

        while streamed() < 100 * len(jobs):
            time.sleep(0.02)

        def window(seconds: float) -> tuple[float, float]:
            n0, cpu0, t0 = streamed(), daemon.cpu, time.perf_counter()
            time.sleep(seconds)
            n1, cpu1, t1 = streamed(), daemon.cpu, time.perf_counter()
            return (n1 - n0) / (t1 - t0), (cpu1 - cpu0) / max(1, n1 - n0)

        mounts = ",".join([""] + [f"/printers/{n}" for n in daemon.names[1:]])

        def with_clients() -> tuple[float, float, int]:
            child = subprocess.Popen([sys.executable, "-c", PUSH_CLIENTS, daemon.url,
                                      daemon.key, str(args.push), str(args.window), mounts],
                                     cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)
            if child.stdout.readline().strip() != "READY":
                raise SystemExit("the socket clients did not connect")
            child.stdin.write("go\n")
            child.stdin.flush()
            rate, per = window(args.window)
            frames = json.loads(child.stdout.readline())["frames"]
            child.wait(30)
            return rate, per, frames

        ratios = []
        for i in range(args.pairs):  # alternated, so a drift in the machine's load shows
            rate_a, per_a = window(args.window)
            rate_b, per_b, frames = with_clients()
            ratios.append(per_b / per_a)
            print(f"  pair {i + 1}: no clients {rate_a:6.0f} lines/s {1e6 * per_a:6.1f} us CPU"
                  f"/line | {args.push} clients {rate_b:6.0f} lines/s {1e6 * per_b:6.1f} us"
                  f" CPU/line ({frames / args.window:.0f} frames/s) | x{per_b / per_a:.3f}")
        ratios.sort()
        print(f"  per-line CPU with {args.push} clients: median x{ratios[len(ratios) // 2]:.3f}"
              f" of without (range x{ratios[0]:.3f}-x{ratios[-1]:.3f}, {args.pairs} pairs)")
        if any(daemon.job(j)["state"] in FINISHED for j in jobs):
            print("  !! a job ended before the last window: use more --lines")
    finally:
        daemon.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=60000)
    ap.add_argument("--speedup", type=float, default=1000.0)
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--window", type=float, default=4.0, help="seconds per measured window")
    ap.add_argument("--load", choices=("auto", "wrk", "python"), default="auto")
    ap.add_argument("--interval", type=float, default=0.5, help="also a paced run: each "
                    "client asks every INTERVAL s, as a dashboard does (0: skip it)")
    ap.add_argument("--profile", type=Path, help="run the daemon under pyinstrument")
    ap.add_argument("--printer", choices=("inproc", "pty"), default="inproc",
                    help="sim:// inside the streaming process, or `adahost simulate` in a "
                    "child process on a pseudo-terminal (like a real printer on USB)")
    ap.add_argument("--dashboard", action="store_true", help="only compare the daemon's CPU "
                    "per streamed line with the browser dashboard open and without "
                    "(bench_dashboard.py)")
    ap.add_argument("--pairs", type=int, default=3, help="with --dashboard or --push: "
                    "window pairs")
    ap.add_argument("--push", type=int, default=0, help="measure N push-socket clients "
                    "over --printers streaming printers instead")
    ap.add_argument("--printers", type=int, default=4)
    ap.add_argument("--client", choices=("page", "sse", "blank"), default="page", help="with "
                    "--dashboard: the page in Chromium, its event stream, or about:blank")
    ap.add_argument("--farm", action="store_true", help="daemon CPU per line with --printers "
                    "printers streaming at once against one")
    args = ap.parse_args()
    if args.dashboard:
        from bench_dashboard import dashboard_main
        return dashboard_main(args)
    if args.farm:
        from bench_farm import bench_farm  # (bench/ is on sys.path as the script's folder)

        with tempfile.TemporaryDirectory(prefix="bench_farm_") as tmp:
            return bench_farm(args, Path(tmp))
    if args.push:
        with tempfile.TemporaryDirectory(prefix="bench_push_") as tmp, \
                simulated_printer("inproc", args.speedup, Path(tmp)) as port:
            return bench_push(args, Path(tmp), port)
    load_kind = args.load if args.load != "auto" else ("wrk" if shutil.which("wrk") else "python")
    with tempfile.TemporaryDirectory(prefix="bench_daemon_") as tmp, \
            simulated_printer(args.printer, args.speedup, Path(tmp)) as port:
        tmp = Path(tmp)
        gcode = tmp / "segments.gcode"
        lines = make_gcode(gcode, args.lines)
        print(f"job: {lines} lines of short G1 segments, printer {port}; load: {args.clients}"
              f" clients from {load_kind} in its own process, {args.window:g} s windows")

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
        daemon = Daemon(tmp / "state", port, args.profile)
        try:
            cpu0, t0 = daemon.cpu, time.perf_counter()
            daemon.wait_done(daemon.submit(gcode))
            wall_d, cpu_d = time.perf_counter() - t0, daemon.cpu - cpu0
            print(f"adahost serve : {lines / wall_d:8.0f} lines/s  {1e6 * cpu_d / lines:7.1f} us"
                  f" CPU per line   (x{cpu_d / cpu_p:.2f} CPU of print, x{wall_p / wall_d:.2f}"
                  " speed)")

            def load() -> dict:
                return run_load(daemon, load_kind, args.clients, args.window, tmp)

            idle_cpu0 = daemon.cpu
            idle = load()
            idle_cpu = daemon.cpu - idle_cpu0
            show_latency("idle printer  ", idle, args.window)
            job_id = daemon.submit(gcode)
            while daemon.job(job_id)["lines_confirmed"] < 100:
                time.sleep(0.02)
            rate_a, cpu_a, _ = stream_window(daemon, job_id, args.window)
            rate_b, cpu_b, busy = stream_window(daemon, job_id, args.window, load)
            paced = None
            if args.interval > 0:
                rate_c, _, paced = stream_window(daemon, job_id, args.window, lambda: run_load(
                    daemon, load_kind, args.clients, args.window, tmp, args.interval))
            left = daemon.wait_done(job_id)
            show_latency("while printing", busy, args.window)
            if paced is not None:
                show_latency(f"paced {args.interval:g} s ", paced, args.window)
                ended = " (the job ended before this window: use more --lines)" if (
                    daemon.job(job_id)["state"] in FINISHED and rate_c == 0) else ""
                print(f"  stream under the paced load: {rate_c:8.0f} lines/s{ended}")
            print(f"  stream: {rate_a:8.0f} lines/s without load, {rate_b:8.0f} with it "
                  f"({rate_b / rate_a:.2f} of the unloaded rate)")
            if busy["requests"]:
                print(f"  daemon CPU per status request: {1e3 * idle_cpu / idle['requests']:.2f}"
                      f" ms idle, {1e3 * (cpu_b - cpu_a) / busy['requests']:.2f} ms while "
                      "printing (beyond streaming alone)")
            if left["lines_confirmed"] != left["lines_total"]:
                print(f"  !! job confirmed {left['lines_confirmed']} of {left['lines_total']}")
        finally:
            daemon.close()
        if args.profile:
            print(f"profile of the daemon: {args.profile}")


if __name__ == "__main__":
    main()
