"""The server-sent event stream, and slicing in a child process."""
from __future__ import annotations

import json
import threading

import pytest
from daemon_helpers import (FakePrinters, RunningDaemon, gcode_file, two_printer_settings,
                            wait_until)

from host.daemon.settings import DaemonSettings, ServerSettings

from host.daemon.slice_job import slice_in_subprocess
from host.daemon.worker import SliceFailed, SliceRequest


def _events(response):
    kind = None
    for line in response.iter_lines():
        if line.startswith("event: "):
            kind = line[7:]
        elif line.startswith("data: "):
            event = json.loads(line[6:])
            assert event["type"] == kind
            yield event


def test_event_stream_follows_a_job(tmp_path):
    d = RunningDaemon(two_printer_settings(), tmp_path / "s", session_factory=FakePrinters())
    try:
        part = gcode_file(tmp_path / "e.gcode", moves=20)
        with d.client.stream("GET", "/api/v1/events") as response:
            assert response.headers["content-type"].startswith("text/event-stream")
            events = _events(response)
            hello = next(events)
            assert [p["name"] for p in hello["printers"]] == ["alpha", "beta"]
            job = d.client.post("/api/v1/jobs", params={"filename": part.name, "printer": "beta"},
                                content=part.read_bytes()).json()
            states, progress = [], []
            for event in events:
                if event["type"] == "job" and event["job"] == job["id"]:
                    states.append(event["state"])
                    if event["state"] in ("done", "failed"):
                        break
                elif event["type"] == "progress":
                    assert event["printer"] == "beta"
                    progress.append(event["lines_confirmed"])
        assert states == ["queued", "heating", "printing", "finishing", "done"]
        assert progress and progress == sorted(progress)
        assert progress[-1] <= job["size"] and all(n >= 1 for n in progress)
    finally:
        d.close()


def test_event_streams_past_the_limit_get_503_json(tmp_path):
    base = two_printer_settings()
    settings = DaemonSettings(server=ServerSettings(max_event_clients=2), printers=base.printers)
    d = RunningDaemon(settings, tmp_path / "s", session_factory=FakePrinters())
    try:
        with d.client.stream("GET", "/api/v1/events") as first, \
                d.client.stream("GET", "/api/v1/events") as second:
            # kept: an abandoned line iterator makes httpx close its connection
            streams = _events(first), _events(second)
            assert [next(s)["type"] for s in streams] == ["hello", "hello"]
            refused = d.client.get("/api/v1/events")
            assert refused.status_code == 503
            assert "max_event_clients" in refused.json()["error"]
        # both closed: their slots come back once the server notices the disconnects
        wait_until(lambda: d.station.hub.subscriber_count == 0, what="streams released")
        with d.client.stream("GET", "/api/v1/events") as again:
            assert again.status_code == 200 and next(_events(again))["type"] == "hello"
    finally:
        d.close()


def _request(tmp_path, source, **kw):
    return SliceRequest(source=source, output=tmp_path / "out.gcode", profile="generic_marlin",
                        preset=kw.get("preset", "uniform"), overrides=kw.get("overrides", ()))


def test_child_process_slices_an_stl(tmp_path, example_stl):
    request = _request(tmp_path, example_stl, overrides=("infill_density=0.05",))
    slice_in_subprocess(request, threading.Event())
    text = request.output.read_text()
    assert ";LAYER:0" in text and "M109 S200" in text


def test_child_process_failure_is_one_line(tmp_path):
    broken = tmp_path / "broken.stl"
    broken.write_text("solid nothing\nendsolid nothing\n")
    with pytest.raises(SliceFailed) as err:
        slice_in_subprocess(_request(tmp_path, broken), threading.Event())
    assert "\n" not in str(err.value) and str(err.value)
    assert not (tmp_path / "out.gcode").exists()


def test_cancel_stops_the_child_process(tmp_path, example_stl):
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(SliceFailed, match="cancelled"):
        slice_in_subprocess(_request(tmp_path, example_stl), cancel)
    assert not (tmp_path / "out.gcode").exists()


def test_a_burst_of_events_wakes_a_waiting_stream_once_and_arrives_as_one_batch():
    import asyncio

    from host.daemon.events import EventHub

    async def scenario():
        hub = EventHub()
        subscription, remove = hub.add_subscriber()
        loop = asyncio.get_running_loop()
        wakeups = []

        class CountingLoop:  # the subscription's view of the loop: counts the wake-ups
            def call_soon_threadsafe(self, *args):
                wakeups.append(args)
                return loop.call_soon_threadsafe(*args)

            def create_future(self):
                return loop.create_future()
        subscription.loop = CountingLoop()
        assert await subscription.batch(0.01) == []  # nothing: the keepalive's turn
        waiting = asyncio.ensure_future(subscription.batch(60))
        await asyncio.sleep(0)  # the reader is now waiting on its future
        burst = threading.Thread(target=lambda: [hub.publish("progress", n=n)
                                                 for n in range(300)])
        burst.start()
        burst.join()
        events = await asyncio.wait_for(waiting, 60)
        # the first publish woke the reader; the rest of the burst just queued behind it
        got = [e["n"] for e in events]
        assert len(wakeups) == 1 and got[0] == 0
        got += [e["n"] for e in await subscription.batch(0.01)]
        assert got == list(range(300)) and len(wakeups) == 1
        for n in range(600):  # a reader that fell behind loses the oldest, keeps the newest
            hub.publish("progress", n=n)
        kept = [e["n"] for e in await subscription.batch(0.01)]
        assert kept == list(range(100, 600))
        remove()
        assert hub.subscriber_count == 0
    asyncio.run(scenario())
