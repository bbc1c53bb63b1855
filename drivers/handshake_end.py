"""The end of the handshake: M115 acknowledged, the printer is ready (or the handshake redone)."""
from __future__ import annotations

from drivers.job_lines import JobLines
from drivers.marlin_events import Message, Ready, State
from drivers.sent_lines import Origin


class HandshakeEnd:
    """Mixed into drivers.marlin.MarlinProtocol: `_handshake_answered(job)`."""

    def _handshake_answered(self, job: JobLines | None) -> bool:
        """M115's ok came: ready, unless the handshake is redone (then False)."""
        if self.acks.handshake_doubtful:
            self._emit(Message("the printer was still busy with earlier commands when the "
                               "handshake began: numbering lines again", "warning"))
            self.connect(self.liveness.last_progress)
            return False
        self.state = State.PRINTING if job is not None else State.IDLE
        self._emit(Ready(self.firmware_info.get("FIRMWARE_NAME", ""),
                         dict(self.capabilities), dict(self.firmware_info)))
        if self.capabilities.get("AUTOREPORT_TEMP"):
            interval = max(1, round(self.liveness.poll_interval))
            self.outbox.add(f"M155 S{interval}", Origin.HOST)
            self.liveness.autoreport = True
        return True
