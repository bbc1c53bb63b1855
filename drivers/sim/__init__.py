"""The simulated Marlin printer: firmware, link and machine models, pty and sim:// URLs.

Three ways in, one simulator core (drivers.sim.simulator.Simulator):

- pyserial URL:  serial.protocol_handler_packages.append("drivers.sim")
                 port = serial.serial_for_url("sim://ultimaker2plus?speedup=100", timeout=1)
                 port.simulator.record -> what the printer executed
- pseudo-terminal: drivers.sim.pty_server.PtyServer (`adahost simulate`), for any serial program
- offline:       drivers.sim.run_gcode(lines, printer="generic_marlin") -> RunResult

The URL host part is a printer profile (config/printers/NAME.toml: ultimaker2plus, raise3d_n2,
generic_marlin) or a firmware profile with default machine facts (marlin2, um2, raise3d).

Query options (also `adahost simulate --option name=value` / `--fault name=value`):

  link and firmware
    latency_ms=0       one-way latency of the USB-serial adapter, each direction
    baud=<profile>     line rate; bytes/s = baud / 10
    rx_buffer=<profile> the board's serial RX ring in bytes (one slot stays free); bytes that
                       arrive while it is full are lost
    command_buffer=<profile> BUFSIZE, the firmware's command queue
    advanced_ok=0      1: Marlin's ADVANCED_OK replies `ok N<n> P<planner free> B<queue free>`
    speedup=1          sim seconds per real second (motion, heating, link); 100 makes tests fast
    boot_ms=1000       sim time from reset to the `start` banner
    reset_on_open=1    opening the port (DTR) resets the board, as on Arduino-style boards
    usb_packet=0       >0: native USB (CDC): a host write arrives in packets of this many bytes,
                       each whole, so the firmware reads several lines ahead at once (64 is USB
                       full speed); this exposes hosts that send behind an unacknowledged M110
  faults (all off by default; probabilities per line unless said; seeded)
    seed=0             seed of every fault's random stream (replay a failing run)
    noise=p            per byte to the printer: one bit flipped (a checksum fails)
    corrupt=p          a line to the printer gets one byte changed
    drop_line=p        a line to the printer is lost entirely
    drop_ok=p          an `ok` from the printer is lost
    garble=p           a reply line from the printer gets one byte changed
    spurious_resend=p  after acknowledging line N the firmware also sends `Resend: N` (+ ok)
    reset_at=s / reset_line=N       the board resets: banner again, line numbers forgotten
    runaway_at=s / runaway_line=N   `Error:Thermal Runaway, system stopped! Heater_ID: 0`,
                                    `Error:Printer halted. kill() called!`, then nothing
    unplug_at=s / unplug_line=N     the USB port disappears (reads/writes raise)
    silent_at=s / silent_line=N     the firmware hangs: it reads nothing and says nothing
  (`*_at` are sim seconds since the port was opened; `*_line` fire when that line number is taken)
"""
from drivers.sim.offline import RunResult, run_gcode
from drivers.sim.simulator import Simulator

__all__ = ["RunResult", "Simulator", "run_gcode"]
