"""The protocol state machine in the scenarios users of other hosts keep hitting.

Driven by hand (scripted replies) or against tests/marlin_model.py; no serial port, no threads.
"""
from __future__ import annotations

import pytest

from drivers.marlin import Confirmed, JobEnded, MarlinProtocol, Message, Ready, Temperatures
from marlin_model import TEMPERATURE_OK, FirmwareModel, numbered

JOB = ["; header", ";TIME:120", "G28", ";LAYER:0", "G1 X1 Y1 F3000", "", "G1 X2 Y2 ; two",
       ";LAYER:1", "G1 X3 Y3", "G1 X4 Y4", "M117 Now printing", "G1 X5 Y5", "G1 X6 Y6", "M84"]
JOB_COMMANDS = ["G28", "G1 X1 Y1 F3000", "G1 X2 Y2", "G1 X3 Y3", "G1 X4 Y4", "M117 Now printing",
                "G1 X5 Y5", "G1 X6 Y6", "M84"]


def connected(**options) -> MarlinProtocol:
    # temperature polls stay out of the way unless a test asks for them; the window rule is
    # pinned (these tests count lines under "conservative"), whatever FIRMWARE_RULES says
    proto = MarlinProtocol(**{"command_buffer": 4, "rx_buffer": 128, "poll_interval": 1e9,
                              "flow": "conservative", **options})
    proto.connect(0.0)
    sent = numbered(proto.bytes_to_send(0.0))
    proto.receive_line("ok", 0.0)
    sent += numbered(proto.bytes_to_send(0.0) or b"")
    assert sent == [(0, "M110 N0"), (1, "M115")]
    proto.receive_line("FIRMWARE_NAME:Marlin 2.1.2 (Github) EXTRUDER_COUNT:1", 0.0)
    proto.receive_line("ok", 0.0)
    assert proto.state == "idle"
    proto.events()
    return proto


def ended(proto) -> JobEnded | None:
    return next((e for e in proto.events() if isinstance(e, JobEnded)), None)


def test_handshake_reads_firmware_and_turns_on_autoreport():
    proto = MarlinProtocol()
    proto.connect(0.0)
    proto.bytes_to_send(0.0)
    proto.receive_line("ok", 0.1)
    assert numbered(proto.bytes_to_send(0.1)) == [(1, "M115")]
    for line in ["FIRMWARE_NAME:Marlin 2.1.2 (Github) EXTRUDER_COUNT:1",
                 "Cap:AUTOREPORT_TEMP:1", "Cap:EMERGENCY_PARSER:1", "ok"]:
        proto.receive_line(line, 0.1)
    ready = [e for e in proto.events() if isinstance(e, Ready)]
    assert ready[0].firmware_name == "Marlin 2.1.2 (Github)"
    assert ready[0].capabilities == {"AUTOREPORT_TEMP": True, "EMERGENCY_PARSER": True}
    assert numbered(proto.bytes_to_send(0.1)) == [(2, "M155 S2")]


def test_handshake_is_repeated_while_the_board_boots():
    proto = MarlinProtocol(timeout=5.0)
    proto.connect(0.0)
    proto.bytes_to_send(0.0)
    deadline = proto.next_deadline()
    assert deadline is not None and deadline <= 2.0
    proto.poll(deadline)
    assert numbered(proto.bytes_to_send(deadline)) == [(0, "M110 N0")]


def test_m110_goes_alone_and_nothing_follows_until_its_ok():
    """Marlin reads ahead into its queue and checks each line's N as it is read, but M110 sets
    the counter when it executes: a line read behind it is counted twice, and every later line
    is asked for again for ever (the handshake race real Marlin shows over native USB)."""
    proto = MarlinProtocol(poll_interval=1e9, flow="conservative")
    proto.connect(0.0)
    proto.send_command("M105")
    assert numbered(proto.bytes_to_send(0.0)) == [(0, "M110 N0")]
    assert proto.bytes_to_send(0.5) is None  # however long the ok takes
    proto.receive_line("ok", 0.6)
    assert numbered(proto.bytes_to_send(0.6)) == [(1, "M115"), (2, "M105")]


