"""Errors a user can act on: each names the file, the key path and what is wrong.

Every error the library raises on purpose derives from `GrcHilError`; the command line
prints one as one line and exits 2. This module imports nothing from the project, so
every layer may use it.
"""


class GrcHilError(Exception):
    """Base class of the errors grc-hil raises on purpose."""


class ConfigError(GrcHilError):
    """A bad profile, config or input file. The CLI prints it as one line and exits 2."""

    def __init__(self, source: str, path: str, message: str):
        self.source = source
        self.path = path
        self.message = message
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")


class InputError(GrcHilError):
    """Bad command-line or runtime input that is not a config file (exit 2)."""


class BusOpenError(InputError):
    """A bus or device could not be opened (no such interface, no rights, no peer)."""


def did_you_mean(word: object, choices) -> str:
    """`; did you mean 'x'?` for the choice nearest to `word` (difflib), or `` when none is near."""
    import difflib

    near = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


def unknown_key(key: object, known) -> str:
    """The message of an unknown config key: the known keys and the nearest one."""
    return f"unknown key {str(key)!r}; expected one of {sorted(known)}{did_you_mean(key, known)}"
