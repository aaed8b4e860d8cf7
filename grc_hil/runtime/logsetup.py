"""Log lines fit for the journal.

Under systemd (``JOURNAL_STREAM`` set: stderr is connected to the journal) every line
starts with its sd-daemon(3) priority prefix, so ``journalctl -p err`` filters them:
``<2>`` critical, ``<3>`` error, ``<4>`` warning, ``<6>`` info, ``<7>`` debug. A record of
several lines (a traceback) carries the prefix on each line, since the journal reads every
line on its own. Anywhere else the lines stay plain text.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from typing import TextIO

#: sd-daemon(3) priorities of the logging levels (syslog: 2 crit, 3 err, 4 warning, 6 info, 7 debug)
PRIORITIES = (
    (logging.CRITICAL, 2),
    (logging.ERROR, 3),
    (logging.WARNING, 4),
    (logging.INFO, 6),
)
DEBUG_PRIORITY = 7


def priority(levelno: int) -> int:
    """The sd-daemon priority of a logging level (levels in between round down)."""
    for level, prio in PRIORITIES:
        if levelno >= level:
            return prio
    return DEBUG_PRIORITY


class JournalFormatter(logging.Formatter):
    """Prefixes every line of a formatted record with ``<N>``, its journal priority."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        prefix = f"<{priority(record.levelno)}>"
        return "\n".join(prefix + line for line in text.split("\n"))


def under_journal(environ: Mapping[str, str] | None = None) -> bool:
    """True when systemd connected stderr to the journal (``JOURNAL_STREAM`` is set)."""
    return bool((os.environ if environ is None else environ).get("JOURNAL_STREAM"))


def journal_line(text: str, prio: int = 6, environ: Mapping[str, str] | None = None) -> str:
    """A line printed outside logging (a report line), with its priority prefix under the
    journal, as it is otherwise."""
    if not under_journal(environ):
        return text
    return "\n".join(f"<{prio}>{line}" for line in text.split("\n"))


def setup(
    prog: str,
    level: int | str = logging.INFO,
    *,
    stream: TextIO | None = None,
    environ: Mapping[str, str] | None = None,
) -> logging.Handler:
    """One stderr handler on the root logger: ``PROG: LEVEL message``, with journal
    priority prefixes when `under_journal`; grc-hil's own loggers at `level`, other
    libraries' at WARNING or above (numexpr, imported with python-can's plug-ins, says
    at INFO how many threads it uses). Returns the handler (replaces earlier ones)."""
    if isinstance(level, str):
        level = getattr(logging, level.upper())
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    fmt = f"{prog}: %(levelname)s %(message)s"
    handler.setFormatter(JournalFormatter(fmt) if under_journal(environ) else logging.Formatter(fmt))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(max(level, logging.WARNING))
    logging.getLogger("grc_hil").setLevel(level)
    return handler
