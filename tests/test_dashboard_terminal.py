"""The dashboard terminal's event batching: a firmware that says something about every line
of a job must not cost the daemon an event (a JSON frame and a socket write per open page)
per line. No server, no threads of ours except the terminal's own timer."""
from __future__ import annotations

import threading
from types import SimpleNamespace

from drivers.session_events import LogLine
from host.daemon.events import EventHub
from host.daemon.terminal import Terminal


def recording_terminal(publish_s: float):
    hub = EventHub()
    events: list[dict] = []
    published = threading.Event()

    def record(event: dict) -> None:
        if event["type"] == "terminal":
            events.append(event)
            published.set()
    hub.publish_to.append(record)
    session = SimpleNamespace(on_log=None)
    terminal = Terminal({"p": SimpleNamespace(session=session)}, hub, publish_s=publish_s)
    terminal.attach("p")
    return terminal, session, events, published


def test_a_line_per_streamed_line_becomes_a_few_events_with_the_repeats_counted():
    terminal, session, events, _ = recording_terminal(publish_s=3600.0)
    try:
        session.on_log(LogLine("sent", "M114"))  # a quiet terminal: published at once
        assert [[line["text"] for line in e["lines"]] for e in events] == [["M114"]]
        for _ in range(1000):
            session.on_log(LogLine("info", "echo: cold extrusion prevented"))
        session.on_log(LogLine("info", "X:0.00 Y:0.00 Z:0.00 E:0.00 Count X:0 Y:0 Z:0"))
        assert len(events) == 1  # the rest waits for the timer (an hour here)
        terminal.flush()
        assert len(events) == 2
        batch = events[1]["lines"]
        assert [(e["direction"], e["text"][:6], e["repeat"]) for e in batch] == [
            ("received", "echo: ", 1000), ("received", "X:0.00", 1)]
        assert "time" not in batch[0] and events[1]["printer"] == "p"
        # pollers see the same ring: the repeated line holds one place, with its count
        ring = terminal.lines("p")
        assert [e["repeat"] for e in ring] == [1, 1000, 1]
        assert terminal.lines("p", after=ring[1]["seq"] - 1) == ring[1:]
        terminal.flush()
        assert len(events) == 2  # nothing new: no empty event
        session.on_log(LogLine("info", "echo: cold extrusion prevented"))
        terminal.flush()  # a repeat after a different line is a new line again
        assert [(e["text"][:6], e["repeat"]) for e in events[2]["lines"]] == [("echo: ", 1)]
    finally:
        terminal.stop()


def test_the_held_lines_are_published_by_the_timer():
    terminal, session, events, published = recording_terminal(publish_s=0.05)
    try:
        session.on_log(LogLine("info", "first"))
        published.clear()
        session.on_log(LogLine("info", "second"))  # within publish_s of the first: held
        assert published.wait(10), "the held line was never published"
        assert [[line["text"] for line in e["lines"]] for e in events] == [["first"], ["second"]]
    finally:
        terminal.stop()


def test_a_stopped_terminal_publishes_nothing_more():
    terminal, session, events, _ = recording_terminal(publish_s=3600.0)
    session.on_log(LogLine("info", "first"))
    session.on_log(LogLine("info", "held"))
    terminal.stop()
    assert terminal._timer is None
    session.on_log(LogLine("info", "after the stop"))
    assert [[line["text"] for line in e["lines"]] for e in events] == [["first"]]
    assert [e["text"] for e in terminal.lines("p")] == ["first", "held", "after the stop"]
