"""Faults the simulated link and firmware can inject, each switchable and seeded.

Probabilities are per line (per byte for `noise`); `*_at` are sim seconds, `*_line` trigger when
the firmware accepts that line number. Each kind draws from its own seeded stream, so switching
one fault on does not change when another fires and a failing run replays exactly.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, fields


class FaultConfigError(ValueError):
    """A fault option that is not known or not a number."""


@dataclass
class FaultConfig:
    noise: float = 0.0  # per byte host->printer: one bit flipped (a checksum then fails)
    corrupt: float = 0.0  # per line host->printer: one byte of the line changed
    drop_line: float = 0.0  # per line host->printer: the whole line (and its newline) lost
    drop_ok: float = 0.0  # per `ok` printer->host: lost
    garble: float = 0.0  # per line printer->host: one byte changed
    spurious_resend: float = 0.0  # per acknowledged numbered line: an extra `Resend: <that N>`
    reset_at: float = math.inf  # the board resets (banner, line numbers forgotten)
    reset_line: int = 0
    runaway_at: float = math.inf  # thermal runaway: error, kill(), halted until reset
    runaway_line: int = 0
    unplug_at: float = math.inf  # the USB port disappears
    unplug_line: int = 0
    silent_at: float = math.inf  # the firmware hangs: no reads, no replies
    silent_line: int = 0
    seed: int = 0

    @classmethod
    def from_options(cls, options: dict[str, str]) -> "FaultConfig":
        """From URL query / CLI `name=value` pairs; unknown names are an error."""
        known = {f.name: f.type for f in fields(cls)}
        values = {}
        for name, text in options.items():
            if name not in known:
                raise FaultConfigError(f"unknown fault '{name}' (known: {', '.join(known)})")
            try:
                values[name] = int(text) if name in _INT_FIELDS else float(text)
            except ValueError:
                raise FaultConfigError(f"fault '{name}': '{text}' is not a number") from None
        return cls(**values)

    @staticmethod
    def names() -> list[str]:
        return [f.name for f in fields(FaultConfig)]


_INT_FIELDS = {"reset_line", "runaway_line", "unplug_line", "silent_line", "seed"}


class Faults:
    """The seeded random streams and the one-shot triggers of a FaultConfig."""

    def __init__(self, config: FaultConfig | None = None):
        self.config = config or FaultConfig()
        seed = self.config.seed
        self._rng = {kind: random.Random(f"{seed}:{kind}") for kind in
                     ("noise", "corrupt", "drop_line", "drop_ok", "garble", "spurious")}
        self.fired: set[str] = set()

    def _hit(self, kind: str, p: float) -> bool:
        return p > 0 and self._rng[kind].random() < p

    # host -> printer -------------------------------------------------------------------------
    def inbound_line(self, line: bytes) -> bytes:
        """One line as written by the host (with its newline) after the link's faults."""
        c = self.config
        if self._hit("drop_line", c.drop_line):
            return b""
        data = bytearray(line)
        body = len(data) - 1 if data.endswith(b"\n") else len(data)
        if body > 0 and self._hit("corrupt", c.corrupt):
            rng = self._rng["corrupt"]
            i = rng.randrange(body)
            data[i] = (data[i] + rng.randrange(1, 26)) % 128 or 1
            if data[i] in (10, 13):
                data[i] = ord("#")
        if c.noise > 0:
            rng = self._rng["noise"]
            for i in range(body):
                if rng.random() < c.noise:
                    data[i] ^= 1 << rng.randrange(7)
                    if data[i] in (10, 13):
                        data[i] ^= 0x40
        return bytes(data)

    # printer -> host -------------------------------------------------------------------------
    def outbound_line(self, text: str) -> str | None:
        c = self.config
        if text.startswith("ok") and self._hit("drop_ok", c.drop_ok):
            return None
        if text and self._hit("garble", c.garble):
            rng = self._rng["garble"]
            i = rng.randrange(len(text))
            text = text[:i] + chr(rng.randrange(33, 127)) + text[i + 1:]
        return text

    def spurious_resend(self) -> bool:
        return self._hit("spurious", self.config.spurious_resend)

    # one-shot triggers ---------------------------------------------------------------------
    def next_timed(self) -> tuple[float, str]:
        """(sim time, kind) of the next timed fault not fired yet, or (inf, "")."""
        c = self.config
        pending = [(t, k) for t, k in ((c.reset_at, "reset"), (c.runaway_at, "runaway"),
                                       (c.unplug_at, "unplug"), (c.silent_at, "silent"))
                   if k not in self.fired and math.isfinite(t)]
        return min(pending) if pending else (math.inf, "")

    def line_triggers(self, line_number: int) -> list[str]:
        c = self.config
        kinds = [k for n, k in ((c.reset_line, "reset"), (c.runaway_line, "runaway"),
                                (c.unplug_line, "unplug"), (c.silent_line, "silent"))
                 if n and n == line_number and k not in self.fired]
        return kinds
