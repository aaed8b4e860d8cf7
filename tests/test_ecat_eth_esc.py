"""The emulated ESC without a network: datagrams and working counters through several slaves,
the AL state machine and its status codes, the SII EEPROM interface, the process data
watchdog, CoE segmented transfers and SDO information, and the ESI file against the SII."""

import struct
import threading
import xml.etree.ElementTree as ET

import pytest

from grc_hil.bus.base import Health
from grc_hil.bus.ecat import Datagram, decode_frame, encode_frame
from grc_hil.bus.esc import esc as E
from grc_hil.bus.esc import od as odm
from grc_hil.bus.esc.coe import CoeServer
from grc_hil.bus.esc.device import load_descriptions
from grc_hil.bus.esc.drive import Cia402Application
from grc_hil.bus.esc.esi import build_esi
from grc_hil.bus.esc.esi import main as esi_main
from grc_hil.bus.esc.od import ObjectDictionary
from grc_hil.bus.esc.segment import HOP_NS, parse_frame, process_frame
from grc_hil.bus.esc.sii import (
    CAT_GENERAL,
    CAT_STRINGS,
    CAT_SYNCM,
    build_sii,
    parse_categories,
    parse_strings,
)

ETH = b"\xff" * 6 + b"\x01" * 6 + b"\x88\xa4"


class Clock:
    def __init__(self):
        self.t = 10**9

    def __call__(self):
        return self.t


def segment(n=3, kind="electric_drive", clock=None):
    desc = load_descriptions()[kind]
    out = []
    for k in range(n):
        od = ObjectDictionary(desc)
        app = Cia402Application(od, Health(), threading.Lock())
        esc = E.Esc(desc, build_sii(desc), od, app, **({"clock_ns": clock} if clock else {}))
        esc.set_next(k < n - 1)
        out.append(esc)
    return desc, out


def xfer(slaves, *dgs, t_ns=0):
    """Send datagrams through the slaves (the frame at the first at t_ns); the returned
    datagrams (data, wkc)."""
    frame = bytearray(ETH + encode_frame(list(dgs)))
    _, parsed = parse_frame(frame, len(frame))
    process_frame(slaves, frame, parsed, t_ns)
    return decode_frame(bytes(frame[14:]))


def dg(cmd, adp, ado, data=b"", n=None):
    body = data if n is None else bytes(n)
    return Datagram(cmd, 0, (ado << 16) | (adp & 0xFFFF), body)


def test_working_counters_across_a_segment_of_three():
    _, s = segment(3)
    (r,) = xfer(s, dg(E.BRD, 0, E.REG_TYPE, n=2))
    assert r.wkc == 3 and r.data[0] == 0xE0
    # auto-increment addresses: the n-th slave answers 1 - n
    for k in range(3):
        (r,) = xfer(s, dg(E.APWR, -k, E.REG_STADR, struct.pack("<H", 0x1001 + k)))
        assert r.wkc == 1 and r.address & 0xFFFF == (-k + 3) & 0xFFFF
    a, b, c = xfer(
        s,
        dg(E.FPRD, 0x1002, E.REG_STADR, n=2),
        dg(E.FPRD, 0x7777, E.REG_STADR, n=2),
        dg(E.FPRW, 0x1003, E.REG_ALIAS, b"\x34\x12"),
    )
    assert (a.wkc, a.data) == (1, b"\x02\x10")
    assert b.wkc == 0
    assert c.wkc == 3 and struct.unpack_from("<H", s[2].mem, E.REG_ALIAS)[0] == 0x1234
    # read-only registers keep their value, the write still counts
    (r,) = xfer(s, dg(E.BWR, 0, E.REG_TYPE, b"\x00"))
    assert r.wkc == 3 and all(x.mem[0] == 0xE0 for x in s)
    # DL status: ports 0 and 1 open and communicating except at the end of the line
    st = [struct.unpack_from("<H", x.mem, E.REG_DLSTAT)[0] for x in s]
    assert [v & 0x0F00 for v in st] == [0x0A00, 0x0A00, 0x0600]


def configure_mailbox(s, desc):
    (mo, ms), (mi, mis) = desc.mailbox_out, desc.mailbox_in
    sm = struct.pack("<HHBBBB", mo, ms, 0x26, 0, 1, 0) + struct.pack("<HHBBBB", mi, mis, 0x22, 0, 1, 0)
    (r,) = xfer(s, dg(E.BWR, 0, E.REG_SM0, sm))
    assert r.wkc == len(s)