def test_an_ok_left_from_an_earlier_session_makes_the_handshake_start_again():
    # reopened while the firmware still ran a dwell: its ok was taken for M110's, so M115 may
    # have been read before M110 ran (and set the count back): M115's answer proves nothing
    proto = MarlinProtocol(poll_interval=1e9, flow="conservative")
    proto.connect(0.0)
    assert numbered(proto.bytes_to_send(0.0)) == [(0, "M110 N0")]
    proto.receive_line("ok", 0.1)  # the dwell's
    assert numbered(proto.bytes_to_send(0.1)) == [(1, "M115")]
    proto.receive_line("ok", 0.1)  # M110's, before M115's answer: not M115's
    assert proto.state == "connecting" and proto.bytes_to_send(0.1) is None
    proto.receive_line("FIRMWARE_NAME:Marlin bugfix-2.1.x EXTRUDER_COUNT:1", 0.2)
    proto.receive_line("ok", 0.2)
    assert proto.state == "connecting"
    assert numbered(proto.bytes_to_send(0.2)) == [(0, "M110 N0")]  # hello again
    proto.receive_line("ok", 0.3)
    assert numbered(proto.bytes_to_send(0.3)) == [(1, "M115")]
    proto.receive_line("FIRMWARE_NAME:Marlin bugfix-2.1.x EXTRUDER_COUNT:1", 0.3)
    proto.receive_line("ok", 0.3)
    assert proto.state == "idle"
    assert [e.firmware_name for e in proto.events() if isinstance(e, Ready)] == [
        "Marlin bugfix-2.1.x"]


def test_the_handshake_survives_a_firmware_that_reads_ahead_before_m110_runs():
    proto = MarlinProtocol(poll_interval=1e9, flow="conservative")
    firmware = FirmwareModel()
    firmware.last_n = 57  # what a previous session left
    proto.connect(0.0)
    for _ in range(10):  # every byte read and parsed before anything executes: the race
        data = proto.bytes_to_send(0.0)
        if data:
            firmware.write(data)
        firmware.deliver(len(firmware.wire))
        while firmware.parse():
            pass
        while firmware.execute():
            pass
        while firmware.replies:
            proto.receive_line(firmware.replies.popleft(), 0.0)
    assert proto.state == "idle"
    proto.start_job(JOB)
    firmware.run_until_idle(proto, 1.0)
    assert not any(r.startswith("Resend") for r in firmware.executed)
    assert firmware.job_commands() == JOB_COMMANDS


def test_a_job_arrives_exactly_once_in_order_with_comments_stripped():
    proto, firmware = connected(), FirmwareModel()
    firmware.last_n = 1
    proto.start_job(JOB)
    firmware.run_until_idle(proto, 1.0)
    assert firmware.job_commands() == JOB_COMMANDS
    assert not firmware.rx_overflow


def test_progress_comments_travel_with_the_next_command():
    proto, firmware = connected(), FirmwareModel()
    firmware.last_n = 1
    proto.start_job(JOB)
    events = []
    now = 1.0
    while proto.job_active:
        now = firmware.run_until_idle(proto, now, limit=10)
        events += proto.events()
    confirmed = [e.line for e in events if isinstance(e, Confirmed) and e.line.origin == "job"]
    by_command = {line.command: line for line in confirmed}
    assert by_command["G28"].markers == (("TIME", 120.0),)
    assert by_command["G1 X1 Y1 F3000"].markers == (("LAYER", 0.0),)
    assert by_command["G1 X3 Y3"].markers == (("LAYER", 1.0),)
    assert by_command["G1 X3 Y3"].source_index == 9
    end = [e for e in events if isinstance(e, JobEnded)]
    assert end == [JobEnded("done", "", len(JOB), 0)]


@pytest.mark.parametrize("buffer", [1, 4, 8])
def test_window_fills_the_command_buffer_and_never_more(buffer):
    proto, firmware = connected(command_buffer=buffer), FirmwareModel(bufsize=buffer)
    firmware.last_n = 1
    proto.start_job(f"G1 X{i}" for i in range(50))
    data = proto.bytes_to_send(1.0)
    assert len(numbered(data)) == buffer  # more than one in flight, unless asked for one
    firmware.write(data)
    most = 0
    for _ in range(500):
        firmware.deliver(len(firmware.wire))
        firmware.parse()
        firmware.execute()
        while firmware.replies:
            proto.receive_line(firmware.replies.popleft(), 1.0)
        data = proto.bytes_to_send(1.0)
        if data:
            firmware.write(data)
        most = max(most, proto.in_flight)
    assert most == buffer
    assert firmware.job_commands() == [f"G1 X{i}" for i in range(50)]


def test_receive_buffer_bytes_limit_the_window():
    proto = connected(command_buffer=16, rx_buffer=64)
    proto.start_job(["G1 X100.000 Y100.000 E1.23456"] * 10)
    sent = numbered(proto.bytes_to_send(1.0))
    assert sum(len(f"N{n} {c}*000\n") for n, c in sent) <= 64 + 4 * len(sent)
    assert proto.window.bytes < 64 and len(sent) < 16


