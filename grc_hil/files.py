"""One reader for every file grc-hil takes as input, and one check for every output path.

Profiles, daemon configs, reference files, joystick sessions, DBC and process-image
overrides, device descriptions, plant presets and MCAP logs are all opened here:

* regular files only: a FIFO, a device (``/dev/zero``), a socket or a directory is a
  `ConfigError` at once (opened with O_NONBLOCK, so a FIFO without a writer cannot block);
* at most `limit` bytes (`MAX_TEXT_BYTES` for text): a larger file is refused, not read;
* text is UTF-8; a bad byte is named with its value, line and column;
* YAML goes through `load_yaml`: nesting deeper than `MAX_DEPTH` and more than
  `MAX_ALIASES` aliases are refused, integers beyond ±2⁶³ and float literals that overflow
  to infinity are refused where they are read (with their line), so no later check
  meets an int too large for a float.

`check_output` checks a path the run will write (an MCAP log, a plot, a report directory)
before the run starts: its directory exists and is writable, the path is not a directory,
device or FIFO, and, unless `overwrite`, nothing is there yet.

This module imports only `grc_hil.errors`, so every layer may use it.
"""

from __future__ import annotations

import math
import os
import re
import stat
from typing import Any

import yaml

from grc_hil.errors import ConfigError

