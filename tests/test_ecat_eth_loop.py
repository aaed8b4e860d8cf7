"""`grc-hil run` over soem: (pysoem) against `grc-hil emulate` over ecat-eth: on a veth pair:
the loop closes and tracks as well as over ecat-udp at the same rate."""

import pytest
from rig import MAX_AGE_PERIODS, SAFETY, SLAVE_WATCHDOG_MS, check_tracking, closed_loop, errors, free_udp_port
from vethrig import needs_veth, veth_pair

pytest.importorskip("pysoem")

RATE, SECONDS = 200, 4.0


def soem_loop(tmp_path, **kw):
    with veth_pair() as (master, slave, _):
        return closed_loop(
            tmp_path,
            f"ecat-eth:ifname={slave},watchdog_ms={SLAVE_WATCHDOG_MS}",
            f"soem:ifname={master},timeout_ms=20",
            rate=RATE,
            seconds=SECONDS,
            max_age_periods=MAX_AGE_PERIODS,
            lost_streak=SAFETY["lost_streak"],
            **kw,
        )


@needs_veth
@pytest.mark.slow
def test_daemon_over_soem_tracks_as_well_as_over_ecat_udp(tmp_path, capsys):
    (tmp_path / "soem").mkdir()
    summary, states = soem_loop(tmp_path / "soem")
    check_tracking(summary, states, RATE, SECONDS)
    soem_rms, soem_med = errors(capsys.readouterr().out)
    port = free_udp_port()
    bus = f"ecat-udp:host=127.0.0.1,port={port}"
    (tmp_path / "udp").mkdir()
    summary, states = closed_loop(
        tmp_path / "udp",
        f"{bus},watchdog_ms={SLAVE_WATCHDOG_MS}",
        bus + ",timeout_ms=20",
        rate=RATE,
        seconds=SECONDS,
        max_age_periods=MAX_AGE_PERIODS,
        lost_streak=SAFETY["lost_streak"],
    )
    check_tracking(summary, states, RATE, SECONDS)
    udp_rms, udp_med = errors(capsys.readouterr().out)
    print(
        f"ground-speed error, RMS / median: soem over ecat-eth {soem_rms:.2f} / {soem_med:.2f}, "
        f"ecat-udp {udp_rms:.2f} / {udp_med:.2f} cm/s"
    )
    # the same controller on the same plant at the same rate: the bus costs no tracking
    # (medians: a host stall in either run makes RMS excursions that say nothing of the bus)
    assert soem_med <= 1.5 * udp_med + 0.3, (soem_med, udp_med, soem_rms, udp_rms)
