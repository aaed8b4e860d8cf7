"""Errors a user can act on: each names the file, the key path and what is wrong."""


class ConfigError(Exception):
    """A bad profile, config or input file. The CLI prints it as one line and exits 2."""

    def __init__(self, source: str, path: str, message: str):
        self.source = source
        self.path = path
        self.message = message
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")


class InputError(Exception):
    """Bad command-line or runtime input that is not a config file (exit 2)."""
