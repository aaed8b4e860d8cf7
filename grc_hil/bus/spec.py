"""Bus specs: which driver, on which interface, with which device description.

A spec is a string ``KIND[:KEY=VALUE,KEY=VALUE...]`` (command line) or the equivalent
mapping (``bus:`` section of a profile or config)::

    virtual:channel=grc0                      python-can virtual bus (in-process)
    socketcan:channel=vcan0,fd=true           any python-can interface by name ...
    pcan:channel=PCAN_USBBUS1,bitrate=500000  ... with its keyword arguments
    can:interface=kvaser,channel=0            the same, interface as a key
    ecat-udp:host=127.0.0.1,port=34980,timeout_ms=5
    soem:ifname=eth0                          the SOEM master (pysoem) on a NIC
    ecat-eth:ifname=veth1                     emulated slaves on raw Ethernet (device side)
    inproc:name=axis0                         the in-process seam (no frames)

    bus: {kind: can, interface: virtual, channel: grc0, dbc: drivers/electric_drive.dbc}

Values are ``true``/``false``, integers (``0x`` hex too), floats or strings. Keys every CAN
spec understands besides python-can's own: ``dbc``, ``id_offset``, ``node``, ``max_frames``,
``send_timeout``, ``brs``. ecat-udp: ``host``, ``port``, ``bind``, ``timeout_ms``,
``image``, ``logical_address``, ``expected_wkc``, ``watchdog_ms``, ``auto_enable``,
``serve`` (device side: ``thread``, the default, answers frames from its own thread;
``poll`` leaves it to the caller's ``read_commands``/``serve_pending``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import logging
import os
import re
from dataclasses import dataclass, field

from grc_hil.data import data_dir
from grc_hil.errors import ConfigError
from grc_hil.files import read_yaml

CAN_KINDS_EXTRA = ("can",)
OTHER_KINDS = ("inproc", "ecat-udp", "pysoem", "ecat-eth")


def drivers_dir() -> str:
    return data_dir("drivers")


def _can_interfaces() -> frozenset[str]:
    try:
        import can.interfaces

        return frozenset(can.interfaces.VALID_INTERFACES)
    except Exception:  # pragma: no cover - python-can is a dependency
        return frozenset({"virtual", "socketcan", "pcan", "kvaser"})


@dataclass
class BusSpec:
    """A parsed spec: ``kind`` is can, ecat-udp, pysoem or inproc."""

    kind: str
    options: dict = field(default_factory=dict)
    text: str = ""

    @property
    def source(self) -> str:
        return f"bus spec {self.text!r}" if self.text else "bus spec"


def _value(text: str):
    t = text.strip()
    low = t.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    try:
        return int(t, 0)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_spec(spec, source: str | None = None) -> BusSpec:
    """Parse a spec string or mapping into a :class:`BusSpec` (ConfigError when bad)."""
    if isinstance(spec, BusSpec):
        return spec
    if isinstance(spec, str):
        text = spec.strip()
        src = source or f"bus spec {text!r}"
        if not text:
            raise ConfigError(src, "", "empty bus spec")
        kind, _, rest = text.partition(":")
        kind = kind.strip().lower()
        opts: dict = {}
        if rest.strip():
            for item in rest.split(","):
                if not item.strip():
                    raise ConfigError(src, "", "empty item (two commas in a row?)")
                key, eq, val = item.partition("=")
                key = key.strip()
                if not eq or not key:
                    raise ConfigError(src, key or item, f"expected KEY=VALUE, got {item.strip()!r}")
                if key in opts:
                    raise ConfigError(src, key, "given twice")
                opts[key] = _value(val)
        return _normalise(kind, opts, text, src)
    if isinstance(spec, dict):
        src = source or "bus spec"
        opts = dict(spec)
        kind = opts.pop("kind", None)
        if kind is None:
            if "interface" in opts:
                kind = "can"
            else:
                raise ConfigError(src, "kind", "missing: can, ecat-udp, pysoem or inproc")
        if not isinstance(kind, str):
            raise ConfigError(src, "kind", f"must be a string, got {kind!r}")
        for k in opts:
            if not isinstance(k, str):
                raise ConfigError(src, str(k), "keys must be strings")
        return _normalise(kind.lower(), opts, "", src)
    raise ConfigError(source or "bus spec", "", f"expected a string or a mapping, got {type(spec).__name__}")


def _normalise(kind: str, opts: dict, text: str, src: str) -> BusSpec:
    if kind in ("ecat", "ecat_udp", "ethercat-udp"):
        kind = "ecat-udp"
    if kind == "soem":
        kind = "pysoem"
    if kind in ("ecat_eth", "ethercat"):
        kind = "ecat-eth"
    # python-can (and the plug-ins it imports) only for a CAN kind: not for inproc or EtherCAT
    ifaces = frozenset() if kind in OTHER_KINDS else _can_interfaces()
    if kind in OTHER_KINDS:
        pass
    elif kind == "can":
        iface = opts.get("interface")
        if not isinstance(iface, str) or not iface:
            raise ConfigError(
                src, "interface", "a can bus needs interface=NAME (virtual, socketcan, pcan, kvaser, ...)"
            )
        if iface not in ifaces:
            raise ConfigError(
                src,
                "interface",
                f"unknown python-can interface {iface!r}; known: {', '.join(sorted(ifaces))}",
            )
    elif kind in ifaces:
        if "interface" in opts and opts["interface"] != kind:
            raise ConfigError(src, "interface", f"conflicts with the kind {kind!r}")
        opts["interface"] = kind
        kind = "can"
    else:
        raise ConfigError(
            src,
            "kind",
            f"unknown bus kind {kind!r}; expected inproc, ecat-udp, "
            f"ecat-eth, soem, can or a python-can interface "
            f"({', '.join(sorted(ifaces))})",
        )
    if kind == "can" and opts.get("interface") == "udp_multicast":
        raise ConfigError(
            src,
            "interface",
            "udp_multicast is not supported (it leaves the host); use virtual for in-process buses",
        )
    spec = BusSpec(kind, opts, text)
    _check_types(spec, src)
    if kind == "can":
        _check_can_keys(spec, src)
    return spec


#: keys the CAN driver consumes itself (grc_hil.bus.can.OWN_KEYS) or that every python-can
#: interface may take (bit timing, config context, the bus load check's bitrates)
_CAN_OWN_KEYS = {"dbc", "id_offset", "node", "max_frames", "send_timeout", "brs", "interface"}
_CAN_COMMON_KEYS = {
    "channel",
    "bitrate",
    "data_bitrate",
    "fd",
    "can_filters",
    "receive_own_messages",
    "timing",
    "context",
    "config_context",
    "state",
    *("f_clock", "brp", "tseg1", "tseg2", "sjw", "nof_samples"),
    *("nom_brp", "nom_tseg1", "nom_tseg2", "nom_sjw", "data_brp", "data_tseg1", "data_tseg2", "data_sjw"),
}
_PARAM = re.compile(r":param\s+(?:[^:\n]*\s)?(\w+)\s*:")


@functools.cache
def interface_keys(interface: str) -> frozenset[str] | None:
    """The keyword arguments a python-can interface takes: its ``__init__``'s named
    parameters and the ``:param NAME:`` entries of its documentation (the interfaces read
    many options from ``**kwargs``), or None when its class cannot be imported here."""
    try:
        import can.interfaces

        module, cls_name = can.interfaces.BACKENDS[interface]
        quiet = logging.getLogger("can")
        level = quiet.level
        quiet.setLevel(logging.ERROR)  # vendor modules warn about their missing libraries on import
        try:
            cls = getattr(importlib.import_module(module), cls_name)
        finally:
            quiet.setLevel(level)
    except Exception:  # an optional vendor library missing: no way to know its keys
        return None
    keys = set()
    for name, p in inspect.signature(cls.__init__).parameters.items():
        if name not in ("self", "kwargs") and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            keys.add(name)
    keys.update(_PARAM.findall((cls.__doc__ or "") + "\n" + (cls.__init__.__doc__ or "")))
    return frozenset(keys - {"kwargs", "args"})


def _check_can_keys(spec: BusSpec, src: str) -> None:
    """A key neither this driver nor the python-can interface knows is a typo (chanel=x)."""
    iface = spec.options.get("interface")
    known = interface_keys(str(iface))
    if known is None:
        return
    allowed = known | _CAN_OWN_KEYS | _CAN_COMMON_KEYS
    for k in spec.options:
        if k not in allowed:
            import difflib

            near = difflib.get_close_matches(k, sorted(allowed), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ConfigError(
                src,
                k,
                f"unknown key for the python-can interface {iface!r}{hint} "
                f"(known: {', '.join(sorted(allowed))})",
            )


_INT_KEYS = {
    "id_offset",
    "max_frames",
    "port",
    "timeout_ms",
    "watchdog_ms",
    "logical_address",
    "expected_wkc",
    "bitrate",
    "data_bitrate",
}
_FLOAT_KEYS = {"send_timeout", "enable_timeout_s"}
_BOOL_KEYS = {"fd", "brs", "auto_enable", "receive_own_messages"}


def _check_types(spec: BusSpec, src: str) -> None:
    for k, v in spec.options.items():
        if k in _INT_KEYS and (isinstance(v, bool) or not isinstance(v, int)):
            raise ConfigError(src, k, f"must be an integer, got {v!r}")
        if k in _FLOAT_KEYS and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ConfigError(src, k, f"must be a number, got {v!r}")
        if k in _BOOL_KEYS and not isinstance(v, bool):
            raise ConfigError(src, k, f"must be true or false, got {v!r}")
    o = spec.options
    for k in ("port",):
        if k in o and not 0 <= o[k] <= 65535:
            raise ConfigError(src, k, f"must be 0..65535, got {o[k]}")
    for k in ("timeout_ms", "watchdog_ms", "max_frames"):
        if k in o and o[k] <= 0:
            raise ConfigError(src, k, f"must be > 0, got {o[k]}")
    if "id_offset" in o and o["id_offset"] < 0:
        raise ConfigError(src, "id_offset", f"must be >= 0, got {o['id_offset']}")


# -- device descriptions --------------------------------------------------------------


def load_devices() -> dict:
    path = os.path.join(drivers_dir(), "devices.yaml")
    _, data = read_yaml(path, "device description", empty_ok=True)
    return data or {}


def device_files(kind_or_map, spec: BusSpec, src: str) -> dict:
    """{'dbc': path, 'image': path} for a device kind, a file path or a mapping."""
    out: dict = {}
    if isinstance(kind_or_map, dict):
        out.update({k: v for k, v in kind_or_map.items() if k in ("dbc", "dbc_fd", "image")})
    elif isinstance(kind_or_map, str) and kind_or_map.endswith(".dbc"):
        out["dbc"] = kind_or_map
    elif isinstance(kind_or_map, str) and kind_or_map.endswith((".yaml", ".yml")):
        out["image"] = kind_or_map
    elif isinstance(kind_or_map, str):
        devices = load_devices()
        entry = devices.get(kind_or_map)
        if entry is None:
            for _name, e in devices.items():
                if kind_or_map in (e or {}).get("aliases", ()):
                    entry = e
                    break
        if entry is None:
            raise ConfigError(
                src,
                "device",
                f"unknown device kind {kind_or_map!r}; known: "
                f"{', '.join(sorted(devices))} (or give dbc=/image=)",
            )
        out.update({k: v for k, v in entry.items() if k in ("dbc", "dbc_fd", "image")})
    elif kind_or_map is not None:
        raise ConfigError(src, "device", f"expected a device kind or a file, got {kind_or_map!r}")
    if spec.options.get("fd") and "dbc_fd" in out:
        out["dbc"] = out["dbc_fd"]
    for k in ("dbc", "image"):
        if k in spec.options:
            out[k] = spec.options[k]
    for k in ("dbc", "image"):
        if k in out:
            out[k] = _resolve(str(out[k]), src, k)
    return out


def _resolve(path: str, src: str, key: str) -> str:
    if os.path.isabs(path) or os.path.exists(path):
        return path
    cand = os.path.join(drivers_dir(), os.path.basename(path) if path.startswith("drivers/") else path)
    if os.path.exists(cand):
        return cand
    raise ConfigError(src, key, f"file not found: {path} (also looked in {drivers_dir()})")


# -- real or virtual ------------------------------------------------------------------

#: SocketCAN link kinds that are software only (no wire behind them)
VIRTUAL_LINK_KINDS = ("vcan", "vxcan")


def socketcan_link_kind(channel: str, run=None) -> str | None:
    """The kernel's link kind of a network interface (``vcan``, ``vxcan``, ``can``, ...)
    from ``ip -details -json link show``, or None when it cannot be told."""
    import json
    import shutil
    import subprocess

    ip = shutil.which("ip") or ("/sbin/ip" if os.path.exists("/sbin/ip") else None)
    if ip is None:
        return None
    try:
        out = (run or subprocess.run)(
            [ip, "-details", "-json", "link", "show", "dev", channel],
            capture_output=True,
            text=True,
            timeout=5,
        )
        links = json.loads(out.stdout) if out.returncode == 0 else []
    except (OSError, ValueError, subprocess.SubprocessError):
        return None
    for link in links:
        kind = (link.get("linkinfo") or {}).get("info_kind")
        if kind:
            return str(kind)
        return str(link.get("link_type", "")) or None
    return None


def process_local(spec: BusSpec) -> str | None:
    """The kind of a bus that reaches no other process ("inproc": the in-process seam;
    "virtual": python-can's virtual bus), or None for one another process can join."""
    kind = "inproc" if spec.kind == "inproc" else spec.options.get("interface")
    return kind if kind in ("inproc", "virtual") else None


def real_bus_reason(spec, source: str | None = None, link_kind=socketcan_link_kind) -> str | None:
    """Why a bus spec may reach real hardware (a sentence), or None when it cannot: the
    in-process seam, python-can's virtual bus, ecat-udp, a SocketCAN vcan/vxcan link."""
    s = parse_spec(spec, source)
    if s.kind in ("inproc", "ecat-udp"):
        return None
    if s.kind != "can":
        return f"{s.kind} drives a real network interface"
    iface = s.options.get("interface")
    if iface == "virtual":
        return None
    if iface == "socketcan":
        ch = str(s.options.get("channel", ""))
        if not ch:
            return "socketcan without a channel"
        kind = link_kind(ch)
        if kind in VIRTUAL_LINK_KINDS:
            return None
        if kind is None:
            return f"cannot tell whether {ch} is a virtual CAN interface (no such link, or no `ip`)"
        return f"{ch} is not a virtual CAN interface (its link kind is {kind}, not vcan)"
    return f"the python-can interface {iface!r} talks to hardware"