def al(s, state):
    xfer(s, dg(E.BWR, 0, E.REG_ALCTL, struct.pack("<H", state)))
    return [
        (
            struct.unpack_from("<H", x.mem, E.REG_ALSTAT)[0],
            struct.unpack_from("<H", x.mem, E.REG_ALSTATCODE)[0],
        )
        for x in s
    ]


def test_al_state_machine_refuses_and_acknowledges_with_status_codes():
    desc, s = segment(1)
    assert al(s, E.AL_PREOP) == [(0x11, E.ALERR_INVALID_MBX_CONFIG)]  # no mailbox SMs yet
    assert al(s, E.AL_PREOP) == [(0x11, E.ALERR_INVALID_MBX_CONFIG)]  # no ack: still refused
    configure_mailbox(s, desc)
    assert al(s, E.AL_PREOP | E.AL_ACK) == [(E.AL_PREOP, 0)]
    assert al(s, E.AL_OP) == [(0x12, E.ALERR_INVALID_STATE_CHANGE)]
    assert al(s, E.AL_BOOT | E.AL_ACK) == [(0x12, E.ALERR_BOOT_NOT_SUPPORTED)]
    assert al(s, E.AL_SAFEOP | E.AL_ACK) == [(0x12, E.ALERR_INVALID_OUTPUT_CONFIG)]  # SM2 missing
    assert al(s, E.AL_INIT) == [(0x11, E.ALERR_INVALID_OUTPUT_CONFIG)]  # down is allowed, error kept
    assert E.al_status_text(0x001B) == "sync manager watchdog"


def to_op(s, desc):
    configure_mailbox(s, desc)
    assert al(s, E.AL_PREOP)[0] == (E.AL_PREOP, 0)
    img = desc.image
    sm = struct.pack("<HHBBBB", desc.sm2_start, img.out_size, 0x64, 0, 1, 0)
    sm += struct.pack("<HHBBBB", desc.sm3_start, img.in_size, 0x20, 0, 1, 0)
    xfer(s, dg(E.FPWR, 0, E.REG_SM0 + 16, sm))
    fm = struct.pack("<IHBBHBBB3x", 0, img.out_size, 0, 7, desc.sm2_start, 0, 2, 1)
    fm += struct.pack("<IHBBHBBB3x", img.out_size, img.in_size, 0, 7, desc.sm3_start, 0, 1, 1)
    xfer(s, dg(E.FPWR, 0, E.REG_FMMU0, fm))
    assert al(s, E.AL_SAFEOP)[0] == (E.AL_SAFEOP, 0)
    assert al(s, E.AL_OP)[0] == (E.AL_OP, 0)


def test_process_data_watchdog_drops_to_safeop_with_0x001b_and_the_wkc_shows_it():
    clock = Clock()
    desc, s = segment(1, clock=clock)
    xfer(s, dg(E.APWR, 0, E.REG_STADR, b"\x00\x00"))
    to_op(s, desc)
    img = desc.image
    lrw = Datagram(E.LRW, 1, 0, bytes(img.size))
    assert xfer(s, lrw)[0].wkc == 3
    wd = s[0].watchdog_ns()
    assert wd == 1000 * (0x09C2 + 2) * 40  # reset values: 100 ms
    clock.t += wd // 2
    assert not s[0].check_watchdog() and xfer(s, lrw)[0].wkc == 3
    clock.t += wd + 1  # no outputs for longer than the watchdog
    assert s[0].check_watchdog()
    assert al(s, E.AL_SAFEOP | 0)[0] == (0x14, E.ALERR_SM_WATCHDOG)
    assert s[0].mem[E.REG_WD_STAT_PD] & 1 == 0 and s[0].mem[E.REG_WD_CNT_PD] == 1
    assert xfer(s, lrw)[0].wkc == 1  # SM2 deactivated: inputs only
    assert s[0].app.sm.state == "fault" or s[0].app.sm.state == "fault_reaction_active"
    assert al(s, E.AL_SAFEOP | E.AL_ACK)[0] == (E.AL_SAFEOP, 0)
    assert xfer(s, lrw)[0].wkc == 3


