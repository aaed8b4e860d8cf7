"""`grc-hil check CONFIG`: worst-case CAN bus load per bus from the DBC messages of each axis."""

from __future__ import annotations

import glob
import json
import os

import cantools
import pytest
import yaml

from grc_hil.analysis.busload import classical_bits, fd_bits
from grc_hil.cli import main
from grc_hil.data import data_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "systemd", "grc-hil.yaml")


def test_classical_frame_bits_match_the_published_worst_case():
    # Davis et al. 2007, eq. (1): 8 data bytes take 135 bits (11-bit id) and 160 (29-bit)
    assert classical_bits(8) == 135
    assert classical_bits(8, extended=True) == 160
    assert classical_bits(0) == 55
    assert [classical_bits(n) for n in range(9)] == sorted(classical_bits(n) for n in range(9))


def test_fd_frame_bits_grow_with_the_crc_and_payload():
    a8, d8 = fd_bits(8)
    a16, d16 = fd_bits(16)
    a20, d20 = fd_bits(20)
    assert a8 == a16 == a20  # the arbitration phase does not depend on the payload
    assert d16 - d8 >= 64 and d20 - d16 >= 32 + 4  # 17-bit CRC up to 16 bytes, 21 above
    a_ext, _ = fd_bits(8, extended=True)
    assert a_ext > a8


def _config(tmp_path, axes, rate=1000):
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({"node": "t", "loop": {"rate_hz": rate}, "axes": axes}))
    return str(path)


def _pmsm(i, bus):
    return {"name": f"a{i}", "profile": "pmsm_linear_eda", "bus": f"{bus},id_offset={16 * i}"}


def test_shipped_example_config_fits_its_buses(capsys):
    assert main(["check", EXAMPLE, "--json"]) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["ok"] and doc["buses"]
    for b in doc["buses"]:
        assert 0 < b["load"] < 0.70, b
    assert out.err == ""


def test_three_pmsm_axes_at_1khz_on_one_classical_bus_are_refused(tmp_path, capsys):
    bus = "socketcan:channel=can0,bitrate=1000000"
    cfg = _config(tmp_path, [_pmsm(i, bus) for i in range(3)])
    assert main(["check", cfg, "--json"]) == 2
    out = capsys.readouterr()
    doc = json.loads(out.out)
    (b,) = doc["buses"]
    assert not doc["ok"] and b["bus"] == "socketcan:can0"
    # 3 axes × 6 frames of 135 bits per 1 ms at 1 Mbit/s
    assert b["load"] == pytest.approx(3 * 6 * 135e-6 * 1000)
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "over 100 %" in lines[0] and "socketcan:can0" in lines[0]
    assert main(["check", cfg]) == 2  # human output too
    assert "243.0 %" in capsys.readouterr().out


def test_one_pmsm_axis_on_classical_can_warns(tmp_path, capsys):
    cfg = _config(tmp_path, [_pmsm(0, "socketcan:channel=can0,bitrate=1000000")])
    assert main(["check", cfg]) == 0
    out = capsys.readouterr()
    assert "81.0 %" in out.out
    assert "warning" in out.err and "over 70 %" in out.err


def test_half_the_bitrate_doubles_the_load_and_fd_relieves_it(tmp_path, capsys):
    loads = {}
    for key, bus in {
        "1M": "socketcan:channel=can0,bitrate=1000000",
        "500k": "socketcan:channel=can0,bitrate=500000",
        "fd": "socketcan:channel=can0,fd=true,bitrate=1000000,data_bitrate=5000000",
        "fd-nobrs": "socketcan:channel=can0,fd=true,bitrate=1000000,data_bitrate=5000000,brs=false",
    }.items():
        main(["check", _config(tmp_path, [_pmsm(0, bus)], rate=250), "--json"])
        loads[key] = json.loads(capsys.readouterr().out)["buses"][0]["load"]
    assert loads["500k"] == pytest.approx(2 * loads["1M"])
    assert loads["fd"] < loads["1M"] / 3
    assert loads["fd"] < loads["fd-nobrs"]


def test_axes_on_separate_buses_and_assumed_bitrate(tmp_path, capsys):
    cfg = _config(tmp_path, [_pmsm(0, "socketcan:channel=can0"), _pmsm(1, "socketcan:channel=can1")])
    assert main(["check", cfg, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [b["bus"] for b in doc["buses"]] == ["socketcan:can0", "socketcan:can1"]
    assert all(b["assumed"] and b["load"] == pytest.approx(0.81) for b in doc["buses"])


def test_conflicting_bitrates_on_one_bus_are_one_line(tmp_path, capsys):
    cfg = _config(
        tmp_path,
        [
            _pmsm(0, "socketcan:channel=can0,bitrate=1000000"),
            _pmsm(1, "socketcan:channel=can0,bitrate=500000"),
        ],
    )
    assert main(["check", cfg]) == 2
    err = capsys.readouterr().err
    assert "axes[1].bus" in err and "bitrate" in err and len(err.strip().splitlines()) == 1


def test_a_j1939_joystick_counts_at_its_dbc_cycle_time(tmp_path, capsys):
    wheel = {
        "name": "wheel",
        "profile": "hda_wheel_motor",
        "bus": "socketcan:channel=can0,bitrate=250000",
        "reference": {
            "kind": "joystick",
            "source": {
                "kind": "j1939",
                "bus": "socketcan:channel=can0,bitrate=250000",
                "source_address": 0x13,
            },
            "axis": "y",
        },
    }
    assert main(["check", _config(tmp_path, [wheel], rate=100), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)["buses"][0]
    js = [m for m in b["messages"] if m["axis"] == "wheel (joystick)"]
    assert [(m["message"], m["rate_hz"], m["extended"]) for m in js] == [("BJM1", 50.0, True)]


def test_a_loop_faster_than_the_dbc_cycle_time_is_noted(tmp_path, capsys):
    cfg = _config(tmp_path, [_pmsm(0, "socketcan:channel=can0,fd=true,data_bitrate=8000000")], rate=2000)
    main(["check", cfg])
    assert "faster than its DBC cycle time 1 ms" in capsys.readouterr().out


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(data_dir("drivers"), "*.dbc"))))
def test_every_dbc_declares_its_cycle_times(path):
    db = cantools.database.load_file(path, strict=True)
    assert db.messages and all(m.cycle_time for m in db.messages), [
        m.name for m in db.messages if not m.cycle_time
    ]


def test_profiles_still_check_beside_a_config(capsys):
    assert main(["check", "pmsm_linear_eda", EXAMPLE, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [p["name"] for p in doc["profiles"]] == ["pmsm_linear_eda"] and doc["buses"]