@pytest.mark.parametrize("request_line", ["Resend: 4", "Resend:4", "rs 4", "rs N4"])
def test_resend_rewinds_to_the_requested_line(request_line):
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [2, 3, 4, 5]
    proto.receive_line("ok", 1.0)  # line 2 done
    proto.receive_line("Error:checksum mismatch, Last Line: 3", 1.0)
    proto.receive_line(request_line, 1.0)
    proto.receive_line("ok", 1.0)
    # 3 is still in the firmware's queue; 4 and 5 go again, then 6 is new
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [4, 5, 6]


def test_the_echoes_of_one_fault_are_not_new_requests():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2 3 4 5
    for line in ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [2, 3, 4, 5]
    # the old copies of 3 and 4 arrive after the fault and repeat its request
    for _ in range(2):
        for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok"]:
            proto.receive_line(line, 1.0)
    assert proto.bytes_to_send(1.0) is None
    assert proto.stats.echoes_ignored == 2
    for _ in range(4):
        proto.receive_line("ok", 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [6, 7, 8, 9]


def test_a_second_fault_on_the_resent_line_is_honoured():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)
    for line in ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 1.0)
    proto.bytes_to_send(1.0)
    # the echo budget is 3 (old 3, 4, 5) but the firmware keeps asking: honoured in the end
    for _ in range(4):
        for line in ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]:
            proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))][:1] == [2]


def test_late_duplicates_and_impossible_requests_are_ignored():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2..5
    for line in ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [2, 3, 4, 5]
    proto.receive_line("ok", 1.0)
    proto.receive_line("ok", 1.0)  # 2 and 3 confirmed
    proto.receive_line("Resend: 2", 1.0)  # a late duplicate of the served request
    proto.receive_line("ok", 1.0)
    proto.receive_line("Resend: 999", 1.0)  # garbled
    proto.receive_line("ok", 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [6, 7]
    assert proto.stats.stale_ignored == 1


def test_a_request_for_a_line_whose_ok_was_misattributed_is_served():
    # N2's "N" was corrupted: Marlin ran it as an unknown command and said ok, which the
    # host took for line 2; line 3 then meets "Resend: 2"
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2..5
    proto.receive_line('echo:Unknown command: "#2 G1 X0*99"', 1.0)
    proto.receive_line("ok", 1.0)
    for _ in range(2):  # lines 3 and 4 each meet the same request
        for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2",
                     "ok"]:
            proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [2, 3, 4, 5]


def test_a_spurious_request_for_a_line_just_acknowledged_is_ignored():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2..5
    for line in ["ok", "Resend: 2", "ok"]:  # the simulator's spurious_resend fault
        proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [6]


def test_a_firmware_that_forgot_its_line_numbers_stops_the_job():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)
    for _ in range(4):
        proto.receive_line("ok", 1.0)
    for _ in range(3):
        proto.receive_line("Error:Line Number is not Last Line Number+1, Last Line: 0", 1.0)
        proto.receive_line("Resend: 1", 1.0)
        proto.receive_line("ok", 1.0)
    end = ended(proto)
    assert end.state == "reset" and "line 1" in end.reason
    assert proto.bytes_to_send(1.0) is None


def test_resend_without_ok_from_older_firmware():
    proto = connected(resend_sends_ok=False)
    proto.start_job(f"G1 X{i}" for i in range(6))
    proto.bytes_to_send(1.0)  # 2..5
    proto.receive_line("Resend: 3", 1.0)  # no ok follows
    proto.receive_line("ok", 1.0)  # this one is line 2's
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [3, 4, 5, 6]


def test_a_lost_ok_is_recovered_by_a_numbered_probe_without_sending_any_line_twice():
    proto = connected(timeout=5.0)
    proto.start_job(f"G1 X{i}" for i in range(4))
    sent = numbered(proto.bytes_to_send(1.0))  # 2..5
    for _ in range(3):
        proto.receive_line("ok", 1.1)  # the fourth ok is lost
    assert proto.bytes_to_send(1.11) is None
    # oks came at once, so one long overdue is asked for well before the 5 s timeout
    deadline = proto.next_deadline()
    assert 1.1 < deadline < 2.0
    proto.poll(deadline)
    probe = numbered(proto.bytes_to_send(deadline))
    assert probe == [(6, "M105")]
    proto.receive_line(TEMPERATURE_OK, 2.2)
    fence = numbered(proto.bytes_to_send(2.2))  # the job closes with an M105 of its own
    assert fence == [(7, "M105")] and proto.job_active
    proto.receive_line(TEMPERATURE_OK, 2.3)
    assert ended(proto) == JobEnded("done", "", 4, 0)
    assert sorted(n for n, _ in sent + probe + fence) == [2, 3, 4, 5, 6, 7]


