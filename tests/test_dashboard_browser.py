"""The dashboard in a real headless Chromium against a daemon with two simulated printers.

One daemon and one browser for the module (they take seconds to start); the tests run in
file order and build on each other's state like a person at the station would: sign in,
watch temperatures, use the terminal, print a small STL to the end, then pause, resume and
cancel a longer G-code job. Every wait is a WebDriverWait that fails the test when it times
out. The browser's console is read after each test: any error there fails it.

Skipped, with the reason, where selenium, Chromium or its driver is not installed (Debian:
`apt-get install chromium chromium-driver`; `.ci/run` installs them).
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

from host.daemon.settings import DaemonSettings, PrinterSettings, ServerSettings
from tests.daemon_helpers import RunningDaemon, wait_until

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed "
                                "(pip install -e '.[test]')")
from selenium.common.exceptions import StaleElementReferenceException, TimeoutException  # noqa: E402,E501
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as ec  # noqa: E402
from selenium.webdriver.support.ui import Select, WebDriverWait  # noqa: E402

pytestmark = pytest.mark.slow
CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))),
                None)
CHROMEDRIVER = shutil.which("chromedriver") or (
    "/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").exists() else None)
if CHROMIUM is None or CHROMEDRIVER is None:
    pytest.skip("no headless browser: install Debian's chromium and chromium-driver",
                allow_module_level=True)

WAIT_S = 60.0
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-dev-shm-usage", "--window-size=1280,1000")


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    settings = DaemonSettings(
        server=ServerSettings(),
        printers=(PrinterSettings(name="alpha", port="sim://generic_marlin?speedup=200",
                                  profile="generic_marlin"),
                  PrinterSettings(name="beta", port="sim://generic_marlin?speedup=5",
                                  profile="generic_marlin")))
    daemon = RunningDaemon(settings, tmp_path_factory.mktemp("dash") / "state", slicer=None)
    wait_until(lambda: all(w.link == "idle" for w in daemon.station.workers.values()),
               timeout=WAIT_S, what="both simulated printers connected")
    yield daemon
    daemon.close()


@pytest.fixture(scope="module")
def browser(station):
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="adahost-chromium-")
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(autouse=True)
def no_console_errors(browser):
    yield
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, f"console errors: {errors}"


def wait(browser, condition, what: str, timeout: float = WAIT_S):
    try:
        return WebDriverWait(browser, timeout, poll_frequency=0.1,  # lists are redrawn live
                             ignored_exceptions=(StaleElementReferenceException,)).until(condition)
    except TimeoutException:
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}") from None


def card(browser, printer: str):
    return browser.find_element(By.CSS_SELECTOR, f"[data-testid=printer-card][data-printer={printer}]")


def in_card(browser, printer: str, testid: str):
    return card(browser, printer).find_element(By.CSS_SELECTOR, f"[data-testid={testid}]")


def by_testid(browser, name: str):
    return browser.find_element(By.CSS_SELECTOR, f"[data-testid={name}]")


def click(browser, element) -> None:
    """Click as a person would: scrolled to the middle, not under the sticky header."""
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", element)
    element.click()


def history(browser) -> list[dict]:
    """The history list's entries as {text, state}, read in one go (it is redrawn live)."""
    return browser.execute_script("""
        return [...document.querySelectorAll('[data-testid=history-list] li[data-job]')]
            .map(li => ({text: li.textContent, state: li.dataset.state}));""")


def select_printer(browser, printer: str) -> None:
    click(browser, browser.find_element(By.CSS_SELECTOR, f"#printer-tabs [data-printer={printer}]"))
    wait(browser, lambda b: "selected" in card(b, printer).get_attribute("class"),
         f"{printer} selected")


@pytest.fixture
def signed_in(browser, station):
    """The page open and signed in, whichever of this module's tests ran before on this
    worker: pytest-xdist (`--dist worksteal` in .ci/run) may hand a worker the module from
    its middle, with a fresh browser that never saw the sign-in test."""
    if not (browser.current_url.startswith(station.url)
            and browser.find_elements(By.CSS_SELECTOR, "[data-testid=printer-card]")):
        browser.get(station.url + "/")
        browser.execute_script("localStorage.setItem('adahost.apiKey', arguments[0])",
                               station.key)
        browser.get(station.url + "/")
        wait(browser, lambda b: len(b.find_elements(
            By.CSS_SELECTOR, "[data-testid=printer-card]")) == 2, "two printer cards")
    wait(browser, lambda b: b.find_element(By.ID, "link-state").text == "live", "live")


