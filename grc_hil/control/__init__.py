"""Controllers: one module per kind, each exposing CONTROLLER, picked by name.

`make_controller` is the only way the rest of the code builds a controller, and it takes
a ControlSpec: the model-free part of a profile, with no route to the plant section.
"""

from __future__ import annotations

import importlib

from grc_hil.control.base import Controller

CONTROLLER_NAMES = ("grc", "pid", "mfac", "bsmc")


def make_controller(name: str, spec, tuning: dict | None = None, source: str | None = None) -> Controller:
    """`source` (the profile file) is named in tuning errors."""
    from grc_hil.control.spec import ControlSpec

    if not isinstance(spec, ControlSpec):
        raise TypeError(
            "a controller is built from a ControlSpec only "
            f"(got {type(spec).__name__}); it never sees plant parameters"
        )
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; expected one of {list(CONTROLLER_NAMES)}")
    mod = importlib.import_module(f"{__name__}.{name}")
    try:
        return mod.CONTROLLER(spec, dict(tuning or {}))
    except ValueError as exc:
        with_source = getattr(exc, "with_source", None)
        if with_source and source:
            raise with_source(source) from None
        raise