def test_a_lost_answer_to_the_fence_still_ends_the_job_done():
    # each probe's answer used to be taken for the M105 before it, so one M105 always looked
    # owed and the job never ended (seen in full-suite prints with lost oks)
    proto = connected(timeout=5.0)
    proto.start_job(["G1 X1"])
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "G1 X1")]
    proto.receive_line("ok", 1.1)
    assert numbered(proto.bytes_to_send(1.1)) == [(3, "M105")]  # the fence; its answer is lost
    proto.poll(proto.next_deadline())
    again = numbered(proto.bytes_to_send(6.2))
    assert again == [(4, "M105")] and proto.job_active  # fenced again, not probed for ever
    proto.receive_line(TEMPERATURE_OK, 6.3)
    assert ended(proto) == JobEnded("done", "", 1, 0)
    assert proto.next_deadline() is None or proto.next_deadline() > 1e8  # nothing owed


def test_a_plain_ok_is_never_taken_for_the_fences_answer():
    # after a recount ran the host one line ahead, the last line's ok came with only the
    # fence in flight, and the job was reported done with that line still queued
    proto = connected(timeout=5.0)
    proto.start_job(["G1 X1"])
    proto.bytes_to_send(1.0)
    proto.receive_line("ok", 1.1)
    assert numbered(proto.bytes_to_send(1.1)) == [(3, "M105")]
    proto.receive_line("ok", 1.2)  # some line's, not the M105's
    assert proto.job_active and ended(proto) is None
    proto.receive_line(TEMPERATURE_OK, 1.3)
    assert ended(proto) == JobEnded("done", "", 1, 0)


def test_an_idle_printer_is_not_probed_for_ever_after_a_lost_temperature_answer():
    proto = connected(timeout=5.0, poll_interval=2.0)
    proto.poll(3.0)
    assert numbered(proto.bytes_to_send(3.0)) == [(2, "M105")]  # its answer is lost
    proto.poll(8.1)  # a full timeout: the poll is settled, nothing else is owed
    assert proto.bytes_to_send(8.1) is None
    assert proto.state == "idle" and not proto.in_flight
    assert proto.stats.probes == 0
    proto.poll(8.2)  # temperatures are still polled, the next one now due
    assert numbered(proto.bytes_to_send(8.2)) == [(3, "M105")]
    proto.receive_line(TEMPERATURE_OK, 8.3)
    assert not proto.in_flight and proto.stats.probes == 0


def test_a_late_temperature_answer_is_not_taken_for_a_lines_ok():
    proto = connected(timeout=5.0, poll_interval=2.0)
    proto.poll(3.0)
    proto.bytes_to_send(3.0)
    proto.poll(8.1)  # the poll settled unanswered
    proto.start_job(["G1 X1"])
    assert numbered(proto.bytes_to_send(8.2)) == [(3, "G1 X1")]
    proto.receive_line(TEMPERATURE_OK, 8.3)  # the old poll's answer, very late
    assert proto.in_flight == 1 and proto.job_active
    proto.receive_line("ok", 8.4)
    assert numbered(proto.bytes_to_send(8.4)) == [(4, "M105")]  # the fence


def test_a_settled_m105_that_never_arrived_is_served_from_the_ring():
    proto = connected(timeout=5.0, poll_interval=2.0)
    proto.poll(3.0)
    proto.bytes_to_send(3.0)  # N2 M105 is lost on the wire
    proto.poll(8.1)
    proto.start_job(["G1 X1"])
    assert numbered(proto.bytes_to_send(8.2)) == [(3, "G1 X1")]
    for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 8.3)
    assert numbered(proto.bytes_to_send(8.3)) == [(2, "M105"), (3, "G1 X1")]


def test_a_queued_poll_becomes_the_probe_when_the_window_is_full_of_lost_oks():
    # a poll waits for room in the window like a job line; with the ok that would free it
    # lost it waited for ever, and the stall took it for the probe it asked for
    proto = connected(timeout=5.0, command_buffer=1, poll_interval=0.5)
    proto.start_job(["G1 X1", "G1 X2"])
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "G1 X1")]  # its ok is lost
    proto.poll(1.6)  # a poll is queued, and the window (1 line) has no room for it
    assert proto.bytes_to_send(1.6) is None
    proto.poll(6.1)
    assert numbered(proto.bytes_to_send(6.1)) == [(3, "M105")]
    proto.receive_line(TEMPERATURE_OK, 6.2)
    assert numbered(proto.bytes_to_send(6.2)) == [(4, "G1 X2")]