def test_a_wrong_key_is_refused_with_a_message_and_the_right_one_signs_in(browser, station):
    browser.get(station.url + "/")
    key_input = wait(browser, ec.visibility_of_element_located(
        (By.CSS_SELECTOR, "[data-testid=api-key-input]")), "the sign-in form")
    key_input.send_keys("0123456789ABCDEF0123456789ABCDEF\n")
    wait(browser, lambda b: "not valid" in b.find_element(By.ID, "signin-error").text,
         "the wrong-key message")
    key_input.clear()
    key_input.send_keys(station.key + "\n")
    wait(browser, lambda b: len(b.find_elements(By.CSS_SELECTOR, "[data-testid=printer-card]")) == 2,
         "two printer cards")
    wait(browser, lambda b: in_card(b, "alpha", "printer-state").text.lower() == "idle",
         "alpha idle")
    assert browser.execute_script("return localStorage.getItem('adahost.apiKey')") == station.key


@pytest.mark.usefixtures("signed_in")
def test_both_printers_temperatures_change_live(browser, station):
    readings = {}
    for printer, heater, target in (("alpha", "hotend", 60), ("beta", "bed", 45)):
        select_printer(browser, printer)
        testid_name = "hotend-temp" if heater == "hotend" else "bed-temp"
        readings[printer] = (testid_name, in_card(browser, printer, testid_name).text)
        form = browser.find_element(By.CSS_SELECTOR, f"#controls form[data-heater={heater}]")
        box = form.find_element(By.NAME, "target")
        box.clear()
        box.send_keys(str(target))
        click(browser, form.find_element(By.CSS_SELECTOR, "button:not([data-off])"))
        wait(browser, lambda b, p=printer, t=testid_name, v=target:
             f"/ {v}" in in_card(b, p, t).text, f"{printer}'s {heater} target shown")
    for printer, (name, before) in readings.items():
        wait(browser, lambda b, p=printer, n=name, v=before: in_card(b, p, n).text.split(" /")[0]
             != v.split(" /")[0], f"{printer}'s {name} reading to change from {before}")
    # the chart has drawn the readings (a blank canvas has no opaque pixel)
    drawn = browser.execute_script("""
        const c = arguments[0], g = c.getContext('2d');
        const d = g.getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n;""",
        in_card(browser, "alpha", "temp-chart"))
    assert drawn > 100


@pytest.mark.usefixtures("signed_in")
def test_a_terminal_command_gets_its_reply(browser, station):
    select_printer(browser, "alpha")
    box = by_testid(browser, "terminal-input")
    box.send_keys("M114\n")
    wait(browser, lambda b: "> M114" in by_testid(b, "terminal-log").text, "the command echoed")
    wait(browser, lambda b: "X:" in by_testid(b, "terminal-log").text and "Count" in
         by_testid(b, "terminal-log").text, "the M114 position report")


def small_part(tmp: Path) -> Path:
    import trimesh

    path = tmp / "tile.stl"
    trimesh.creation.box(extents=(8.0, 8.0, 0.8)).export(path)
    return path


def upload(browser, path: Path, printer: str) -> None:
    by_testid(browser, "upload-input").send_keys(str(path))
    wait(browser, lambda b: by_testid(b, "upload-start").is_enabled(), "the upload's estimate")
    Select(browser.find_element(By.CSS_SELECTOR, "#slice-form select[name=printer]")).select_by_value(printer)
    click(browser, by_testid(browser, "upload-start"))
    wait(browser, lambda b: "queued as job" in b.find_element(By.ID, "upload-status").text,
         "the job queued")


