"""Firmware profiles (how each firmware talks) and printer facts (read from config/printers/*.toml).

Each protocol fact below comes from the firmware source:
- marlin2: Marlin 2.1 `src/gcode/queue.cpp` (line checks, `Resend: N` then `ok`, RX flush on error),
  `gcode.cpp` (HOST_KEEPALIVE `echo:busy: processing` every DEFAULT_KEEPALIVE_INTERVAL 2 s, M105
  says its own `ok`), `temperature.cpp` (print_heater_states ` T:%.2f /%.2f B:.. @:.. B@:..`,
  TEMP_RESIDENCY_TIME 10 / TEMP_WINDOW 1 / TEMP_HYSTERESIS 3, BUSY_WHILE_HEATING), `M115.cpp`
  (Cap: lines), Configuration_adv.h (BUFSIZE 4, BLOCK_BUFFER_SIZE 16, MAX_CMD_SIZE 96,
  EMERGENCY_PARSER, MINIMUM_PLANNER_SPEED 0.05).
- reading while a command blocks (read_while_busy): Marlin 2.1 `src/MarlinCore.cpp` idle() calls
  manage_inactivity(), whose first statement is `queue.get_available_commands()`;
  `src/gcode/queue.cpp` get_available_commands() returns only when `ring_buffer.full()`, and
  get_serial_commands() reads characters while the ring (BUFSIZE commands) is not full;
  GCodeQueue::advance() frees the slot (`ring_buffer.advance_r()`) only after
  process_next_command() has run the command and sent its ok. Every wait (planner.synchronize(),
  a full planner in buffer_line(), wait_for_hotend/bed, G4's dwell) loops on idle(), so lines
  keep moving from the RX ring into the queue while a command waits. Marlin 1.1.x
  `Marlin_main.cpp` does the same: manage_inactivity() starts with
  `if (commands_in_queue < BUFSIZE) get_available_commands();` and loop() decrements
  commands_in_queue after process_next_command(). Both kill() on an unnumbered `M112` line as
  get_serial_commands() reads it, before queueing it (kill_on_read; 1.1.x and 2.0.x without
  EMERGENCY_PARSER, 2.1 always).
- um2: Ultimaker2Marlin `Marlin_main.cpp` get_command(): `N` found anywhere (strchr), `:` ends a
  line, `Error:No Line Number with checksum, Last Line: N` with neither resend nor ok, G0-G3
  acknowledged when queued, reading only while buflen < BUFSIZE-1 and only from loop() (its
  manage_inactivity() and the G4/M109/M190 wait loops never call get_command(), so the RX ring
  fills while a command blocks, and `M112` waits its turn in the queue); FlushSerialRequestResend()
  (RX flush, `Resend: N`, ok); M105 `ok T:%.1f /%.1f B:%.1f /%.1f @:%d B@:%d`; M109 prints
  `T:%.1f E:0 W:?` each second; unknown G/M numbers are silently acknowledged; classic jerk planner.
- raise3d: the N-series motion board runs a Marlin 1.1-derived firmware (FIRMWARE_NAME:Marlin,
  115200 baud); its sources are not public, so it speaks like marlin2 with classic jerk and no
  ADVANCED_OK (an assumption, stated here and in the README).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
PRINTERS_DIR = CONFIG_DIR / "printers"


class ProfileError(ValueError):
    """An unknown printer or firmware profile, or a printer TOML the simulator cannot read."""


@dataclass(frozen=True)
class FirmwareProfile:
    name: str
    firmware_name: str  # M115 FIRMWARE_NAME line (without Cap: lines)
    banner: tuple[str, ...]
    capabilities: tuple[tuple[str, int], ...] = ()
    bufsize: int = 4  # BUFSIZE: commands the queue holds (the executing one included)
    read_below: int = 4  # the main loop reads serial only while the queue holds fewer than this
    read_while_busy: bool = True  # idle() reads serial into free queue slots while a command waits
    kill_on_read: bool = True  # an unnumbered `M112` line kills as it is read, before queueing
    max_cmd_size: int = 96
    block_buffer_size: int = 16
    resend_ok: bool = True  # `ok` after `Resend: N`
    n_anywhere: bool = False  # um2: strchr(cmd, 'N') finds a line number anywhere
    colon_ends_line: bool = False  # um2: ':' outside a comment ends the line
    ok_moves_on_receive: bool = False  # um2: G0-G3 say ok when queued, not when planned
    no_line_number_with_checksum: bool = False  # um2: `*` without N is an error, no resend/ok
    unknown_gm_silent: bool = False  # um2: unknown G/M numbers just say ok
    keepalive: bool = True
    autoreport: bool = True  # M155
    emergency_parser: bool = True  # M112 acts when its bytes arrive, even mid-command
    temp_decimals: int = 2
    wait_line_leading_space: bool = True  # Marlin 2 prints the heater states with a leading space
    residency_hotend: float = 10.0  # TEMP_RESIDENCY_TIME s
    residency_bed: float = 10.0  # TEMP_BED_RESIDENCY_TIME s (0: M190 waits for the window only)
    temp_window: float = 1.0
    classic_jerk: bool = False
    minimum_planner_speed: float = 0.05
    homing_feedrate: tuple[float, float, float] = (50.0, 50.0, 4.0)  # mm/s, HOMING_FEEDRATE_MM_M
    home_to_max: tuple[bool, bool, bool] = (False, False, False)
    advanced_ok: bool = False
    # Marlin 2 pins the next block's entry to the running block's exit; Marlin 1.0 only skips
    # the busy block in its passes, so the next entry may jump (within the jerk limit)
    busy_pins_next_entry: bool = True
    first_move_delay: float = 0.1  # Marlin 2 BLOCK_DELAY_FOR_1ST_MOVE: 3 blocks or 100 ms


_MARLIN2_CAPS = (
    ("SERIAL_XON_XOFF", 0), ("BINARY_FILE_TRANSFER", 0), ("EEPROM", 1), ("VOLUMETRIC", 1),
    ("AUTOREPORT_POS", 0), ("AUTOREPORT_TEMP", 1), ("PROGRESS", 0), ("PRINT_JOB", 1),
    ("AUTOLEVEL", 1), ("RUNOUT", 0), ("Z_PROBE", 1), ("LEVELING_DATA", 1), ("BUILD_PERCENT", 0),
    ("SOFTWARE_POWER", 0), ("TOGGLE_LIGHTS", 0), ("CASE_LIGHT_BRIGHTNESS", 0),
    ("EMERGENCY_PARSER", 1), ("HOST_ACTION_COMMANDS", 0), ("PROMPT_SUPPORT", 0), ("SDCARD", 1),
    ("REPEAT", 0), ("SD_WRITE", 1), ("AUTOREPORT_SD_STATUS", 0), ("LONG_FILENAME", 0),
    ("THERMAL_PROTECTION", 1), ("MOTION_MODES", 0), ("ARCS", 1), ("BABYSTEPPING", 0),
    ("CHAMBER_TEMPERATURE", 0), ("COOLER_TEMPERATURE", 0), ("MEATPACK", 0),
)

MARLIN2 = FirmwareProfile(
    name="marlin2",
    firmware_name=("FIRMWARE_NAME:Marlin 2.1.2.1 (Jun 20 2023 12:00:00) "
                   "SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 "
                   "MACHINE_TYPE:3D Printer EXTRUDER_COUNT:1 "
                   "UUID:cede2a2f-41a2-4748-9b12-c55c62f367ff"),
    banner=("start", "echo: External Reset", "echo:Marlin 2.1.2.1",
            "echo: Last Updated: 2023-06-20 | Author: (none, default config)",
            "echo:Compiled: Jun 20 2023", "echo: Free Memory: 2455  PlannerBufferBytes: 1232",
            "echo:V86 stored settings retrieved (628 bytes; crc 1234)",
            "echo:  G21    ; Units in mm (mm)", "echo:  M149 C ; Units in Celsius",
            "echo:; Steps per unit:", "echo: M92 X80.00 Y80.00 Z400.00 E93.00",
            "echo:; Hotend PID:", "echo:  M301 P21.73 I1.54 D76.55"),
    capabilities=_MARLIN2_CAPS,
)

UM2 = FirmwareProfile(
    name="um2",
    firmware_name=("FIRMWARE_NAME:Marlin Ultimaker2; Sprinter/grbl mashup for gen6 "
                   "FIRMWARE_URL:http://github.com/Ultimaker PROTOCOL_VERSION:1.0 "
                   "MACHINE_TYPE:Ultimaker EXTRUDER_COUNT:1"),
    banner=("start", "echo: External Reset", "echo:Marlin 1.0.0",
            "echo: Last Updated: Jan  1 2017 12:00:00 | Author: Version DEV",
            "Compiled: Jan  1 2017", "echo: Free Memory: 1547  PlannerBufferBytes: 1232"),
    bufsize=8, read_below=7, read_while_busy=False, kill_on_read=False, max_cmd_size=96,
    n_anywhere=True, colon_ends_line=True, ok_moves_on_receive=True,
    no_line_number_with_checksum=True, unknown_gm_silent=True,
    keepalive=False, autoreport=False, emergency_parser=False,
    temp_decimals=1, wait_line_leading_space=False, residency_bed=0.0,
    classic_jerk=True, homing_feedrate=(100.0, 100.0, 40.0), home_to_max=(True, True, True),
    busy_pins_next_entry=False, first_move_delay=0.0,
)

RAISE3D = replace(
    MARLIN2, name="raise3d",
    firmware_name=("FIRMWARE_NAME:Marlin 1.1.0 (Raise3D) SOURCE_CODE_URL:https://www.raise3d.com "
                   "PROTOCOL_VERSION:1.0 MACHINE_TYPE:Raise3D N2 EXTRUDER_COUNT:1"),
    banner=("start", "echo: External Reset", "echo:Marlin 1.1.0",
            "echo: Last Updated: 2018-01-01 | Author: (Raise3D)",
            "echo: Free Memory: 4096  PlannerBufferBytes: 1232"),
    capabilities=(("AUTOREPORT_TEMP", 1), ("EEPROM", 1), ("Z_PROBE", 0), ("AUTOLEVEL", 0),
                  ("SDCARD", 1), ("THERMAL_PROTECTION", 1), ("EMERGENCY_PARSER", 0)),
    emergency_parser=False, classic_jerk=True,
)

FIRMWARES = {p.name: p for p in (MARLIN2, UM2, RAISE3D)}


@dataclass(frozen=True)
class MachineFacts:
    """The machine's motion and thermal limits the planner and heaters use."""

    bed: tuple[float, float, float] = (220.0, 220.0, 250.0)
    max_feedrate: tuple[float, float, float, float] = (300.0, 300.0, 5.0, 25.0)
    max_acceleration: tuple[float, float, float, float] = (3000.0, 3000.0, 100.0, 10000.0)
    acceleration: float = 3000.0
    travel_acceleration: float = 3000.0
    retract_acceleration: float = 3000.0
    junction_deviation: float = 0.013
    jerk: tuple[float, float, float] = (10.0, 0.3, 5.0)  # XY Z E mm/s
    hotend_max_temp: float = 275.0
    bed_max_temp: float = 120.0


