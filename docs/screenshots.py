"""Redraw docs/dashboard-desktop.png and docs/dashboard-phone.png: the dashboard of a daemon
with two simulated printers, one printing examples/bracket.stl with more jobs queued, the
other heated after a finished job, and an STL estimated in the upload panel.

    .venv/bin/python docs/screenshots.py     (needs chromium, chromium-driver and selenium)
"""
from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from host.daemon.server import DaemonServer  # noqa: E402
from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings  # noqa: E402

FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--disable-dev-shm-usage")


def until(predicate, timeout=300.0, what=""):
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.2)
    return value


def browser(width: int, height: int, mobile: bool):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for flag in (*FLAGS, f"--user-data-dir={tempfile.mkdtemp()}", f"--window-size={width},{height}"):
        options.add_argument(flag)
    if mobile:
        options.add_experimental_option("mobileEmulation", {"deviceMetrics": {
            "width": width, "height": height, "pixelRatio": 2.0}})
    return webdriver.Chrome(service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"),
                            options=options)


def shoot(url: str, key: str, out: Path, width: int, height: int, mobile: bool) -> None:
    from selenium.webdriver.common.by import By

    d = browser(width, height, mobile)
    try:
        d.get(url)
        d.execute_script("localStorage.setItem('adahost.apiKey', arguments[0])", key)
        d.get(url)
        until(lambda: d.find_elements(By.CSS_SELECTOR, "[data-testid=printer-card]"), 30, "cards")
        if not mobile:
            d.find_element(By.CSS_SELECTOR, "[data-testid=upload-input]").send_keys(
                str(ROOT / "examples" / "bracket.stl"))
            until(lambda: d.find_element(By.ID, "estimate-plot").get_attribute("src"), 120,
                  "the estimate")
        until(lambda: "of" in d.find_element(By.ID, "layer-label").text, 60, "the layer view")
        time.sleep(2)  # the charts' next readings
        full = d.execute_script("return document.documentElement.scrollHeight")
        if mobile:
            d.save_screenshot(str(out))
        else:
            d.set_window_size(width, full + 120)
            time.sleep(1)
            d.save_screenshot(str(out))
        print(f"wrote {out}")
    finally:
        d.quit()


def main() -> None:
    state = Path(tempfile.mkdtemp(prefix="adahost-shots-"))
    settings = DaemonSettings(server=ServerSettings(), printers=(
        PrinterSettings(name="um2", port="sim://ultimaker2plus?speedup=4", profile="ultimaker2plus"),
        PrinterSettings(name="bench", port="sim://generic_marlin?speedup=100",
                        profile="generic_marlin")))
    server = DaemonServer(settings, state, host="127.0.0.1", port=0)
    url = server.start()
    api = httpx.Client(base_url=url, headers={"X-Api-Key": server.api_key}, timeout=120)
    try:
        until(lambda: all(w.link == "idle" for w in server.station.workers.values()), 60,
              "printers")
        bracket = (ROOT / "examples" / "bracket.stl").read_bytes()
        done = api.post("/api/v1/jobs", params={"filename": "clip.stl", "printer": "bench"},
                        content=bracket).json()
        until(lambda: api.get(f"/api/v1/jobs/{done['id']}").json()["state"] == "done", 300,
              "the first job")
        api.post("/api/v1/printers/bench/clear")
        for heater, target in (("hotend", 210), ("bed", 60)):
            api.post("/api/v1/printers/bench/control",
                     json={"action": "temperature", "heater": heater, "target": target})
        for printer in ("bench", "um2"):
            api.post(f"/api/v1/printers/{printer}/terminal", json={"command": "M114"})
        job = api.post("/api/v1/jobs", params={"filename": "bracket.stl", "printer": "um2"},
                       content=bracket).json()
        for name in ("bracket-2.stl", "hook.stl"):
            api.post("/api/v1/jobs", params={"filename": name, "printer": "um2"}, content=bracket)
        until(lambda: (j := api.get(f"/api/v1/jobs/{job['id']}").json())["state"] == "printing"
              and (j["layer"] or 0) >= 3, 600, "the bracket printing")
        shoot(url, server.api_key, ROOT / "docs" / "dashboard-desktop.png", 1280, 900, False)
        shoot(url, server.api_key, ROOT / "docs" / "dashboard-phone.png", 390, 1400, True)
    finally:
        api.close()
        server.stop()
        shutil.rmtree(state, ignore_errors=True)


if __name__ == "__main__":
    main()
