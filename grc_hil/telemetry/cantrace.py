"""CAN traces of a run in the formats CAN tools read, written by python-can's own writers.

    trace = CanTrace("run.blf")        # .blf .asc .log .csv .trc .mf4 (.mf4 needs asammdf)
    bus.set_trace(trace.offer)         # every frame the bus sends or receives
    ...
    trace.close()                      # drains, closes the file; trace.frames, trace.dropped

The format follows the suffix, as `can.Logger` chooses it: Vector BLF and ASC, candump's
``.log`` (candump -L / canplayer), CSV, PEAK TRC, ASAM MDF4. The daemon's loop only hands the
frame over (a non-blocking ring, drops counted) and a thread of its own does the file I/O;
a lockstep simulation (``threaded=False``) writes each frame at once, so none is dropped.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import can

from grc_hil.errors import InputError
from grc_hil.runtime.handoff import RingSink

log = logging.getLogger(__name__)

#: what the suffixes need beyond python-can itself
_EXTRA = {".mf4": "asammdf (pip install 'grc-hil[trace]', or pip install 'asammdf>=8,<9')"}


def trace_formats() -> list[str]:
    """The suffixes python-can writes here (its writers that the trace accepts)."""
    from can.io import logger as _logger

    writers = getattr(_logger, "MESSAGE_WRITERS", None) or getattr(can.Logger, "message_writers", {})
    return sorted(s for s in writers if s not in (".txt", ".db"))


class CanTrace(RingSink):
    """A trace file fed from the loop through a ring; see the module docstring."""

    sink_name = "can_trace"

    def __init__(
        self, path: str | os.PathLike, *, threaded: bool = True, ring_size: int = 1 << 16, start: bool = True
    ):
        super().__init__(ring_size, name="can-trace")
        self.path = os.fspath(path)
        suffix = os.path.splitext(self.path)[1].lower()
        formats = trace_formats()
        if suffix not in formats:
            raise InputError(
                f"--can-log {self.path}: unknown trace format {suffix or '(no suffix)'!r}; "
                f"use one of {', '.join(formats)}"
            )
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise InputError(f"--can-log {self.path}: directory {parent} does not exist")
        try:
            self._writer = can.Logger(self.path)
        except (ImportError, NotImplementedError) as exc:  # python-can: NotImplementedError for .mf4
            need = _EXTRA.get(suffix, str(exc))
            raise InputError(f"--can-log {self.path}: {suffix} traces need {need}") from None
        except OSError as exc:
            raise InputError(f"--can-log {self.path}: cannot write: {exc.strerror or exc}") from None
        self.frames = 0
        self.errors = 0
        self._closed = False
        if not threaded:
            # lockstep simulation: no deadline to keep, so every frame is written at once
            self.offer = self._write_now
        elif start:
            self._start_thread()

    def _write_now(self, msg) -> bool:
        self._handle([msg])
        return True

    def _handle(self, batch: list) -> None:
        write = self._writer.on_message_received
        for msg in batch:
            try:
                write(msg)
                self.frames += 1
            except (OSError, ValueError) as exc:
                self.errors += 1
                self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def _finish(self) -> None:
        self._writer.stop()

    @property
    def counters(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "dropped": self._ring.drops,
            "errors": self.errors + self.handler_errors,
            "path": self.path,
        }

    def close(self) -> None:
        """Write what is queued, close the file."""
        if self._closed:
            return
        self._closed = True
        if self._thread is None:
            self._stop.set()
            self._run()
        else:
            self._join(timeout=None)
        if self.dropped:
            log.warning("CAN trace %s: %d frames dropped (the writer fell behind)", self.path, self.dropped)