def test_a_second_probe_goes_out_when_lost_oks_fill_the_window_and_a_probe_is_lost():
    proto = connected(timeout=5.0)
    proto.start_job([f"G1 X{i}0.00 Y{i}0.00 E{i}" for i in range(6)])  # 27 B on the wire
    sent = numbered(proto.bytes_to_send(1.0))
    # the window is full (4 x 27 B and a probe's reserve), and every ok for these is lost
    assert len(sent) == 4
    proto.poll(6.0)
    first = numbered(proto.bytes_to_send(6.0))
    assert [c for _, c in first] == ["M105"]  # its answer is lost too
    proto.poll(11.0)  # the first probe had a full timeout: read, so there is room again
    second = numbered(proto.bytes_to_send(11.0))
    assert [c for _, c in second] == ["M105"] and second[0][0] == first[0][0] + 1
    proto.receive_line(TEMPERATURE_OK, 11.1)  # taken for the first probe: all four done
    assert proto.state == "printing" and proto.numbers.confirmed == first[0][0]
    proto.receive_line("ok", 11.2)  # never mind the pairing: the job goes on
    assert numbered(proto.bytes_to_send(11.2))


def test_an_early_probe_is_not_a_timeout():
    proto = connected(timeout=5.0, max_probes=1)
    proto.start_job(f"G1 X{i}" for i in range(8))
    proto.bytes_to_send(1.0)
    proto.receive_line("ok", 1.01)
    proto.bytes_to_send(1.01)
    early = proto.next_deadline()
    proto.poll(early)
    assert numbered(proto.bytes_to_send(early))[-1][1] == "M105"
    assert proto.state == "printing" and proto.next_deadline() == pytest.approx(6.01)
    proto.poll(6.01)  # only the real timeout counts against the printer
    assert proto.state == "disconnected"


def test_a_lost_line_is_found_by_the_probe():
    proto = connected(timeout=5.0)
    proto.start_job(["G1 X1"])
    proto.bytes_to_send(1.0)  # N2 never arrives
    proto.poll(6.0)
    assert numbered(proto.bytes_to_send(6.0)) == [(3, "M105")]
    for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 6.1)
    assert numbered(proto.bytes_to_send(6.1)) == [(2, "G1 X1"), (3, "M105")]


@pytest.mark.parametrize("command", ["G28", "G29", "M109 S200", "M190 S60", "M400"])
def test_long_commands_do_not_time_out(command):
    proto = connected(timeout=5.0, long_timeout=600.0)
    proto.start_job([command])
    proto.bytes_to_send(1.0)
    proto.poll(300.0)
    assert proto.bytes_to_send(300.0) is None and proto.job_active
    proto.poll(601.0)  # ten minutes of silence is too long even for these
    assert numbered(proto.bytes_to_send(601.0)) == [(3, "M105")]


def test_a_filament_change_waits_for_the_user_forever():
    proto = connected(timeout=5.0, long_timeout=60.0)
    proto.start_job(["M600"])
    proto.bytes_to_send(1.0)
    proto.poll(10_000.0)
    assert proto.job_active and proto.stats.probes == 0


def test_busy_keepalives_are_signs_of_life():
    proto = connected(timeout=5.0)
    proto.start_job(["G1 X1 F60"])
    proto.bytes_to_send(0.0)
    for t in range(2, 30, 2):
        proto.receive_line("echo:busy: processing", float(t))
        proto.poll(float(t) + 0.5)
    assert proto.stats.probes == 0 and proto.job_active


def test_wait_with_lines_in_flight_probes_at_once():
    proto = connected()
    proto.start_job(["G1 X1"])
    proto.bytes_to_send(1.0)
    proto.receive_line("wait", 1.5)
    assert numbered(proto.bytes_to_send(1.5)) == [(3, "M105")]


def test_silence_ends_the_job_as_connection_lost():
    proto = connected(timeout=1.0, max_probes=3)
    proto.start_job(["G1 X1"])
    proto.bytes_to_send(0.0)
    now = 0.0
    for _ in range(10):
        now = proto.next_deadline()
        if now is None:
            break
        proto.poll(now)
        proto.bytes_to_send(now)
    end = ended(proto)
    assert end.state == "connection_lost" and "stopped answering" in end.reason
    assert proto.state == "disconnected"


@pytest.mark.parametrize("line", ["Error:Thermal Runaway, system stopped! Heater_ID: 0",
                                  "Error:Printer halted. kill() called!",
                                  "Error:MINTEMP triggered, system stopped! Heater_ID: 0"])
def test_fatal_errors_stop_the_job_at_once(line):
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(20))
    proto.bytes_to_send(1.0)
    proto.receive_line("ok", 1.0)
    proto.receive_line(line, 1.0)
    end = ended(proto)
    assert end.state == "printer_error" and line.split(":", 1)[1] in end.reason
    assert end.last_confirmed_line == 1
    proto.receive_line("ok", 1.1)
    assert proto.bytes_to_send(1.1) is None and proto.state == "halted"


