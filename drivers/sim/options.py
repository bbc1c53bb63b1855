"""Simulator options shared by the sim:// URL and `adahost simulate`: parse, check, build."""
from __future__ import annotations

from dataclasses import dataclass, field

from drivers.sim.faults import FaultConfig, FaultConfigError
from drivers.sim.profiles import ProfileError, load_printer_spec
from drivers.sim.simulator import Simulator

LINK_OPTIONS = ("latency_ms", "baud", "rx_buffer", "command_buffer", "advanced_ok", "speedup",
                "boot_ms", "reset_on_open", "usb_packet")


class SimOptionError(ValueError):
    """A sim:// option or `--fault` that is unknown or not a number; one line for the user."""


@dataclass
class SimOptions:
    printer: str = "generic_marlin"
    latency_ms: float = 0.0
    baud: int | None = None
    rx_buffer: int | None = None
    command_buffer: int | None = None
    advanced_ok: bool | None = None
    speedup: float = 1.0
    boot_ms: float = 1000.0
    reset_on_open: bool = True
    usb_packet: int = 0
    faults: FaultConfig = field(default_factory=FaultConfig)

    @classmethod
    def parse(cls, printer: str, options: dict[str, str]) -> "SimOptions":
        opts = cls(printer=printer or "generic_marlin")
        fault_opts = {}
        for name, text in options.items():
            if name not in LINK_OPTIONS:
                fault_opts[name] = text
                continue
            try:
                if name in ("baud", "rx_buffer", "command_buffer", "usb_packet"):
                    value = int(text)
                    if value < 0 or (value == 0 and name != "usb_packet"):
                        raise ValueError
                elif name in ("advanced_ok", "reset_on_open"):
                    value = text.strip().lower() in ("1", "true", "yes", "on")
                else:
                    value = float(text)
                    if value < 0 or (name == "speedup" and value == 0):
                        raise ValueError
            except ValueError:
                raise SimOptionError(f"sim option '{name}': '{text}' is not a valid value"
                                     ) from None
            setattr(opts, name, value)
        if "seed" in fault_opts or fault_opts:
            try:
                opts.faults = FaultConfig.from_options(fault_opts)
            except FaultConfigError as exc:
                known = ", ".join(LINK_OPTIONS)
                raise SimOptionError(f"{exc}; link options: {known}") from None
        try:
            load_printer_spec(opts.printer)
        except ProfileError as exc:
            raise SimOptionError(str(exc)) from None
        return opts

    def build(self) -> Simulator:
        return Simulator(self.printer, latency=self.latency_ms / 1000.0, baud=self.baud,
                         rx_buffer=self.rx_buffer, command_buffer=self.command_buffer,
                         advanced_ok=self.advanced_ok, faults=self.faults,
                         boot_time=self.boot_ms / 1000.0, usb_packet=self.usb_packet)
