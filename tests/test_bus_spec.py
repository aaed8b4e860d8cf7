"""Bus specs: parsing, device lookup, clear errors."""

import pytest

from grc_hil.bus import open_bus, open_lockstep_pair, parse_spec
from grc_hil.bus.can import CanBus, CanDevice
from grc_hil.bus.inproc import InprocBus, InprocDevice, release
from grc_hil.bus.spec import device_files
from grc_hil.errors import ConfigError, InputError


def test_python_can_interfaces_by_name_with_typed_kwargs():
    s = parse_spec("socketcan:channel=vcan0,fd=true")
    assert s.kind == "can" and s.options == {"interface": "socketcan", "channel": "vcan0", "fd": True}
    s = parse_spec("pcan:channel=PCAN_USBBUS1,bitrate=500000")
    assert s.options["bitrate"] == 500000 and s.options["interface"] == "pcan"
    s = parse_spec("kvaser:channel=0,id_offset=0x10")
    assert s.options == {"interface": "kvaser", "channel": 0, "id_offset": 16}
    s = parse_spec("can:interface=virtual,channel=grc0")
    assert s.kind == "can" and s.options["channel"] == "grc0"


def test_ecat_and_inproc_specs():
    s = parse_spec("ecat-udp:host=127.0.0.1,port=34980,timeout_ms=5")
    assert s.kind == "ecat-udp" and s.options == {"host": "127.0.0.1", "port": 34980, "timeout_ms": 5}
    assert parse_spec("pysoem:ifname=eth0").options == {"ifname": "eth0"}
    assert parse_spec("inproc").kind == "inproc"


def test_mapping_form_from_a_profile():
    s = parse_spec(
        {"kind": "can", "interface": "virtual", "channel": "grc0", "dbc": "drivers/electric_drive.dbc"}
    )
    assert s.kind == "can" and s.options["interface"] == "virtual"
    assert parse_spec({"interface": "virtual"}).kind == "can"
    assert parse_spec({"kind": "ecat-udp", "port": 0}).options["port"] == 0


@pytest.mark.parametrize(
    "spec, key, words",
    [
        ("bogus:channel=x", "kind", "unknown bus kind 'bogus'"),
        ("virtual:channel", "channel", "expected KEY=VALUE"),
        ("virtual:channel=a,channel=b", "channel", "given twice"),
        ("ecat-udp:port=abc", "port", "must be an integer"),
        ("ecat-udp:port=70000", "port", "0..65535"),
        ("ecat-udp:timeout_ms=0", "timeout_ms", "> 0"),
        ("socketcan:fd=maybe", "fd", "true or false"),
        ("udp_multicast:channel=x", "interface", "not supported"),
        ("can:channel=x", "interface", "needs interface"),
        ("can:interface=nosuch", "interface", "unknown python-can interface"),
        ("", "", "empty bus spec"),
        ("virtual:a=1,,b=2", "", "empty item"),
    ],
)
def test_bad_specs_name_what_is_wrong(spec, key, words):
    with pytest.raises(ConfigError) as ei:
        parse_spec(spec)
    assert ei.value.path == key
    assert words in str(ei.value)


def test_bad_mapping_specs():
    with pytest.raises(ConfigError, match="kind"):
        parse_spec({"channel": "x"})
    with pytest.raises(ConfigError, match="string or a mapping"):
        parse_spec(42)


def test_device_kinds_and_aliases_resolve_to_shipped_files():
    s = parse_spec("virtual")
    for kind in ("electric_drive", "pmsm_linear", "universal_motor"):
        assert device_files(kind, s, "t")["dbc"].endswith("electric_drive.dbc")
    assert device_files("hda_motor_valve", s, "t")["image"].endswith("cia402_valve.yaml")
    assert device_files("pda", s, "t")["dbc"].endswith("pneumatic_valve.dbc")
    fd = device_files("electric_drive", parse_spec("virtual:fd=true"), "t")
    assert fd["dbc"].endswith("electric_drive_fd.dbc")
    with pytest.raises(ConfigError, match="unknown device kind 'toaster'"):
        device_files("toaster", s, "t")
    with pytest.raises(ConfigError, match="file not found"):
        device_files("electric_drive", parse_spec("virtual:dbc=nope.dbc"), "t")


def test_open_bus_both_sides_on_virtual():
    b = open_bus("virtual:channel=spec-t1", "electric_drive", "controller")
    d = open_bus("virtual:channel=spec-t1", "electric_drive", side="device")
    try:
        assert isinstance(b, CanBus) and isinstance(d, CanDevice)
        b.write({"u_d": 1.0, "u_q": 2.0}, 0.0)
        assert d.read_commands(0.0)["u_q"].value == 2.0
    finally:
        b.close()
        d.close()


def test_open_bus_rejects_bad_side_and_missing_device():
    with pytest.raises(InputError, match="side"):
        open_bus("virtual", "electric_drive", "plant")
    with pytest.raises(ConfigError, match="needs a DBC"):
        open_bus("virtual:channel=x", None)
    with pytest.raises(ConfigError, match="process image"):
        open_bus("ecat-udp:port=0", None)
    with pytest.raises(ConfigError, match="unknown key"):
        open_bus("ecat-udp:port=0,colour=red", "electric_drive")


def test_unopenable_interface_is_an_input_error():
    # the kernel here has no CAN: socketcan fails to open, with a clear message
    with pytest.raises(InputError, match="cannot open CAN interface 'socketcan'"):
        open_bus("socketcan:channel=nosuchcan0", "electric_drive")


def test_inproc_named_links_connect_separately_opened_sides():
    try:
        b = open_bus("inproc:name=axis7", None, "controller")
        d = open_bus("inproc:name=axis7", None, "device")
        other = open_bus("inproc:name=axis8", None, "device")
        assert isinstance(b, InprocBus) and isinstance(d, InprocDevice)
        b.write({"valve": 1.5}, 0.1)
        assert d.read_commands(0.2)["valve"].value == 1.5
        assert other.read_commands(0.2) == {}
    finally:
        release("axis7")
        release("axis8")


def test_lockstep_pairs_get_private_channels():
    b1, d1, s1 = open_lockstep_pair(None, "virtual", "electric_drive")
    b2, d2, _s2 = open_lockstep_pair(None, "virtual", "electric_drive")
    try:
        assert s1 is None
        d1.write_sensors({"position": 0.25}, 0.0)
        assert b1.read(0.0)["position"].value == pytest.approx(0.25)
        assert b2.read(0.0) == {}
    finally:
        for x in (b1, d1, b2, d2):
            x.close()


def test_pysoem_guard():
    try:
        import pysoem  # noqa: F401

        pytest.skip("pysoem is installed; the guard only matters without it")
    except ImportError:
        pass
    with pytest.raises(InputError, match=r"pip install grc-hil\[ethercat\]"):
        open_bus("pysoem:ifname=eth0", "electric_drive")