def test_a_reset_mid_job_stops_and_never_carries_on():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(20))
    proto.bytes_to_send(1.0)
    proto.receive_line("ok", 1.0)
    proto.receive_line("start", 1.1)
    end = ended(proto)
    assert end.state == "reset" and "restarted" in end.reason
    # it greets the rebooted firmware again, and sends no job line
    assert numbered(proto.bytes_to_send(1.2)) == [(0, "M110 N0")]


def test_emergency_stop_goes_out_ahead_of_everything():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(20))
    proto.bytes_to_send(1.0)  # window full
    proto.emergency_stop()
    assert proto.bytes_to_send(1.0) == b"M112\n"
    assert ended(proto).state == "cancelled"


def test_cancel_stops_the_job_then_heaters_and_motors_off():
    proto, firmware = connected(), FirmwareModel()
    firmware.last_n = 1
    proto.start_job(f"G1 X{i}" for i in range(100))
    firmware.run_until_idle(proto, 1.0, limit=6)
    proto.cancel()
    firmware.run_until_idle(proto, 2.0)
    executed = firmware.job_commands()
    assert executed[-3:] == ["M104 S0", "M140 S0", "M84"]
    moves = executed[:-3]
    assert moves == [f"G1 X{i}" for i in range(len(moves))] and len(moves) < 20
    end = [e for e in proto.events() if isinstance(e, JobEnded)][0]
    assert end.state == "cancelled" and end.last_confirmed_line == len(moves)


def test_cancel_with_the_emergency_parser_counts_the_ok_m108_earns_in_the_queue():
    # Marlin 2 with EMERGENCY_PARSER acts on M108 as it arrives, and its queue then runs it
    # as a no-op with an ok: taken for a line's, the job would end before M84 was done
    proto = connected()
    proto.capabilities["EMERGENCY_PARSER"] = True
    proto.start_job(["M109 S200", "G1 X1"])
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "M109 S200"), (3, "G1 X1")]
    proto.cancel()
    out = proto.bytes_to_send(1.1)
    assert out.startswith(b"M108\n")  # ahead of everything, un-numbered
    sent = numbered(out)
    # oks for M109 (its wait broken), M108 (from the queue), G1 X1 and the three safety lines
    for k in range(5):
        proto.receive_line("ok", 1.2 + k / 10)
        sent += numbered(proto.bytes_to_send(1.2 + k / 10) or b"")
    assert [s.command for s in proto.window] == ["M84"], "five oks, and M84's is still owed"
    proto.receive_line("ok", 1.7)
    sent += numbered(proto.bytes_to_send(1.7))
    assert [c for _, c in sent] == ["M104 S0", "M140 S0", "M84", "M105"]  # then the fence
    proto.receive_line(TEMPERATURE_OK, 2.0)
    end = ended(proto)
    assert end is not None and end.state == "cancelled"


def test_pause_holds_job_lines_but_not_commands():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.pause()
    proto.send_command("M105")
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "M105")]
    proto.receive_line(TEMPERATURE_OK, 1.1)
    assert proto.bytes_to_send(1.1) is None
    proto.resume()
    assert [c for _, c in numbered(proto.bytes_to_send(1.2))] == ["G1 X0", "G1 X1", "G1 X2",
                                                                  "G1 X3"]


def test_um2_firmware_gets_display_text_it_cannot_misread():
    proto = connected(firmware="um2")
    proto.start_job(["M117 Now printing NYLON"])
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "M117 now printing nYLOn")]


def test_advanced_ok_teaches_the_real_buffer_size():
    proto, firmware = connected(command_buffer=2), FirmwareModel(bufsize=8, advanced_ok=True)
    firmware.last_n = 1
    proto.start_job(f"G1 X{i}" for i in range(40))
    firmware.run_until_idle(proto, 1.0)
    assert proto.window.command_buffer == 8
    assert firmware.job_commands() == [f"G1 X{i}" for i in range(40)]


def test_temperatures_are_polled_only_without_auto_report():
    proto = connected(poll_interval=2.0)
    assert proto.next_deadline() is not None
    proto.poll(proto.next_deadline())
    assert numbered(proto.bytes_to_send(3.0)) == [(2, "M105")]
    proto.receive_line(TEMPERATURE_OK, 3.1)
    temps = [e for e in proto.events() if isinstance(e, Temperatures)]
    assert temps[0].readings["T"] == (20.0, 0.0)
    # with auto-report on, reports keep polling away
    proto.capabilities["AUTOREPORT_TEMP"] = True
    proto.liveness.autoreport = True
    for t in range(4, 20, 2):
        proto.receive_line(" T:20.00 /0.00 B:20.00 /0.00 @:0 B@:0", float(t))
        proto.poll(float(t) + 0.1)
    assert proto.bytes_to_send(20.0) is None