def test_sii_eeprom_interface_reads_the_generated_image():
    desc, s = segment(1)
    xfer(s, dg(E.APWR, 0, E.REG_STADR, b"\x01\x10"))
    (st,) = xfer(s, dg(E.FPRD, 0x1001, E.REG_EEPCTL, n=2))
    assert struct.unpack("<H", st.data)[0] & E.EEP_STAT_R64  # 8-byte reads
    xfer(s, dg(E.FPWR, 0x1001, E.REG_EEPCTL, struct.pack("<HI", 0x0100, 0x0008)))
    (d,) = xfer(s, dg(E.FPRD, 0x1001, E.REG_EEPDAT, n=8))
    assert struct.unpack("<II", d.data) == (desc.vendor_id, desc.product_code)
    # writes need the write enable bit in the same access
    xfer(s, dg(E.FPWR, 0x1001, E.REG_EEPCTL, struct.pack("<HI", 0x0200, 0x0004)))
    (st,) = xfer(s, dg(E.FPRD, 0x1001, E.REG_EEPCTL, n=2))
    assert struct.unpack("<H", st.data)[0] & E.EEP_STAT_CMD_ERROR
    cats = parse_categories(build_sii(desc))
    assert desc.name in parse_strings(cats[CAT_STRINGS])
    assert cats[CAT_GENERAL][5] & 0x03 == 0x03  # SDO and SDO information
    sm0 = struct.unpack_from("<HHBBBB", cats[CAT_SYNCM], 0)
    assert sm0 == (desc.mailbox_out[0], desc.mailbox_out[1], 0x26, 0, 1, 1)


def test_malformed_frame_is_counted_in_the_rx_error_counter():
    frame = bytearray(
        ETH + struct.pack("<H", 30 | 0x1000) + struct.pack("<BBIHH", 7, 0, 0, 200, 0) + bytes(18)
    )
    with pytest.raises(ValueError):
        parse_frame(frame, len(frame))
    _, s = segment(1)
    s[0].count_rx_error()
    (r,) = xfer(s, dg(E.BRD, 0, E.REG_RXERR, n=1))
    assert r.data == b"\x01"
    xfer(s, dg(E.BWR, 0, E.REG_RXERR, b"\x00"))  # a write clears them
    assert s[0].mem[E.REG_RXERR] == 0


def mbx(data, cnt=1):
    return struct.pack("<HHBB", len(data), 0, 0, 0x03 | (cnt << 4)) + data


def sdo(cmd, index=0, sub=0, rest=b""):
    return mbx(struct.pack("<HBHB", 0x2000, cmd, index, sub) + rest)


def test_coe_segmented_download_and_upload_with_toggles_and_aborts():
    desc = load_descriptions()["electric_drive"]
    od = ObjectDictionary(desc)
    c = CoeServer(od, 128, 128, lambda: E.AL_PREOP)
    payload = bytes(range(256)) + b"tail"
    first = payload[: 128 - 16]
    (r,) = c.handle(sdo(0x21, 0x2FFE, 0, struct.pack("<I", len(payload)) + first))
    assert r[8] == 0x60
    rest, toggle = payload[len(first) :], 0
    while rest:
        seg, rest = rest[:100], rest[100:]
        (r,) = c.handle(mbx(struct.pack("<HB", 0x2000, toggle | (0 if rest else 1)) + seg))
        assert r[8] == 0x20 | toggle
        toggle ^= 0x10
    assert od.get(0x2FFE) == payload
    (r,) = c.handle(sdo(0x40, 0x2FFE, 0, bytes(4)))
    assert r[8] == 0x41 and struct.unpack_from("<I", r, 12)[0] == len(payload)
    got = bytearray(r[16 : 6 + struct.unpack_from("<H", r, 0)[0]])
    toggle = 0
    while True:
        (r,) = c.handle(mbx(struct.pack("<HB", 0x2000, 0x60 | toggle) + bytes(7)))
        n = struct.unpack_from("<H", r, 0)[0] - 3
        if r[8] & 1 and n == 7:
            n -= (r[8] >> 1) & 7
        got += r[9 : 9 + n]
        toggle ^= 0x10
        if r[8] & 1:
            break
    assert bytes(got) == payload
    # a repeated toggle aborts (0x05030000); an abort is an SDO request (service 2)
    c.handle(sdo(0x40, 0x2FFE, 0, bytes(4)))
    (r,) = c.handle(mbx(struct.pack("<HB", 0x2000, 0x70) + bytes(7)))
    assert struct.unpack_from("<H", r, 6)[0] >> 12 == 2 and r[8] == 0x80
    assert struct.unpack_from("<I", r, 12)[0] == odm.ABORT_TOGGLE
    # expedited write of a read-only object, and PDO mapping rules (ETG.1020)
    (r,) = c.handle(sdo(0x2B, 0x6041, 0, b"\x00\x00\x00\x00"))
    assert struct.unpack_from("<I", r, 12)[0] == odm.ABORT_READ_ONLY
    (r,) = c.handle(sdo(0x23, 0x1A00, 1, struct.pack("<I", 0x60410010)))
    assert struct.unpack_from("<I", r, 12)[0] == odm.ABORT_SUBINDEX0_NOT_ZERO
    (r,) = c.handle(sdo(0x2F, 0x1A00, 0, b"\x00\x00\x00\x00"))
    assert r[8] == 0x60
    (r,) = c.handle(sdo(0x23, 0x1A00, 1, struct.pack("<I", 0x60400010)))  # an RxPDO object
    (r,) = c.handle(sdo(0x2F, 0x1A00, 0, b"\x01\x00\x00\x00"))
    assert struct.unpack_from("<I", r, 12)[0] == odm.ABORT_NOT_MAPPABLE