@pytest.mark.usefixtures("signed_in")
def test_an_uploaded_stl_is_estimated_then_prints_to_done(browser, station, tmp_path):
    upload(browser, small_part(tmp_path), "alpha")
    rows = browser.find_element(By.ID, "estimate-table").text
    assert "print time" in rows and "filament" in rows
    wait(browser, lambda b: b.execute_script(
        "const i = document.getElementById('estimate-plot'); return i.complete && i.naturalWidth > 0"),
        "the layer-thickness plot")
    done = wait(browser, lambda b: [e for e in history(b)
                                    if "tile.stl" in e["text"] and e["state"] == "done"],
                "the STL job done in the history", timeout=180)
    assert " m" in done[0]["text"]  # the filament it used
    assert in_card(browser, "alpha", "printer-state").text.lower() == "idle"
    clear = wait(browser, lambda b: (button := card(b, "alpha").find_element(
        By.CSS_SELECTOR, "button.clear-bed")).is_displayed() and button, "the bed-clear button")
    click(browser, clear)
    wait(browser, lambda b: station.station.workers["alpha"].bed_clear, "alpha's bed cleared")
    wait(browser, lambda b: not clear.is_displayed(), "the bed-clear button gone")


def layered_gcode(path: Path, layers: int, moves_per_layer: int) -> Path:
    """A job of `layers` layers, each a square spiral of short extruding moves."""
    out = ["; a hand-written layered job", f";LAYER_COUNT:{layers}", "G28", "G92 E0"]
    e = 0.0
    for n in range(layers):
        out += [f";LAYER:{n}", f"G0 Z{0.2 * (n + 1):.2f} F600"]
        for i in range(moves_per_layer):
            side, step = divmod(i, 4)
            r = 5 + (side % 40) * 0.5
            x, y = ((r, r), (-r, r), (-r, -r), (r, -r))[step]
            e += 0.05
            out.append(f"G1 X{100 + x:.2f} Y{100 + y:.2f} E{e:.3f} F1800")
    out += ["M104 S0", "M84"]
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.usefixtures("signed_in")
def test_a_job_pauses_resumes_shows_its_layers_and_cancels(browser, station, tmp_path):
    job = layered_gcode(tmp_path / "long.gcode", layers=4, moves_per_layer=1000)
    select_printer(browser, "beta")
    upload(browser, job, "beta")
    wait(browser, lambda b: in_card(b, "beta", "printer-state").text.lower() == "printing",
         "beta printing")
    wait(browser, lambda b: "layer" in in_card(b, "beta", "job-layer").text, "the layer shown")
    wait(browser, lambda b: "%" in in_card(b, "beta", "job-progress").text, "the progress shown")
    wait(browser, lambda b: " of 4, z " in b.find_element(By.ID, "layer-label").text,
         "the layer view's label")
    assert browser.execute_script("""
        const c = arguments[0], d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n;""",
        by_testid(browser, "layer-view")) > 100  # toolpaths drawn
    jog = browser.find_element(By.CSS_SELECTOR, "[data-jog='x+1']")
    assert not jog.is_enabled()  # moving the head would spoil the print
    click(browser, card(browser, "beta").find_element(By.CSS_SELECTOR, "button.pause"))
    wait(browser, lambda b: in_card(b, "beta", "printer-state").text.lower() == "paused",
         "beta paused")
    click(browser, card(browser, "beta").find_element(By.CSS_SELECTOR, "button.resume"))
    wait(browser, lambda b: in_card(b, "beta", "printer-state").text.lower() == "printing",
         "beta printing again")
    click(browser, in_card(browser, "beta", "cancel-job"))
    wait(browser, ec.alert_is_present(), "the confirmation").accept()
    wait(browser, lambda b: [e for e in history(b)
                             if "long.gcode" in e["text"] and e["state"] == "cancelled"],
         "the cancelled job in the history")
    wait(browser, lambda b: jog.is_enabled(), "the controls enabled again")


@pytest.mark.usefixtures("signed_in")
def test_without_an_event_stream_the_page_polls_and_stays_current(browser, station):
    # a browser (or a proxy) without server-sent events: the page must fall back to polling
    script = browser.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument",
                                     {"source": "delete window.EventSource;"})
    try:
        browser.get(station.url + "/")
        wait(browser, lambda b: b.find_element(By.ID, "link-state").text == "polling",
             "the page to say it polls")
        station.client.post("/api/v1/printers/beta/control",
                            json={"action": "temperature", "heater": "hotend", "target": 77})
        wait(browser, lambda b: "/ 77" in in_card(b, "beta", "hotend-temp").text,
             "the new target seen by polling")
    finally:
        browser.execute_cdp_cmd("Page.removeScriptToEvaluateOnNewDocument",
                                {"identifier": script["identifier"]})
