"""The free-standing parsers against lines as Marlin 2.x, Marlin 1.x and the UM2 firmware print them."""
from __future__ import annotations

import pytest

from drivers.marlin_parse import (checksum, clean_command, command_code, escape_for_um2,
                                  format_line, hotend_and_bed, is_busy, is_start, is_wait,
                                  parse_capability, parse_error, parse_firmware_info, parse_m73,
                                  parse_ok, parse_progress_comment, parse_resend,
                                  parse_temperatures)


def test_checksum_matches_the_line_every_host_sends_first():
    # OctoPrint, Pronterface and Cura all open with this exact line
    assert format_line(0, "M110 N0") == b"N0 M110 N0*125\n"
    assert checksum(b"N1 M115") == 39


@pytest.mark.parametrize("raw, command", [
    ("G1 X10 Y20 ; move", "G1 X10 Y20"),
    ("   ", ""),
    ("; just a comment", ""),
    (";LAYER:3", ""),
    ("N123 G1 X5*97", "G1 X5"),  # numbered by another host
    ("M117 Hello   ", "M117 Hello"),
    ("\tG28\r", "G28"),
])
def test_clean_command(raw, command):
    assert clean_command(raw) == command


def test_um2_escape_only_touches_display_text():
    assert escape_for_um2("M117 Now printing NYLON*") == "M117 now printing nYLOn"
    assert escape_for_um2("M117 Left: 5 min") == "M117 Left  5 min"
    assert escape_for_um2("G1 X1 Y2") == "G1 X1 Y2"


@pytest.mark.parametrize("command, code", [("G1 X1", "G1"), ("g01 x1", "G1"), ("M109 S200", "M109"),
                                           ("G29.1", "G29"), ("T0", "T0"), ("", "")])
def test_command_code(command, code):
    assert command_code(command) == code


def test_m73_and_progress_comments():
    assert parse_m73("M73 P42 R17") == (42.0, 17.0)
    assert parse_m73("M73 P7") == (7.0, None)
    assert parse_progress_comment(";LAYER:12") == ("LAYER", 12.0)
    assert parse_progress_comment(";TIME:6666") == ("TIME", 6666.0)
    assert parse_progress_comment("; LAYER_COUNT: 80") == ("LAYER_COUNT", 80.0)
    assert parse_progress_comment(";FLAVOR:Marlin") is None


@pytest.mark.parametrize("line, expected", [
    # Marlin 2 M105 answer
    ("ok T:201.23 /200.00 B:60.01 /60.00 @:64 B@:0",
     {"T": (201.23, 200.0), "B": (60.01, 60.0)}),
    # M155 auto-report: no ok, leading space
    (" T:25.00 /0.00 B:24.50 /0.00 @:0 B@:0", {"T": (25.0, 0.0), "B": (24.5, 0.0)}),
    # multi-hotend with a chamber, probe and ambient sensor
    ("ok T:20.2 /0.0 B:19.1 /0.0 T0:20.2 /0.0 T1:21.0 /0.0 @:0 B@:0 P:19.8 A:26.4",
     {"T": (20.2, 0.0), "B": (19.1, 0.0), "T0": (20.2, 0.0), "T1": (21.0, 0.0),
      "P": (19.8, None), "A": (26.4, None)}),
    # M109 wait on the UM2 firmware / Marlin 1.0: E is the extruder, W the countdown
    ("T:190.5 E:0 W:?", {"T": (190.5, None)}),
    ("T:199.8 E:0 W:4", {"T": (199.8, None)}),
    # Marlin 1.0 M190 wait
    ("T:20.6 E:0 B:42.4", {"T": (20.6, None), "B": (42.4, None)}),
    # no space before the slash, integers
    ("ok T:190 /210 B:80/50", {"T": (190.0, 210.0), "B": (80.0, 50.0)}),
    ("ok T:201 B:117", {"T": (201.0, None), "B": (117.0, None)}),
])
def test_temperature_lines(line, expected):
    assert parse_temperatures(line) == expected


@pytest.mark.parametrize("line", ["ok", "ok N12 P15 B3", "echo:busy: processing",
                                  "X:0.00 Y:0.00 Z:0.00 E:0.00 Count X:0 Y:0 Z:0", "B:60.0 /60.0"])
