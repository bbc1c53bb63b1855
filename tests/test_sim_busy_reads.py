"""Reading serial while a command blocks: Marlin 1.1/2.x idle() fills free queue slots, the UM2
firmware reads only from its main loop. Driven through the sans-I/O Simulator API, so every
time below is simulated and the results are exact."""
from __future__ import annotations

import pytest

from drivers.sim import Simulator
from drivers.sim.lineproto import numbered

LONG_TEXT = "x" * 48  # M117 lines of ~64 bytes: three of them overflow a 128-byte ring


def booted(printer: str, **options) -> Simulator:
    sim = Simulator(printer, boot_time=0.0, **options)
    sim.run_until(0.01)
    sim.host_read(0.01)
    return sim


def wire(*lines: str) -> bytes:
    return "".join(f"{line}\n" for line in lines).encode()


def long_lines(first: int, count: int) -> list[str]:
    return [numbered(n, f"M117 {LONG_TEXT} {n:03d}") for n in range(first, first + count)]


def ring(sim: Simulator) -> bytes:
    """The RX ring as it is now (the link moves arrived bytes into it when asked)."""
    sim.inbound.deliver(sim.now)
    return bytes(sim.inbound.ring)


def dropped(sim: Simulator) -> int:
    sim.inbound.deliver(sim.now)
    return sim.inbound.dropped


def replies(sim: Simulator, text: str) -> list[float]:
    return [t for t, direction, line in sim.transcript if direction == "<" and line == text]


def test_lines_sent_during_m109_leave_the_ring_for_free_queue_slots():
    sim = booted("marlin2")
    fw = sim.spec.firmware
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    extra = long_lines(2, fw.bufsize - 1)
    payload = wire(*extra)
    assert len(payload) > sim.inbound.capacity  # more than the ring could ever hold
    sim.host_write(payload, 1.0)
    sim.run_until(5.0)  # the hotend is far from 200 C yet
    assert sim.record.commands() == ["M109 S200"]  # still heating
    assert dropped(sim) == 0
    assert not ring(sim)  # every line went on into the command queue
    assert [a.line_number for a in sim.firmware.queue] == list(range(1, fw.bufsize + 1))
    assert replies(sim, "ok") == []  # an ok only after its command has run
    sim.run_until(200.0)
    m109 = sim.record[0]
    assert [e.line_number for e in sim.record] == list(range(1, fw.bufsize + 1))
    oks = replies(sim, "ok")
    assert len(oks) == fw.bufsize and oks[0] == pytest.approx(m109.end)
    assert all(t >= m109.end for t in oks)


def test_the_um2_firmware_reads_nothing_while_m109_blocks():
    sim = booted("ultimaker2plus")
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    payload = wire(*long_lines(2, 3))
    sim.host_write(payload, 1.0)
    sim.run_until(5.0)
    assert [a.line_number for a in sim.firmware.queue] == [1]
    assert len(ring(sim)) == sim.inbound.capacity
    assert dropped(sim) == len(payload) - sim.inbound.capacity


def test_with_the_queue_full_the_ring_still_loses_what_does_not_fit():
    sim = booted("marlin2")
    fw = sim.spec.firmware
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    queued = [numbered(n, f"M117 q{n}") for n in range(2, fw.bufsize + 1)]
    sim.host_write(wire(*queued), 1.0)
    beyond = wire(*long_lines(fw.bufsize + 1, 3))
    sim.host_write(beyond, 2.0)
    sim.run_until(5.0)
    assert len(sim.firmware.queue) == fw.bufsize
    assert len(ring(sim)) == sim.inbound.capacity
    assert dropped(sim) == len(beyond) - sim.inbound.capacity


def test_a_move_waiting_for_a_planner_slot_keeps_reading():
    """BLOCK_BUFFER_SIZE 16 holds 15 moves; the 16th G1 waits for the first to finish, and the
    lines sent meanwhile still move into the command queue."""
    sim = booted("marlin2")
    fw = sim.spec.firmware
    moves = [numbered(1, "G92 X0")] + [numbered(n, f"G1 X{10 * (n - 1)} F600")
                                        for n in range(2, 18)]  # 1 s moves
    for i, line in enumerate(moves):
        sim.host_write(wire(line), 0.1 + 0.02 * i)  # each fits the ring alone
    sent = 0.1 + 0.02 * len(moves)
    extra = long_lines(18, fw.bufsize - 1)
    sim.host_write(wire(*extra), sent)
    check = sent + 0.1
    sim.run_until(check)
    assert sim.firmware.planner.full()
    assert sim.firmware.queue[0].command == "G1 X160 F600"  # the 16th move, blocked
    assert [a.line_number for a in sim.firmware.queue] == list(range(17, 17 + fw.bufsize))
    assert dropped(sim) == 0
    first_move = sim.record[1]
    assert first_move.end > check  # the blocked move was still waiting for its slot
    sim.run_until(60.0)
    assert [e.line_number for e in sim.record] == list(range(1, 17 + fw.bufsize))
    assert replies(sim, "ok")[16] == pytest.approx(first_move.end)


def test_a_broken_line_during_m109_is_answered_at_once():
    sim = booted("marlin2")
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    good = numbered(2, "M117 hello")
    broken = good[:-1] + str((int(good[-1]) + 1) % 10)  # the checksum's last digit changed
    sim.host_write(wire(broken), 2.0)
    sim.run_until(3.0)
    said = [line for t, d, line in sim.transcript if d == "<" and t >= 2.0
            and not line.startswith((" T:", "echo:busy"))]
    assert said == ["Error:checksum mismatch, Last Line: 1", "Resend: 2", "ok"]
    sim.host_write(wire(good), 3.0)
    sim.run_until(200.0)
    assert [(e.line_number, e.command) for e in sim.record] == [(1, "M109 S200"),
                                                                (2, "M117 hello")]


@pytest.mark.parametrize("command", ["M109 S200", "G4 S5"])
def test_a_blocking_command_takes_as_long_with_lines_arriving(command):
    def run(extra: bool) -> tuple[float, float]:
        sim = booted("marlin2")
        sim.host_write(wire(numbered(1, command)), 0.1)
        if extra:
            for i in range(3):
                sim.host_write(wire(numbered(2 + i, f"M117 {i}")), 1.0 + 0.7 * i)
        sim.run_until(200.0)
        return sim.record[0].start, sim.record[0].end

    assert run(extra=True) == run(extra=False)


def test_raise3d_kills_on_an_m112_read_while_heating():
    """Marlin 1.1 without EMERGENCY_PARSER: get_serial_commands() calls kill() as it reads a
    plain M112, so the stop does not wait for the M109 to finish."""
    sim = booted("raise3d_n2")
    assert not sim.spec.firmware.emergency_parser
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    sim.host_write(b"M112\n", 3.0)
    sim.run_until(4.0)
    kills = [t for t, d, line in sim.transcript
             if d == "<" and line == "Error:Printer halted. kill() called!"]
    assert len(kills) == 1 and 3.0 < kills[0] < 3.01
    assert sim.state == "halted"
    assert sim.firmware.hotend.target == 0.0


def test_the_um2_m112_waits_for_the_m109():
    sim = booted("ultimaker2plus")
    sim.host_write(wire(numbered(1, "M109 S200")), 0.1)
    sim.host_write(b"M112\n", 3.0)
    sim.run_until(30.0)
    assert sim.state == "running"  # heating: the M112 is still in the RX ring
    sim.run_until(300.0)
    assert sim.state == "halted"
    assert sim.record.commands() == ["M109 S200", "M112"]
    assert sim.record[1].start == pytest.approx(sim.record[0].end)
