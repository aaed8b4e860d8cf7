"""Progress with an ETA for long commands (`reproduce`, `tune`, `bench`), always on stderr.

Shown when stderr is a terminal (one line redrawn in place), or when asked for with
`--progress` (then one plain line every `every_s` seconds, for logs and CI). Never on
stdout, so `--json` output stays one JSON object.

    prog = Progress.for_command(total=40.0, label="reproduce", force=args.progress)
    prog.advance(2.5, "exp1 grc seed 3")   # units of work done, and what was done
    prog.close()
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """Work done out of `total` (any unit: simulated seconds, evaluations, steps) with the
    elapsed time and an ETA from the rate so far."""

    def __init__(
        self,
        total: float,
        label: str,
        stream: TextIO | None = None,
        enabled: bool = True,
        live: bool = True,
        every_s: float = 2.0,
        unit: str = "",
    ):
        self.total, self.label, self.unit = float(total), label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled, self.live, self.every_s = enabled, live, every_s
        self.done = 0.0
        self.t0 = time.monotonic()
        self._last = -1e9
        self._width = 0

    @classmethod
    def for_command(cls, total: float, label: str, force: bool = False, unit: str = "") -> Progress:
        """On when stderr is a terminal or `force`; redrawn in place only on a terminal."""
        tty = sys.stderr.isatty()
        return cls(total, label, enabled=tty or force, live=tty, unit=unit)

    def line(self, note: str = "") -> str:
        el = time.monotonic() - self.t0
        frac = min(1.0, self.done / self.total) if self.total > 0 else 1.0
        eta = el / frac * (1 - frac) if frac > 0 else None
        bar = "#" * int(20 * frac)
        unit = f" {self.unit}" if self.unit else ""
        return (
            f"{self.label}: [{bar:<20}] {100 * frac:3.0f}%  {self.done:g}/{self.total:g}{unit}  "
            f"elapsed {_clock(el)}  ETA {_clock(eta) if eta is not None else '?'}"
            + (f"  {note}" if note else "")
        )

    def advance(self, amount: float = 1.0, note: str = "") -> None:
        self.done += amount
        self.show(note)

    def show(self, note: str = "", force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if self.live:
            text = self.line(note)
            pad = max(0, self._width - len(text))
            self._width = len(text)
            self.stream.write("\r" + text + " " * pad)
        elif force or now - self._last >= self.every_s or self.done >= self.total:
            self._last = now
            self.stream.write(self.line(note) + "\n")
        else:
            return
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.live and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