def test_sdo_information_object_list_is_fragmented_to_the_mailbox():
    desc = load_descriptions()["electric_drive"]
    od = ObjectDictionary(desc)
    c = CoeServer(od, 32, 32, lambda: E.AL_PREOP)
    replies = c.handle(mbx(struct.pack("<HBBHH", 0x8000, 0x01, 0, 0, 1)))
    assert len(replies) > 2
    frags = [struct.unpack_from("<H", r, 10)[0] for r in replies]
    assert frags == list(range(len(replies) - 1, -1, -1))
    assert all(r[8] & 0x80 for r in replies[:-1]) and not replies[-1][8] & 0x80
    data = b"".join(r[12 : 6 + struct.unpack_from("<H", r, 0)[0]] for r in replies)
    listed = struct.unpack(f"<{len(data) // 2}H", data)
    assert listed[0] == 1 and list(listed[1:]) == sorted(od.objects)


def test_esi_file_is_current_and_names_what_the_sii_says():
    assert esi_main(["--check"]) == 0, "drivers/grc_hil_esi.xml: python -m grc_hil.bus.esc.esi --write"
    root = ET.fromstring(build_esi().split("\n", 2)[2])
    descs = load_descriptions()
    vendor = int(root.find("Vendor/Id").text[2:], 16)
    devices = root.findall("Descriptions/Devices/Device")
    assert len(devices) == len(descs)
    for dev, desc in zip(devices, descs.values()):
        sii = build_sii(desc)
        assert vendor == struct.unpack_from("<I", sii, 0x10)[0]
        t = dev.find("Type")
        assert int(t.get("ProductCode")[2:], 16) == struct.unpack_from("<I", sii, 0x14)[0]
        assert dev.find("Name").text == desc.name
        rx = [int(e.find("Index").text[2:], 16) for e in dev.findall("RxPdo/Entry")]
        tx = [int(e.find("Index").text[2:], 16) for e in dev.findall("TxPdo/Entry")]
        assert rx == [e.index for e in desc.image.outputs] and tx == [e.index for e in desc.image.inputs]
        objs = {int(o.find("Index").text[2:], 16) for o in dev.findall("Profile/Dictionary/Objects/Object")}
        assert objs == set(ObjectDictionary(desc).objects)


def _preop_with_mailbox(addr=0x1001):
    desc, s = segment(1)
    xfer(s, dg(E.APWR, 0, E.REG_STADR, struct.pack("<H", addr)))
    configure_mailbox(s, desc)
    assert al(s, E.AL_PREOP) == [(E.AL_PREOP, 0)]
    return desc, s


def _request(s, desc, addr, mbx_bytes):
    start, size = desc.mailbox_out
    (r,) = xfer(s, dg(E.FPWR, addr, start, mbx_bytes.ljust(size, b"\x00")))
    return r.wkc


def _read_sm1(s, desc, addr):
    start, size = desc.mailbox_in
    (r,) = xfer(s, dg(E.FPRD, addr, start, n=size))
    return r.wkc, r.data


def _repeat(s, addr):
    """SOEM's ecx_mbxreceive after a lost mailbox: toggle the repeat request (0x080E bit 1,
    written with the status as one word at 0x080D), then poll the repeat ack (0x080F bit 1)."""
    (st,) = xfer(s, dg(E.FPRD, addr, E.REG_SM0 + 8 + 5, n=2))
    word = struct.unpack("<H", st.data)[0] ^ 0x0200
    (w,) = xfer(s, dg(E.FPWR, addr, E.REG_SM0 + 8 + 5, struct.pack("<H", word)))
    (ack,) = xfer(s, dg(E.FPRD, addr, E.REG_SM0 + 8 + 7, n=1))
    return w.wkc, (word >> 8) & 0x02, ack.data[0] & 0x02


def _sm1_full(s, addr):
    (st,) = xfer(s, dg(E.FPRD, addr, E.REG_SM0 + 8 + 5, n=1))
    return bool(st.data[0] & 0x08)


