"""What an open dashboard costs the daemon: CPU per streamed line with none open and with one
open (the real page in headless Chromium, signed in, on the live event stream).

    .venv/bin/python bench/bench_daemon.py --dashboard [--speedup 10] [--lines 60000]
        [--window 8] [--pairs 4] [--client page|sse|blank]

One job streams to the simulated printer; windows of `--window` seconds alternate without
and with the dashboard (a browser opened before its window starts and closed after, so its
start-up and first load are not charged to the window), `--pairs` times, and the daemon's user+system CPU is
divided by the lines the printer confirmed in each window; the share of the daemon's main
thread (the event loop: HTTP, the event streams) is printed apart, as that is where the
page's own work lands, while the streaming threads' figures also move with the machine's
load. The load average is printed before and after. The browser runs in its own
processes, so its CPU is not the daemon's; on a loaded 2-core machine it still competes for
the cores, which is why the rate of the stream is printed too. Figures are printed, never
asserted. Needs selenium and Debian's chromium + chromium-driver. `--client sse` opens only
the page's event stream, from a small httpx reader in a child process: what the stream alone
costs, apart from a browser busy drawing on the same two cores; `--client blank` opens the
same browser on about:blank: the cost of a browser on the machine, not of the page (at a
station the browser runs on a phone or a desktop, not on the Pi).
"""
from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-dev-shm-usage", "--window-size=1280,1000")
SETTLE_S = 3.0  # after the page reports "live", before its window: its first load is apart


class Dashboard:
    """The dashboard page open in headless Chromium, signed in with the daemon's key (or,
    with `blank`, the same browser on about:blank: what a browser costs the machine)."""

    def __init__(self, url: str, key: str, blank: bool = False):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        from selenium.webdriver.common.by import By
        from selenium.webdriver.support.ui import WebDriverWait

        options = webdriver.ChromeOptions()
        options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
        self.profile = tempfile.mkdtemp(prefix="bench-chromium-")
        for flag in (*FLAGS, f"--user-data-dir={self.profile}"):
            options.add_argument(flag)
        self.driver = webdriver.Chrome(
            service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"),
            options=options)
        if blank:
            self.driver.get("about:blank")
            return
        self.driver.get(url + "/")
        self.driver.execute_script("localStorage.setItem('adahost.apiKey', arguments[0])", key)
        self.driver.get(url + "/")
        WebDriverWait(self.driver, 30).until(
            lambda d: d.find_element(By.ID, "link-state").text == "live")

    def cpu(self) -> float:
        """CPU seconds of the browser's processes (chromedriver and every chromium below it)."""
        return tree_cpu(self.driver.service.process.pid)

    def close(self) -> None:
        self.driver.quit()
        shutil.rmtree(self.profile, ignore_errors=True)


SSE_READER = """
import sys, httpx
with httpx.stream("GET", sys.argv[1] + "/api/v1/events", headers={"X-Api-Key": sys.argv[2]},
                  timeout=None) as r:
    for line in r.iter_lines():
        pass
"""


class EventStreamOnly:
    """Just the dashboard's event stream, read by a child process."""

    def __init__(self, url: str, key: str):
        self.proc = subprocess.Popen([sys.executable, "-c", SSE_READER, url, key])

    def cpu(self) -> float:
        return tree_cpu(self.proc.pid)

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()


def tree_cpu(root: int) -> float:
    """user+system CPU seconds of a process and all its descendants (Linux /proc)."""
    from bench_daemon import cpu_seconds

    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    tree, total = {root}, 0.0
    for pid in sorted(parents):  # children have higher pids than parents, mostly
        if parents[pid] in tree:
            tree.add(pid)
    for pid in tree:
        try:
            total += cpu_seconds(pid)
        except OSError:
            pass
    return total


