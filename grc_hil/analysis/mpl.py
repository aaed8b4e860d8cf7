"""matplotlib is an optional extra (``grc-hil[plot]``): the daemon never imports it, and a
command that plots says how to install it instead of failing with a traceback."""

from __future__ import annotations

import sys

from grc_hil.errors import InputError

EXTRA = "grc-hil[plot]"
REQUIREMENT = "matplotlib>=3.8,<4"


def require(what: str) -> None:
    """InputError naming the install command when matplotlib cannot be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise InputError(
            f"{what} needs matplotlib, an optional extra: pip install '{EXTRA}' "
            f"(or into this environment: {sys.executable} -m pip install '{REQUIREMENT}')"
        ) from None