def test_mailbox_repeat_request_offers_the_lost_response_again_and_acknowledges():
    addr = 0x1001
    desc, s = _preop_with_mailbox(addr)
    assert _request(s, desc, addr, sdo(0x40, 0x1018, 1, bytes(4))) == 1
    assert _sm1_full(s, addr)
    wkc, first = _read_sm1(s, desc, addr)
    assert wkc == 1 and struct.unpack_from("<I", first, 12)[0] == desc.vendor_id
    assert not _sm1_full(s, addr)
    assert _read_sm1(s, desc, addr)[0] == 0  # read: the mailbox is empty, the read does not count
    # the master lost that frame: it asks for a repeat; the slave acknowledges (the ack bit
    # follows the request bit) and puts the same response into SM1 again
    wkc, req, ack = _repeat(s, addr)
    assert wkc == 1 and req == 0x02 and ack == req
    assert _sm1_full(s, addr)
    assert _read_sm1(s, desc, addr) == (1, first)
    # a second repeat toggles the bit back, and is answered the same way
    wkc, req, ack = _repeat(s, addr)
    assert wkc == 1 and req == 0 and ack == 0
    assert _read_sm1(s, desc, addr) == (1, first)
    assert _read_sm1(s, desc, addr)[0] == 0


def test_mailbox_repeat_with_a_newer_response_waiting_loses_neither():
    addr = 0x1001
    desc, s = _preop_with_mailbox(addr)
    _request(s, desc, addr, sdo(0x40, 0x1018, 1, bytes(4)))
    _, vendor = _read_sm1(s, desc, addr)
    _request(
        s,
        desc,
        addr,
        sdo(
            0x40,
            0x1018,
            2,
            bytes(4),
        ),
    )
    assert _sm1_full(s, addr)  # the product code's response waits in SM1, unread
    wkc, req, ack = _repeat(s, addr)
    assert wkc == 1 and ack == req == 0x02
    # first the repeated response, then the one that was waiting, in that order
    wkc1, again = _read_sm1(s, desc, addr)
    wkc2, product = _read_sm1(s, desc, addr)
    assert (wkc1, again) == (1, vendor) and wkc2 == 1
    assert struct.unpack_from("<I", product, 12)[0] == desc.product_code
    assert _read_sm1(s, desc, addr)[0] == 0


def test_mailbox_repeat_before_any_response_only_acknowledges():
    addr = 0x1001
    desc, s = _preop_with_mailbox(addr)
    wkc, req, ack = _repeat(s, addr)
    assert wkc == 1 and ack == req == 0x02  # acknowledged, so the master does not wait forever
    assert not _sm1_full(s, addr) and _read_sm1(s, desc, addr)[0] == 0


def test_dc_system_time_difference_against_the_distributed_reference_time():
    clock = Clock()
    _, s = segment(2, clock=clock)
    for k in range(2):
        xfer(s, dg(E.APWR, -k, E.REG_STADR, struct.pack("<H", 0x1001 + k)))
    # what SOEM's config_dc leaves behind: offsets, and the second slave's one-hop delay
    xfer(s, dg(E.FPWR, 0x1001, E.REG_DCSYSOFFSET, struct.pack("<Q", 5_000_000)))
    xfer(s, dg(E.FPWR, 0x1002, E.REG_DCSYSOFFSET, struct.pack("<Q", 7_000_000)))
    xfer(s, dg(E.FPWR, 0x1002, E.REG_DCSYSDELAY, struct.pack("<I", 400)))

    def diff(slave):
        (r,) = xfer(s, dg(E.FPRD, 0x1002 if slave else 0x1001, E.REG_DCSYSDIFF, n=4))
        v = struct.unpack("<I", r.data)[0]
        return -(v & 0x7FFFFFFF) if v & 0x80000000 else v

    # the reference clock's time, read by an FRMW as the frame passes it and written to
    # the next: the second slave's local copy (offset 2 ms later, delay added) minus the
    # received time plus the delay
    clock.t += 1000  # 1 us after the ESCs' power-on
    (r,) = xfer(s, dg(E.FRMW, 0x1001, E.REG_DCSYSTIME, n=8), t_ns=clock.t)
    ref = struct.unpack("<Q", r.data)[0]
    assert r.wkc == 2 and ref == 1000 + 5_000_000
    # the frame reaches the second slave one hop later
    assert diff(1) == (1000 + HOP_NS + 7_000_000 + 400) - (ref + 400)
    # a received time ahead of the local copy sets bit 31
    xfer(s, dg(E.FPWR, 0x1002, E.REG_DCSYSTIME, struct.pack("<Q", 9_000_000)), t_ns=clock.t)
    assert diff(1) == (1000 + HOP_NS + 7_000_000 + 400) - (9_000_000 + 400)