def test_lines_that_are_not_temperature_reports(line):
    assert parse_temperatures(line) is None


def test_hotend_and_bed_prefers_the_first_hotend():
    readings = parse_temperatures("ok T:1 /2 T0:3 /4 B:5 /6")
    assert hotend_and_bed(readings) == ((3.0, 4.0), (5.0, 6.0))
    assert hotend_and_bed(parse_temperatures("T:190.5 E:0 W:?")) == ((190.5, None), None)


def test_ok_forms():
    assert parse_ok("ok").line_number is None
    advanced = parse_ok("ok N1234 P15 B3")
    assert (advanced.line_number, advanced.planner_free, advanced.buffer_free) == (1234, 15, 3)
    with_temps = parse_ok("ok T:21.3 /0.0 B:21.0 /0.0 @:0 B@:0")
    assert with_temps.temperatures["T"] == (21.3, 0.0)
    assert parse_ok("okay") is None
    assert parse_ok("echo:ok") is None


@pytest.mark.parametrize("line, number", [("Resend: 12", 12), ("Resend:12", 12), ("rs 12", 12),
                                          ("rs N12", 12), ("resend: 7", 7)])
def test_resend_forms(line, number):
    assert parse_resend(line) == number


@pytest.mark.parametrize("line", ["Resend:", "rsvp 3", "echo:Resend 3", "ok"])
def test_not_resend(line):
    assert parse_resend(line) is None


@pytest.mark.parametrize("line, kind, last", [
    ("Error:checksum mismatch, Last Line: 12", "line", 12),
    ("Error:Line Number is not Last Line Number+1, Last Line: 11", "line", 11),
    ("Error:No Checksum with line number, Last Line: 3", "line", 3),
    ("Error:No Line Number with checksum, Last Line: 3", "line", 3),  # UM2: no resend follows
    ("Error:Thermal Runaway, system stopped! Heater_ID: 0", "fatal", None),
    ("Error:Printer halted. kill() called!", "fatal", None),
    ("Error:Printer stopped due to errors. Fix the error and use M999 to restart.", "fatal", None),
    ("Error:MAXTEMP triggered, system stopped! Heater_ID: bed", "fatal", None),
    ("Error:Heating failed, system stopped! Heater_ID: 0", "fatal", None),
    ("!! Printer halted. kill() called!", "fatal", None),
    (": Extruder switched off. MAXTEMP triggered !", "fatal", None),  # Marlin 1.0, own line
    ("Error:Unknown command", "other", None),
])
def test_error_lines(line, kind, last):
    error = parse_error(line)
    assert error is not None and error.kind == kind and error.last_line == last


def test_not_errors():
    assert parse_error("echo:Unknown command: \"G999\"") is None
    assert parse_error("ok") is None


def test_capabilities_and_firmware_info():
    assert parse_capability("Cap:AUTOREPORT_TEMP:1") == ("AUTOREPORT_TEMP", True)
    assert parse_capability("Cap:EMERGENCY_PARSER:0") == ("EMERGENCY_PARSER", False)
    assert parse_capability("Capital") is None
    info = parse_firmware_info("FIRMWARE_NAME:Marlin 2.1.2.1 (Github) SOURCE_CODE_URL:github.com/"
                               "MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:Ender-3 "
                               "EXTRUDER_COUNT:1 UUID:cede2a2f-41a2-4748-9b12-c55c62f367ff")
    assert info["FIRMWARE_NAME"] == "Marlin 2.1.2.1 (Github)"
    assert info["EXTRUDER_COUNT"] == "1" and info["MACHINE_TYPE"] == "Ender-3"
    um2 = parse_firmware_info("FIRMWARE_NAME:Marlin Ultimaker2; Sprinter/grbl mashup for gen6 "
                              "FIRMWARE_URL:http://github.com/Ultimaker PROTOCOL_VERSION:1.0")
    assert um2["FIRMWARE_NAME"] == "Marlin Ultimaker2; Sprinter/grbl mashup for gen6"


def test_signs_of_life_and_banner():
    assert is_busy("echo:busy: processing") and is_busy("echo:busy: paused for user")
    assert is_busy("busy: processing") and not is_busy("echo:processing")
    assert is_wait("wait") and not is_wait("waiting")
    assert is_start("start") and not is_start("started")