@dataclass(frozen=True)
class SerialFacts:
    baud: int = 115200
    command_buffer: int = 4
    rx_buffer: int = 128


@dataclass(frozen=True)
class PrinterSpec:
    """Everything the simulator needs to be one printer."""

    name: str
    firmware: FirmwareProfile
    machine: MachineFacts = field(default_factory=MachineFacts)
    serial: SerialFacts = field(default_factory=SerialFacts)


def available_printers() -> list[str]:
    return sorted(p.stem for p in PRINTERS_DIR.glob("*.toml"))


def _read_printer_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML: {exc}") from None


def _machine_from(data: dict) -> MachineFacts:
    defaults = MachineFacts()
    m = data.get("machine", {})
    return MachineFacts(
        bed=(float(m.get("bed_x", defaults.bed[0])), float(m.get("bed_y", defaults.bed[1])),
             float(m.get("max_z", defaults.bed[2]))),
        max_feedrate=tuple(float(v) for v in m.get("max_feedrate", defaults.max_feedrate)),
        max_acceleration=tuple(float(v) for v in m.get("max_acceleration",
                                                        defaults.max_acceleration)),
        acceleration=float(m.get("acceleration", defaults.acceleration)),
        travel_acceleration=float(m.get("travel_acceleration", defaults.travel_acceleration)),
        retract_acceleration=float(m.get("retract_acceleration", defaults.retract_acceleration)),
        junction_deviation=float(m.get("junction_deviation", defaults.junction_deviation)),
        jerk=tuple(float(v) for v in m.get("jerk", defaults.jerk)),
        hotend_max_temp=float(m.get("hotend_max_temp", defaults.hotend_max_temp)),
        bed_max_temp=float(m.get("bed_max_temp", defaults.bed_max_temp)),
    )