def test_um2_no_line_number_error_is_recovered_by_the_next_line():
    proto = connected(firmware="um2")
    proto.start_job(["G1 X1", "G1 X2"])
    proto.bytes_to_send(1.0)  # 2, 3
    proto.receive_line("Error:No Line Number with checksum, Last Line: 1", 1.0)  # nothing else
    for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2", "ok"]:
        proto.receive_line(line, 1.0)
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "G1 X1"), (3, "G1 X2")]
    assert any(isinstance(e, Message) and e.level == "warning" for e in proto.events())


def test_the_ok_of_an_unknown_fragment_is_not_taken_for_a_line():
    # a flush cut N3 after "N3 G1 X1*": the rest ("98") ran as an unknown command with an ok
    # of its own, which is no line's; line 2 is still in flight
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2..5
    proto.receive_line('echo:Unknown command: "98"', 1.0)
    proto.receive_line("ok", 1.0)
    assert [sent.number for sent in proto.window] == [2, 3, 4, 5]
    proto.receive_line("ok", 1.0)
    assert [sent.number for sent in proto.window] == [3, 4, 5]


def test_an_unknown_command_of_the_job_keeps_its_ok():
    proto = connected()
    proto.start_job(["M9876", "G1 X1"])
    proto.bytes_to_send(1.0)
    proto.receive_line('echo:Unknown command: "M9876"', 1.0)
    proto.receive_line("ok", 1.0)
    assert [sent.command for sent in proto.window] == ["G1 X1"]


def test_a_request_printed_twice_is_served_once():
    proto = connected()
    proto.start_job(f"G1 X{i}" for i in range(10))
    proto.bytes_to_send(1.0)  # 2..5
    for line in ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "Resend: 2", "ok"]:
        proto.receive_line(line, 1.0)
    assert [n for n, _ in numbered(proto.bytes_to_send(1.0))] == [2, 3, 4, 5]
    assert proto.bytes_to_send(1.0) is None
    assert proto.stats.resends_honoured == 1 and proto.stats.echoes_ignored == 1


def test_a_probe_held_back_by_old_copies_goes_out_when_nothing_is_in_flight():
    # every line in flight was dropped by a request and their copies filled the ghost
    # budget: with nothing left in flight the probe at the cursor must still go
    proto = connected(command_buffer=4, rx_buffer=64, timeout=5.0)
    proto.start_job(f"G1 X{i}.123 Y{i}.456 E0.{i}" for i in range(10))
    first = numbered(proto.bytes_to_send(1.0))
    proto.poll(6.0)  # timeout: a probe joins the window
    probe = numbered(proto.bytes_to_send(6.0))
    assert probe[-1][1] == "M105"
    for line in ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2",
                 "ok"]:
        proto.receive_line(line, 6.1)
    again = numbered(proto.bytes_to_send(6.1))
    assert again and again[0] == first[0]
    assert proto.next_deadline() is not None  # never a window that waits with no clock


def test_a_line_the_firmware_will_never_answer_does_not_wedge_a_full_window():
    # a repeated stale request is served; the firmware already had line 2 and drops the copy
    # without an ok; after the timeout the held-back lines go past the command limit, then the probe
    proto = connected(command_buffer=1, timeout=5.0)
    proto.start_job(f"G1 X{i}" for i in range(5))
    assert numbered(proto.bytes_to_send(1.0)) == [(2, "G1 X0")]
    proto.receive_line("ok", 1.0)
    assert numbered(proto.bytes_to_send(1.0)) == [(3, "G1 X1")]
    proto.receive_line("ok", 1.1)
    assert numbered(proto.bytes_to_send(1.1)) == [(4, "G1 X2")]
    for _ in range(2):
        proto.receive_line("Error:Line Number is not Last Line Number+1, Last Line: 1", 1.2)
        proto.receive_line("Resend: 2", 1.2)
        proto.receive_line("ok", 1.2)
    assert numbered(proto.bytes_to_send(1.2)) == [(2, "G1 X0")]
    assert proto.bytes_to_send(1.3) is None
    proto.poll(6.3)  # the full timeout after the last reply
    after = numbered(proto.bytes_to_send(6.3))
    assert after == [(3, "G1 X1"), (4, "G1 X2"), (5, "M105")]
    assert proto.stats.stall_lines == 2


