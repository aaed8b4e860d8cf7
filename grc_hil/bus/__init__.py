"""Fieldbus drivers behind one interface (:class:`Bus` / :class:`DeviceBus`).

``open_bus(spec, device, side)`` picks the driver from a bus spec (see
:mod:`grc_hil.bus.spec` for the grammar) and the device description from a device kind
(``electric_drive``, ``hydraulic_valve``, ``pneumatic_valve``, ``joystick`` or a profile
kind such as ``pmsm_linear``; see ``drivers/devices.yaml``), a ``.dbc``/``.yaml`` path or a
mapping ``{dbc: ..., image: ...}``.
"""

from __future__ import annotations

import itertools
import os

from grc_hil.bus.base import Bus, DeviceBus, Health, Sample
from grc_hil.bus.spec import BusSpec, device_files, drivers_dir, parse_spec
from grc_hil.errors import ConfigError, InputError

__all__ = [
    "Bus",
    "BusSpec",
    "DeviceBus",
    "Health",
    "Sample",
    "drivers_dir",
    "open_bus",
    "open_lockstep_pair",
    "parse_spec",
]

_SIDES = ("controller", "device")
_ECAT_MASTER_KEYS = {
    "host",
    "port",
    "bind",
    "timeout_ms",
    "image",
    "logical_address",
    "expected_wkc",
    "auto_enable",
    "watchdog_ms",
    "enable_timeout_s",
    "serve",
    "master",
    "auth_key_file",
}
_INPROC_KEYS = {"name"}
_SOEM_KEYS = {
    "ifname",
    "image",
    "timeout_ms",
    "expected_wkc",
    "slave",
    "auto_enable",
    "dc",
    "state_timeout_ms",
}


def _check_keys(spec: BusSpec, allowed: set, src: str) -> None:
    unknown = set(spec.options) - allowed
    if unknown:
        raise ConfigError(
            src, sorted(unknown)[0], f"unknown key for {spec.kind} (known: {', '.join(sorted(allowed))})"
        )


def open_bus(spec, device_kind_or_map=None, side: str = "controller", *, source: str | None = None):
    """Open one side of a bus. ``side`` is "controller" (-> Bus) or "device" (-> DeviceBus)."""
    if side not in _SIDES:
        raise InputError(f"bus side must be 'controller' or 'device', not {side!r}")
    spec = parse_spec(spec, source)
    src = source or spec.source
    o = spec.options
    if spec.kind == "inproc":
        _check_keys(spec, _INPROC_KEYS, src)
        from grc_hil.bus.inproc import InprocBus, InprocDevice, link

        ln = link(str(o.get("name", "default")))
        return InprocBus(ln) if side == "controller" else InprocDevice(ln)
    if spec.kind == "ecat-eth":
        if side == "controller":
            raise ConfigError(src, "kind", "ecat-eth is the slave (device) side; its master is soem")
        from grc_hil.bus.esc.segment import open_device_segment

        return open_device_segment(spec, [device_kind_or_map], src)[0]
    files = device_files(device_kind_or_map, spec, src)
    if spec.kind == "can":
        if "dbc" not in files:
            raise ConfigError(src, "dbc", "a CAN bus needs a DBC file: give a device kind or dbc=PATH")
        from grc_hil.bus.can import open_can

        return open_can(o, files["dbc"], side, src)
    if "image" not in files:
        raise ConfigError(
            src,
            "image",
            f"{spec.kind} needs a process image: give a device kind or image=PATH (drivers/*.yaml)",
        )
    from grc_hil.bus.image import load_image

    image = load_image(files["image"])
    if spec.kind == "ecat-udp":
        _check_keys(spec, _ECAT_MASTER_KEYS, src)
        from grc_hil.bus.ecat import PORT, EcatUdpBus, EcatUdpSlave, load_key

        key = load_key(str(o["auth_key_file"])) if o.get("auth_key_file") else None
        host = str(o.get("host", "127.0.0.1"))
        port = int(o.get("port", PORT))
        if side == "controller":
            return EcatUdpBus(
                image,
                host,
                port,
                timeout_ms=o.get("timeout_ms", 5),
                bind=o.get("bind"),
                auto_enable=o.get("auto_enable", True),
                expected_wkc=o.get("expected_wkc"),
                logical_address=o.get("logical_address"),
                key=key,
            )
        serve = o.get("serve", "thread")
        if serve not in ("thread", "poll"):
            raise ConfigError(src, "serve", f"must be thread or poll, got {serve!r}")
        slave = EcatUdpSlave(
            image,
            host,
            port,
            watchdog_ms=o.get("watchdog_ms", 100),
            logical_address=o.get("logical_address"),
            master=o.get("master"),
            key=key,
        )
        if serve == "thread":
            slave.start()  # answers each frame at once, whatever the caller's pacing
        return slave
    if spec.kind == "pysoem":
        _check_keys(spec, _SOEM_KEYS, src)
        if side == "device":
            raise ConfigError(
                src, "kind", "soem is a master (controller side) only; emulate slaves with ecat-eth"
            )
        from grc_hil.bus.soem import open_soem

        return open_soem(o, image, src, device_kind_or_map)
    raise ConfigError(src, "kind", f"unknown bus kind {spec.kind!r}")  # pragma: no cover