MAX_TEXT_BYTES = 8 * 1024 * 1024  # profiles, configs, references, sessions, DBCs: far above any real one
MAX_DEPTH = 32  # nesting of YAML/JSON collections; the deepest shipped file uses 5
MAX_ALIASES = 256  # YAML aliases per document (no "billion laughs")
MAX_INT = 2**63


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def open_regular(path: str | os.PathLike, what: str = "file"):
    """A binary file object of the regular file `path`; anything else → ConfigError."""
    p = os.fspath(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(p, "", f"{what} not found") from None
    except IsADirectoryError:
        raise ConfigError(p, "", f"{what} is a directory, not a regular file") from None
    except OSError as exc:
        raise ConfigError(p, "", f"cannot read {what}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(p, "", f"{what} is {_kind(st.st_mode)}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | os.PathLike, what: str = "file", limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most `limit` bytes."""
    p = os.fspath(path)
    with open_regular(p, what) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise ConfigError(p, "", f"cannot read {what}: {exc.strerror}") from None
    if len(data) > limit:
        raise ConfigError(p, "", f"{what} is larger than the limit of {limit} bytes")
    return data


def decode_utf8(data: bytes, source: str, what: str = "file") -> str:
    """UTF-8 text (a leading BOM dropped); a bad byte → ConfigError naming it and where."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = exc.start
        line = data.count(b"\n", 0, start) + 1
        col = start - (data.rfind(b"\n", 0, start) + 1) + 1
        raise ConfigError(
            source,
            f"line {line}, column {col}",
            f"{what} is not UTF-8 text: byte 0x{data[start]:02x} at offset {start} ({exc.reason})",
        ) from None


def read_text(path: str | os.PathLike, what: str = "file", limit: int = MAX_TEXT_BYTES) -> str:
    p = os.fspath(path)
    return decode_utf8(read_bytes(p, what, limit), p, what)


# -- YAML ----------------------------------------------------------------------------------


_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Bounded(Exception):
    """Raised inside the loader; turned into a ConfigError naming the file."""

    def __init__(self, mark, message: str):
        super().__init__(message)
        self.mark = mark
        self.message = message


class Loader(yaml.SafeLoader):
    """Safe YAML with YAML 1.2 floats (`2.0e4` and `1e-3` are numbers, not strings),
    bounded nesting and aliases, and no integer or float literal beyond what a float holds."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _Bounded(self.peek_event().start_mark, f"more than {MAX_ALIASES} aliases")
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Bounded(self.peek_event().start_mark, f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_yaml_int(self, node):
        if len(node.value) > 40:
            raise _Bounded(node.start_mark, f"integer {node.value[:24]}… is out of range (|n| < 2**63)")
        v = super().construct_yaml_int(node)
        if abs(v) >= MAX_INT:
            raise _Bounded(node.start_mark, f"integer {node.value[:24]}… is out of range (|n| < 2**63)")
        return v

    def construct_yaml_float(self, node):
        if len(node.value) > 400:
            raise _Bounded(node.start_mark, f"number {node.value[:24]}… has too many digits")
        v = super().construct_yaml_float(node)
        if math.isinf(v) and "inf" not in node.value.lower():
            raise _Bounded(node.start_mark, f"number {node.value[:24]} overflows a float")
        return v


Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
Loader.add_constructor("tag:yaml.org,2002:int", Loader.construct_yaml_int)
Loader.add_constructor("tag:yaml.org,2002:float", Loader.construct_yaml_float)


def load_yaml(text: str, source: str = "<text>") -> Any:
    """Parse YAML text with `Loader`; any problem → ConfigError naming `source` and the line."""
    try:
        return yaml.load(text, Loader=Loader)
    except _Bounded as exc:
        where = f"line {exc.mark.line + 1}" if exc.mark else ""
        raise ConfigError(source, where, exc.message) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else ""
        raise ConfigError(source, where, f"not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    except RecursionError:  # cannot happen below MAX_DEPTH; kept as a last line of defence
        raise ConfigError(source, "", f"nested deeper than {MAX_DEPTH} levels") from None


def read_yaml(path: str | os.PathLike, what: str = "YAML file", empty_ok: bool = False) -> tuple[str, Any]:
    """(text, parsed) of a YAML file read through `read_text`; empty → ConfigError unless `empty_ok`."""
    p = os.fspath(path)
    text = read_text(p, what)
    raw = load_yaml(text, p)
    if raw is None and not empty_ok:
        raise ConfigError(p, "", "empty file")
    return text, raw


def depth(obj: Any, limit: int = MAX_DEPTH) -> int:
    """Nesting depth of a parsed JSON/YAML value (iterative; stops counting past `limit`)."""
    best, stack = 0, [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, (dict, list)):
            best = max(best, d)
            if best > limit:
                return best
            stack.extend((c, d + 1) for c in (o.values() if isinstance(o, dict) else o))
    return best


# -- numbers --------------------------------------------------------------------------------


def bounded_number(
    v: Any,
    source: str,
    path: str,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
    lo_open: bool = False,
) -> float:
    """A finite number within [lo, hi] (or (lo, hi] with `lo_open`); anything else → ConfigError."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise ConfigError(source, path, f"expected {'an integer' if integer else 'a number'}, got {v!r}")
    if isinstance(v, int) and abs(v) >= MAX_INT:
        raise ConfigError(source, path, "number out of range")
    if not math.isfinite(v):
        raise ConfigError(source, path, f"must be finite, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ConfigError(source, path, f"must be {'>' if lo_open else '≥'} {lo:g}, got {v!r}")
    if hi is not None and v > hi:
        raise ConfigError(source, path, f"must be ≤ {hi:g}, got {v!r}")
    return v


# -- outputs --------------------------------------------------------------------------------


def check_output(
    path: str | os.PathLike, what: str = "output", overwrite: bool = True, directory: bool = False
) -> str:
    """Check before a run that `path` can be written; returns it. `directory`: `path` is a
    directory the run creates files in (it may not exist yet; its parent must)."""
    p = os.fspath(path)
    if not p:
        raise ConfigError("<empty path>", "", f"{what}: empty path")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise ConfigError(p, "", f"{what}: a parent of this path is not a directory") from None
    except OSError as exc:
        raise ConfigError(p, "", f"{what}: {exc.strerror}") from None
    if directory:
        if st is not None:
            if not stat.S_ISDIR(st.st_mode):
                raise ConfigError(p, "", f"{what}: exists and is {_kind(st.st_mode)}, not a directory")
            if not os.access(p, os.W_OK | os.X_OK):
                raise ConfigError(p, "", f"{what}: directory is not writable")
            return p
        parent = os.path.dirname(os.path.abspath(p))
    else:
        if st is not None:
            if not stat.S_ISREG(st.st_mode):
                raise ConfigError(p, "", f"{what}: exists and is {_kind(st.st_mode)}, not a regular file")
            if not overwrite:
                raise ConfigError(p, "", f"{what}: file exists (use --force to overwrite it)")
        parent = os.path.dirname(os.path.abspath(p))
    try:
        pst = os.stat(parent)
    except FileNotFoundError:
        raise ConfigError(p, "", f"{what}: directory {parent} does not exist") from None
    except NotADirectoryError:
        raise ConfigError(p, "", f"{what}: a parent of this path is not a directory") from None
    except OSError as exc:
        raise ConfigError(p, "", f"{what}: {exc.strerror}") from None
    if not stat.S_ISDIR(pst.st_mode):
        raise ConfigError(p, "", f"{what}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(p, "", f"{what}: directory {parent} is not writable")
    return p