def um2_printing(moves: int, seconds_each: float, command_buffer: int = 8) -> MarlinProtocol:
    """A UM2 protocol with a job of `moves` long moves of `seconds_each` at F600 (10 mm/s)."""
    proto = connected(firmware="um2", command_buffer=command_buffer, rx_buffer=128,
                      timeout=5.0)
    length = 10.0 * seconds_each
    proto.start_job(["G1 F600"] + [f"G1 X{length * ((i + 1) % 2):.0f}" for i in range(moves)])
    return proto


def test_um2_silence_while_its_planner_runs_long_moves_is_not_a_lost_connection():
    # the UM2 acknowledges moves as it plans them: 16 planned at once, then each next ok
    # waits for a 40 s move to finish, with no keepalive and no probe read meanwhile
    proto = um2_printing(30, 40.0)
    now = 1.0
    for _ in range(17):  # G1 F600 and 16 moves into the planner
        proto.bytes_to_send(now)
        proto.receive_line("ok", now)
    proto.bytes_to_send(now)
    for _ in range(3):  # each further ok after one move's 40 s
        # an overdue ok may be asked for early (the M105 waits in the receive buffer) ...
        early = proto.next_deadline()
        if early < now + 39.0:
            proto.poll(early)
            proto.bytes_to_send(early)
        # ... but the printer is not given up on while its moves may still be running
        assert proto.next_deadline() > now + 40.0
        proto.poll(now + 39.0)
        assert not any(isinstance(e, (Message, JobEnded)) for e in proto.events())
        assert proto.stats.probes - proto.stats.early_probes == 0
        now += 40.0
        proto.receive_line("ok", now)
        proto.bytes_to_send(now)
    assert proto.state == "printing" and proto.job_active
    assert proto.stats.early_probes <= 3


def test_um2_that_really_went_silent_is_still_found_lost():
    proto = um2_printing(30, 40.0)
    now = 1.0
    for _ in range(17):
        proto.bytes_to_send(now)
        proto.receive_line("ok", now)
    proto.bytes_to_send(now)
    gave_up = None
    for _ in range(10):
        deadline = proto.next_deadline()
        if deadline is None:
            break
        gave_up = deadline
        proto.poll(deadline)
        proto.bytes_to_send(deadline)
    end = ended(proto)
    assert end is not None and end.state == "connection_lost"
    # each wait is the timeout plus the planner's 16 moves and the lines in flight, no more
    assert 1.0 + 4 * 16 * 40.0 < gave_up < 1.0 + 4 * (25 * 40.0 + 5.0)


def test_marlin2_silence_counts_from_the_timeout_alone():
    # Marlin 2 says busy: when it is; a silence of 5 s is suspect whatever the moves
    proto = connected(timeout=5.0)
    proto.start_job([f"G1 X{400 * (i % 2)} F600" for i in range(10)])
    proto.bytes_to_send(1.0)
    assert proto.next_deadline() <= 6.0


@pytest.mark.parametrize("length", [96, 130])  # past Marlin's MAX_CMD_SIZE; past the RX ring
def test_a_line_no_firmware_can_take_stops_the_job_there_instead_of_hanging(length):
    proto, firmware = connected(), FirmwareModel()
    firmware.last_n = 1
    too_long = "M117 " + "x" * (length - 5)
    proto.start_job(["G28", "G1 X1 Y1", too_long, "G1 X2 Y2"])
    firmware.run_until_idle(proto, 1.0)
    end = ended(proto)
    assert end is not None and end.state == "cancelled"
    assert "line 3 of the job" in end.reason
    assert firmware.job_commands()[:2] == ["G28", "G1 X1 Y1"]
    assert too_long not in firmware.job_commands() and "G1 X2 Y2" not in firmware.job_commands()
    assert not firmware.rx_overflow


def test_a_lost_ok_after_a_long_command_is_probed_once_the_keepalives_stop():
    # Marlin 2 says busy every 2 s while any command blocks: with M400's ok lost, silence
    # from a firmware that said busy before ends the wait long before long_timeout
    proto = connected()
    proto.start_job(["M400", "G1 X1"])
    proto.bytes_to_send(1.0)
    assert proto.next_deadline() >= 1.0 + proto.liveness.long_timeout  # never said busy yet
    proto.receive_line("echo:busy: processing", 3.0)
    deadline = proto.next_deadline()
    assert 3.0 + 6.0 <= deadline <= 3.0 + 6.0 + proto.liveness.timeout
    proto.poll(deadline)
    assert [c for _, c in numbered(proto.bytes_to_send(deadline))] == ["M105"]
    proto.receive_line(TEMPERATURE_OK, deadline + 0.1)  # the probe proves both lines done
    proto.bytes_to_send(deadline + 0.1)
    proto.receive_line(TEMPERATURE_OK, deadline + 0.2)  # the closing M105's answer
    assert ended(proto).state == "done"