_SEQ = itertools.count()


def open_lockstep_pair(profile, bus_spec, device_kind_or_map=None):
    """Both sides of a bus in one process for lockstep simulation.

    Returns ``(bus, device, service)``: ``service()`` (or None) must be called after each
    side writes, so a device side that is a server (ecat-udp) answers in the same thread.
    Frames are real; nothing sleeps. ``virtual`` without a channel gets a private channel,
    ecat-udp without a port an ephemeral one on 127.0.0.1.
    """
    spec = parse_spec(bus_spec if bus_spec is not None else (getattr(profile, "bus", None) or "virtual"))
    kind = device_kind_or_map
    if kind is None:
        control = getattr(profile, "control", None)
        kind = getattr(control, "kind", None) if control is not None else None
    o = dict(spec.options)
    if spec.kind == "inproc":
        o.setdefault("name", f"lockstep-{os.getpid()}-{next(_SEQ)}")
        ln_spec = BusSpec("inproc", o, spec.text)
        return open_bus(ln_spec, None, "controller"), open_bus(ln_spec, None, "device"), None
    if spec.kind == "can":
        if o.get("interface") == "virtual" and "channel" not in o:
            # no trailing digits: trace writers read them as the channel number (MF4 keeps
            # it in a byte), and the count of pairs a process opened is no channel
            o["channel"] = f"grc-lockstep-{os.getpid()}-{next(_SEQ)}-private"
        s = BusSpec("can", o, spec.text)
        dev = open_bus(s, kind, "device")
        try:
            bus = open_bus(s, kind, "controller")
        except BaseException:
            dev.close()
            raise
        bus.lockstep()
        dev.lockstep()
        return bus, dev, None
    if spec.kind == "ecat-udp":
        o.setdefault("host", "127.0.0.1")
        o.setdefault("port", 0)
        o["serve"] = "poll"  # the lockstep loop polls the slave itself
        dev = open_bus(BusSpec("ecat-udp", o, spec.text), kind, "device")
        o["port"] = dev.address[1]
        try:
            bus = open_bus(
                BusSpec("ecat-udp", {k: v for k, v in o.items() if k != "serve"}, spec.text),
                kind,
                "controller",
            )
            bus.service = dev.serve_and_flush
            bus.enable(timeout_s=float(o.get("enable_timeout_s", 2.0)))
            # from now on each reply waits for the sensors written after the step; one
            # exchange is put in flight so the first read gets the initial sensor values
            dev.defer = True
            bus.write({}, 0.0)
            dev.serve_pending()
        except BaseException:
            dev.close()
            raise
        return bus, dev, dev.serve_pending
    raise ConfigError(
        spec.source, "kind", f"{spec.kind} cannot run in lockstep (use ecat-udp with the emulated slave)"
    )
