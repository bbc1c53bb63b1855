"""The Marlin protocol's vocabulary: its states, the events it tells its owner
(drivers.marlin.MarlinProtocol.events()) and its counters."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal, NamedTuple

from drivers.firmware_warnings import FirmwareWarning
from drivers.sent_lines import SentLine
from drivers.session_events import JobState


class State(StrEnum):
    NEW = "new"  # connect() not called yet
    CONNECTING = "connecting"  # the handshake runs
    IDLE = "idle"
    PRINTING = "printing"
    HALTED = "halted"  # the firmware stopped itself (or M112): a reset must follow
    DISCONNECTED = "disconnected"


SILENT_STATES = frozenset({State.NEW, State.HALTED, State.DISCONNECTED})  # nothing goes out
POLLING_STATES = frozenset({State.IDLE, State.PRINTING})


@dataclass(frozen=True)
class Ready:
    """The handshake is done: the firmware answered M110 and M115."""

    firmware_name: str
    capabilities: dict[str, bool]
    info: dict[str, str]


class Confirmed(NamedTuple):
    """The firmware acknowledged a line (its `ok` arrived, or a later M105's did).

    (A NamedTuple, immutable like the dataclasses here: there is one per line.)"""

    line: SentLine


@dataclass(frozen=True)
class Temperatures:
    readings: dict[str, tuple[float, float | None]]
    time: float


@dataclass(frozen=True)
class Message:
    """Something for the log: firmware echo, a non-fatal error, what the protocol did."""

    text: str
    level: Literal["info", "warning"] = "info"


@dataclass(frozen=True)
class JobEnded:
    state: JobState
    reason: str
    last_confirmed_line: int  # 1-based line of the job; 0 when none was confirmed
    resends: int


Event = Ready | Confirmed | Temperatures | Message | FirmwareWarning | JobEnded


@dataclass
class Stats:
    lines_sent: int = 0
    bytes_sent: int = 0
    resend_requests: int = 0
    resends_honoured: int = 0
    echoes_ignored: int = 0
    stale_ignored: int = 0
    probes: int = 0
    early_probes: int = 0
    stall_lines: int = 0  # lines let past the command limit after a silence
    oks: int = 0
    extra: dict = field(default_factory=dict)
