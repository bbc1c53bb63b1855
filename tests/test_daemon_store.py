"""The job record survives restarts; ports that vanish end jobs as interrupted, not lost."""
from __future__ import annotations

from daemon_helpers import (FakePrinters, RunningDaemon, commands_of, gcode_file,
                            two_printer_settings, wait_until)
from drivers.errors import ConnectionLost
from host.daemon.store import JobStore


def test_recover_settles_what_a_crash_left(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite")
    src = gcode_file(tmp_path / "a.gcode")
    printing, slicing, queued, done, paused = (
        store.add("alpha", n, src, "gcode", 10) for n in ("p", "s", "q", "d", "z"))
    store.move(printing.id, "heating")
    store.move(printing.id, "printing", lines_confirmed=42, lines_total=100)
    store.move(slicing.id, "slicing")
    for state in ("heating", "finishing", "done"):
        store.move(done.id, state, lines_confirmed=100)
    for state in ("heating", "printing", "pausing", "paused"):
        store.move(paused.id, state, lines_confirmed=7)
    store.close()  # as if the process died: nobody ran the workers' clean-up

    again = JobStore(tmp_path / "jobs.sqlite")
    interrupted = again.recover()
    assert {j.id for j in interrupted} == {printing.id, paused.id}
    p = again.get(printing.id)
    assert p.state == "interrupted" and p.lines_confirmed == 42 and "line 42" in p.reason
    assert "not restarted" in p.reason and p.finished is not None
    assert again.get(paused.id).reason.count("line 7") == 1
    assert again.get(slicing.id).state == "queued"  # nothing had reached the printer
    assert again.get(queued.id).state == "queued" and again.get(done.id).state == "done"
    assert again.next_queued("alpha").id == slicing.id  # oldest first


def test_claim_lets_only_one_side_win(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite")
    job = store.add("alpha", "x", tmp_path / "x.gcode", "gcode", 1)
    assert store.claim(job.id, "queued", "cancelled") is not None
    assert store.claim(job.id, "queued", "heating") is None
    assert store.get(job.id).state == "cancelled"


def test_restart_keeps_a_queued_job_and_prints_it(tmp_path):
    offline = FakePrinters()
    offline.setup["alpha"] = lambda s: setattr(s, "connect_error", "no such port")
    state = tmp_path / "state"
    first = RunningDaemon(two_printer_settings(), state, session_factory=offline)
    part = gcode_file(tmp_path / "wait.gcode")
    job = first.client.post("/api/v1/jobs", params={"filename": part.name},
                            content=part.read_bytes()).json()
    assert first.client.get("/api/v1/printers/alpha").json()["state"] == "offline"
    assert first.job(job["id"])["state"] == "queued"
    first.close()

    online = FakePrinters()
    second = RunningDaemon(two_printer_settings(), state, session_factory=online)
    try:
        assert second.key == first.key  # the key is kept, slicers stay configured
        assert second.wait_job(job["id"], "done")["name"] == "wait.gcode"
        assert online.latest("alpha").executed == commands_of(part)
    finally:
        second.close()


def test_a_job_on_the_printer_when_the_daemon_stops_is_interrupted_not_restarted(tmp_path):
    printers = FakePrinters()
    printers.setup["alpha"] = lambda s: setattr(s, "hold_at", 6)
    state = tmp_path / "state"
    first = RunningDaemon(two_printer_settings(), state, session_factory=printers)
    part = gcode_file(tmp_path / "long.gcode", moves=100)
    job = first.client.post("/api/v1/jobs", params={"filename": part.name},
                            content=part.read_bytes()).json()
    first.wait_at_gate("alpha", printers.latest("alpha"))
    first.close()  # stops the job safely (the session is cancelled)

    again = FakePrinters()
    second = RunningDaemon(two_printer_settings(), state, session_factory=again)
    try:
        record = second.job(job["id"])
        assert record["state"] == "interrupted" and record["lines_confirmed"] == 6
        assert "line 6" in record["reason"]
        wait_until(lambda: second.station.workers["alpha"].link == "idle", what="alpha idle")
        assert again.latest("alpha").executed == []  # never silently restarted
    finally:
        second.close()


def test_port_lost_mid_job_interrupts_it_and_the_worker_reconnects(tmp_path):
    printers = FakePrinters()
    def first_session_loses_its_port(session):
        if not printers.sessions.get("alpha"):
            session.fault_at = (9, "connection_lost", "the port went away")

    printers.setup["alpha"] = first_session_loses_its_port
    d = RunningDaemon(two_printer_settings(reconnect_interval_s=0.05), tmp_path / "s",
                      session_factory=printers)
    try:
        part = gcode_file(tmp_path / "p.gcode", moves=30)
        first = d.client.post("/api/v1/jobs", params={"filename": part.name},
                              content=part.read_bytes()).json()
        lost = d.wait_job(first["id"], "interrupted")
        assert lost["lines_confirmed"] == 9 and "the port went away" in lost["reason"]
        assert printers.sessions["alpha"][0].closed
        wait_until(lambda: len(printers.sessions["alpha"]) >= 2, what="a reconnect")
        second = d.client.post("/api/v1/jobs", params={"filename": part.name},
                               content=part.read_bytes()).json()
        # half a part is on the bed: nothing starts until someone clears it
        assert d.job(second["id"])["state"] == "queued"
        assert d.client.post("/api/v1/printers/alpha/clear").status_code == 200
        assert d.wait_job(second["id"], "done")["state"] == "done"
        assert printers.latest("alpha").executed == commands_of(part)
    finally:
        d.close()


def test_unplugged_idle_printer_goes_offline_and_comes_back(tmp_path):
    device = tmp_path / "usb-Ultimaker_2_plus-if00"  # stands for a /dev/serial/by-id link
    device.touch()

    def plug_check(session):
        if not device.exists():
            session.connect_error = f"{device} does not exist"

    printers = FakePrinters()
    printers.setup["alpha"] = plug_check
    d = RunningDaemon(two_printer_settings(ports=(str(device), "fake://b"),
                                           reconnect_interval_s=0.05),
                      tmp_path / "s", session_factory=printers)
    try:
        alpha = d.station.workers["alpha"]
        wait_until(lambda: alpha.link == "idle", what="alpha connected")
        device.unlink()
        wait_until(lambda: alpha.link == "offline", what="alpha noticed the unplug")
        assert device.name in d.client.get("/api/v1/printers/alpha").json()["error"]
        device.touch()
        wait_until(lambda: alpha.link == "idle", what="alpha reconnected")
        assert len(printers.sessions["alpha"]) >= 2
    finally:
        d.close()


def test_connection_lost_raised_by_connect_is_offline_not_a_crash(tmp_path):
    def refuse(printer, profile):
        raise ConnectionLost(f"{printer.port}: no such device")

    d = RunningDaemon(two_printer_settings(), tmp_path / "s", session_factory=refuse)
    try:
        status = wait_until(lambda: (s := d.client.get("/api/v1/printers/beta").json())["error"]
                            and s, what="an error message")
        assert status["state"] == "offline" and "no such device" in status["error"]
    finally:
        d.close()


def test_slicer_estimates_are_read_from_the_header(tmp_path):
    from host.daemon.recorder import estimated_seconds, scan_gcode

    assert estimated_seconds(b";TIME:2232\n") == 2232.0
    assert estimated_seconds(b"; estimated printing time (normal mode) = 1d 2h 3m 4s\n") == (
        ((24 + 2) * 60 + 3) * 60 + 4)
    assert estimated_seconds(b"; estimated printing time (normal mode) = 42s\n") == 42.0
    assert estimated_seconds(b";LAYER:3\n") is None
    path = tmp_path / "j.gcode"
    path.write_text(";FLAVOR:Marlin\n;TIME:95\nG28\nM190 S60\nM109 S200\nG1 X1\n")
    assert scan_gcode(path) == (6, 5, 95.0)


def test_the_store_refuses_a_change_not_in_the_table(tmp_path):
    import pytest

    from host.daemon.jobstate import TRANSITIONS, IllegalTransition, JobState

    store = JobStore(tmp_path / "jobs.sqlite")
    job = store.add("alpha", "x", tmp_path / "x.gcode", "gcode", 1)
    with pytest.raises(IllegalTransition, match="queued -> printing"):
        store.move(job.id, "printing")  # a job heats (or slices) before it prints
    assert store.get(job.id).state == "queued"
    with pytest.raises(ValueError, match="move"):
        store.update(job.id, state="done")  # the state changes only through the table
    for to in ("heating", "printing", "cancelling", "cancelled"):
        store.move(job.id, to)
    with pytest.raises(IllegalTransition):
        store.move(job.id, "printing")  # nothing leaves a finished state
    assert all(not TRANSITIONS[s] for s in (JobState.DONE, JobState.CANCELLED))
    # every state can be reached (queued again: a slice the daemon's stop interrupted)
    assert {t for nexts in TRANSITIONS.values() for t in nexts} == set(JobState)


def test_a_change_hands_listeners_the_new_row(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite")
    seen = []
    store.listeners.append(seen.append)
    job = store.add("alpha", "x", tmp_path / "x.gcode", "gcode", 1)
    moved = store.move(job.id, "heating", expect="queued", started=5.0)
    assert moved.state == "heating" and moved.started == 5.0
    assert [j.state for j in seen] == ["queued", "heating"] and seen[-1] == moved
    assert store.move(job.id, "printing", expect="queued") is None  # lost a race: no change
    assert store.get(job.id).state == "heating" and len(seen) == 2