def loop_cpu(daemon) -> float:
    """CPU seconds of the daemon's main thread (its tid is the pid): uvicorn's event loop."""
    fields = Path(f"/proc/{daemon.proc.pid}/task/{daemon.proc.pid}/stat").read_text()
    fields = fields.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def window(daemon, job_id: int, seconds: float) -> tuple[float, float, float]:
    """(lines/s, daemon CPU us per confirmed line, of it the event loop's) over one window."""
    t0, n0 = time.perf_counter(), daemon.job(job_id)["lines_confirmed"]
    cpu0, loop0 = daemon.cpu, loop_cpu(daemon)
    time.sleep(seconds)  # a measuring window, not synchronisation
    t1, n1 = time.perf_counter(), daemon.job(job_id)["lines_confirmed"]
    cpu1, loop1 = daemon.cpu, loop_cpu(daemon)
    lines = max(n1 - n0, 1)
    return lines / (t1 - t0), 1e6 * (cpu1 - cpu0) / lines, 1e6 * (loop1 - loop0) / lines


def dashboard_windows(daemon, gcode, seconds: float, pairs: int, client: str = "page") -> None:
    job_id = daemon.submit(gcode)
    while daemon.job(job_id)["lines_confirmed"] < 100:
        time.sleep(0.02)
    without, with_page, load_cpu, client_cpu = [], [], [], []
    for pair in range(pairs):
        if pair % 2 == 0:  # the order alternates, so a drift of the job's cost cancels out
            without.append(window(daemon, job_id, seconds))
        cpu0 = daemon.cpu
        page = (EventStreamOnly(daemon.url, daemon.key) if client == "sse" else
                Dashboard(daemon.url, daemon.key, blank=client == "blank"))
        time.sleep(SETTLE_S)  # the page's first requests (lists, the layer index) are over
        load_cpu.append(daemon.cpu - cpu0)
        try:
            page_cpu0 = page.cpu()
            with_page.append(window(daemon, job_id, seconds))
            client_cpu.append((page.cpu() - page_cpu0) / seconds)
        finally:
            page.close()
        if pair % 2 == 1:
            without.append(window(daemon, job_id, seconds))
    state = daemon.job(job_id)["state"]
    if state != "printing":
        print(f"  !! the job was {state} by the end: use more --lines")
    opened = {"page": "one dashboard ", "sse": "event stream  ", "blank": "blank browser "}[client]
    for label, runs in (("no dashboard  ", without), (opened, with_page)):
        rates, cpus, loops = zip(*runs)
        print(f"  {label}: {statistics.mean(rates):7.0f} lines/s, daemon CPU per line "
              f"{statistics.mean(cpus):6.1f} us, of it the event loop {statistics.mean(loops):5.1f}"
              " us (windows: " + ", ".join(f"{c:.1f}" for c in cpus) + ")")
    ratio = statistics.mean(c for _, c, _ in with_page) / statistics.mean(
        c for _, c, _ in without)
    print(f"  CPU per line with the {opened.strip()} open: x{ratio:.3f} of none open; "
          f"opening it cost the daemon {1e3 * statistics.mean(load_cpu):.0f} ms CPU; the "
          f"client itself used {100 * statistics.mean(client_cpu):.0f} % of a core meanwhile")


def dashboard_main(args) -> None:
    from bench_daemon import Daemon, make_gcode, simulated_printer

    with tempfile.TemporaryDirectory(prefix="bench_daemon_") as tmp, \
            simulated_printer(args.printer, args.speedup, Path(tmp)) as port:
        gcode = Path(tmp) / "segments.gcode"
        lines = make_gcode(gcode, args.lines)
        print(f"job: {lines} lines of short G1 segments, printer {port}; {args.pairs} pairs of "
              f"{args.window:g} s windows without / with the dashboard ({args.client}) open; "
              "load average %.1f %.1f %.1f" % os.getloadavg())
        daemon = Daemon(Path(tmp) / "state", port, args.profile)
        try:
            dashboard_windows(daemon, gcode, args.window, args.pairs, args.client)
        finally:
            daemon.close()
        print("  load average at the end %.1f %.1f %.1f" % os.getloadavg())
