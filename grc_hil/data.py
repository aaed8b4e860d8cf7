"""Where the shipped data lives: the checkout's folders, else the installed copy under
``<prefix>/share/grc-hil/`` (profiles, drivers, systemd units)."""

from __future__ import annotations

import os
import sys

_CHECKOUT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def data_dir(name: str) -> str:
    """`profiles`, `drivers`, `systemd` or `tools`: the checkout's folder, else the installed copy."""
    here = os.path.join(_CHECKOUT, name)
    if os.path.isdir(here):
        return here
    return os.path.join(sys.prefix, "share", "grc-hil", name)
