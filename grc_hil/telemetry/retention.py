"""Retention of a log directory: a maximum total size and/or age, oldest files first.

    keep = LogRetention("/var/log/grc-hil", max_bytes=20e9, max_age_s=30 * 86400,
                        protect=lambda: logger.paths[-1:])
    keep.prune()        # once now; keep.start() repeats it every interval_s in a thread
    keep.close()

Only files matching `pattern` (``*.mcap``) directly in the directory count. The oldest (by
modification time) go first: every file older than `max_age_s`, then more until the total
is at most `max_bytes`. Files that `protect()` names (the segment being written) are never
removed and count toward the total. A file that cannot be removed is logged and skipped;
nothing here ever reaches the loop.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

log = logging.getLogger(__name__)


class LogRetention:
    """See the module docstring."""

    def __init__(
        self,
        directory: str | os.PathLike,
        *,
        max_bytes: float | None = None,
        max_age_s: float | None = None,
        pattern: str = "*.mcap",
        protect: Callable[[], Iterable[str | os.PathLike]] = lambda: (),
        interval_s: float = 60.0,
        clock: Callable[[], float] = time.time,
    ):
        if max_bytes is not None and not max_bytes > 0:
            raise ValueError(f"max_bytes must be > 0, got {max_bytes!r}")
        if max_age_s is not None and not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s!r}")
        self.directory = Path(directory)
        self.max_bytes = max_bytes
        self.max_age_s = max_age_s
        self.pattern = pattern
        self.protect = protect
        self.interval_s = float(interval_s)
        self.clock = clock
        self.removed = 0
        self.removed_bytes = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _files(self) -> list[tuple[float, int, Path]]:
        out: list[tuple[float, int, Path]] = []
        try:
            entries = list(self.directory.glob(self.pattern))
        except OSError:
            return out
        for p in entries:
            try:
                st = p.stat()
            except OSError:
                continue  # gone meanwhile
            if p.is_file():
                out.append((st.st_mtime, st.st_size, p))
        out.sort(key=lambda e: (e[0], str(e[2])))
        return out

    def prune(self) -> list[Path]:
        """Remove what is over the limits, oldest first; returns the files removed."""
        if self.max_bytes is None and self.max_age_s is None:
            return []
        try:
            keep = {os.path.realpath(p) for p in self.protect()}
        except Exception:  # a protect() that fails protects nothing more than the open file
            keep = set()
        files = self._files()
        total = sum(size for _, size, _ in files)
        now = self.clock()
        removed = []
        for mtime, size, path in files:
            too_old = self.max_age_s is not None and now - mtime > self.max_age_s
            too_big = self.max_bytes is not None and total > self.max_bytes
            if not (too_old or too_big):
                break  # oldest first: every later file is younger, and the total fits
            if os.path.realpath(path) in keep:
                continue
            try:
                path.unlink()
            except FileNotFoundError:
                total -= size
                continue
            except OSError as exc:
                self.errors += 1
                log.warning("log retention: cannot remove %s: %s", path, exc.strerror or exc)
                continue
            total -= size
            removed.append(path)
            self.removed += 1
            self.removed_bytes += size
            log.info(
                "log retention: removed %s (%.1f MB, %.1f h old; %s)",
                path,
                size / 1e6,
                (now - mtime) / 3600,
                "older than the maximum age" if too_old else "over the directory's maximum size",
            )
        return removed

    # -- background ------------------------------------------------------------------
    def start(self) -> LogRetention:
        self._thread = threading.Thread(target=self._run, name="log-retention", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.prune()
            except Exception as exc:  # never let housekeeping take the daemon down
                self.errors += 1
                log.warning("log retention failed: %s", exc)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    @property
    def counters(self) -> dict:
        return {"removed": self.removed, "removed_bytes": self.removed_bytes, "errors": self.errors}
