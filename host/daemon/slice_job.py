"""Slicing a job's STL in a child process.

The slicer is CPU-bound Python and numpy; in the daemon's process it would hold the GIL
against the streaming threads and the HTTP server. A child process keeps the streams fed on a
two-core Pi, can be stopped at once when the job is cancelled, and a slicer crash or memory
blow-up costs one job, not the daemon. The child prints one line on failure and exits 1.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

from host.daemon.worker import SliceFailed, SliceRequest

POLL_S = 0.1


def slice_in_subprocess(request: SliceRequest, cancel: threading.Event) -> None:
    args = [sys.executable, "-m", "host.daemon.slice_job", str(request.source),
            str(request.output), request.profile, request.preset, *request.overrides]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while True:
        try:
            proc.wait(POLL_S)
            break
        except subprocess.TimeoutExpired:
            if cancel.is_set():
                proc.kill()
                proc.wait()
                raise SliceFailed("cancelled") from None
    stderr = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
        raise SliceFailed(lines[-1] if lines else f"slicer exited with {proc.returncode}")


def _main(argv: list[str]) -> int:
    source, output, profile_name, preset_name, *overrides = argv
    os.nice(10)  # the printers' streams come first; slicing can wait a little
    try:
        from host.config import apply_overrides, load_preset, load_printer
        from slicer.pipeline import slice_file, write_gcode

        profile = load_printer(profile_name)
        settings = apply_overrides(load_preset(preset_name), list(overrides))
        result = slice_file(Path(source), settings, profile.machine)
        write_gcode(result, output)  # written aside and renamed: never a half file
    except Exception as exc:  # the parent shows this line as the job's failure reason
        text = str(exc).strip().splitlines()
        print(text[0] if text else type(exc).__name__, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