def load_printer_spec(name: str) -> PrinterSpec:
    """A printer profile name (config/printers/NAME.toml) or a firmware profile name."""
    path = PRINTERS_DIR / f"{name}.toml"
    if path.is_file():
        data = _read_printer_toml(path)
        s = data.get("serial", {})
        fw_name = s.get("firmware", "marlin2")
        if fw_name not in FIRMWARES:
            raise ProfileError(f"{path}: serial.firmware '{fw_name}' is not one of "
                               f"{', '.join(FIRMWARES)}")
        firmware = FIRMWARES[fw_name]
        serial = SerialFacts(baud=int(s.get("baud", 115200)),
                             command_buffer=int(s.get("command_buffer", firmware.bufsize)),
                             rx_buffer=int(s.get("rx_buffer", 128)))
        return PrinterSpec(name, firmware, _machine_from(data), serial)
    if name in FIRMWARES:
        firmware = FIRMWARES[name]
        baud = 250000 if name == "um2" else 115200
        return PrinterSpec(name, firmware, MachineFacts(),
                           SerialFacts(baud=baud, command_buffer=firmware.bufsize))
    known = ", ".join(available_printers() + list(FIRMWARES))
    raise ProfileError(f"unknown simulated printer '{name}' (known: {known})")


def with_buffers(spec: PrinterSpec, command_buffer: int | None = None,
                 advanced_ok: bool | None = None) -> PrinterSpec:
    """The spec with the firmware's BUFSIZE and ADVANCED_OK overridden (URL/CLI options)."""
    fw = spec.firmware
    if command_buffer is not None:
        # keep the firmware's "read only below" margin (um2 reads while buflen < BUFSIZE-1)
        margin = fw.bufsize - fw.read_below
        fw = replace(fw, bufsize=command_buffer, read_below=max(1, command_buffer - margin))
    if advanced_ok is not None:
        fw = replace(fw, advanced_ok=advanced_ok)
    return replace(spec, firmware=fw)
