"""Bad input found early and said in one line: plot paths, config typos, profile typos."""

from __future__ import annotations

import time

import pytest
import yaml

from grc_hil.cli import main


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


def test_plot_into_a_missing_directory_is_refused_before_the_sim(tmp_path, capsys):
    target = tmp_path / "missing" / "x.png"
    t0 = time.perf_counter()
    # a 60 s simulation would take seconds: the refusal must come before it runs
    code = main(["sim", "pmsm_linear_eda", "--duration", "60", "--plot", str(target)])
    wall = time.perf_counter() - t0
    err = _one_line(capsys)
    assert code == 2
    assert str(target.parent) in err and ("no such directory" in err or "does not exist" in err)
    assert not target.parent.exists()
    print(f"refused after {wall:.3f} s")


def test_plot_with_an_unknown_suffix_is_refused(tmp_path, capsys):
    assert main(["sim", "pmsm_linear_eda", "--plot", str(tmp_path / "x.txt")]) == 2
    assert ".png" in _one_line(capsys)


@pytest.mark.slow  # `sim --plot` forks the plotting process
def test_plot_into_an_existing_directory_is_written(tmp_path, capsys):
    target = tmp_path / "x.png"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.2", "--plot", str(target)]) == 0
    assert target.stat().st_size > 1000


def _config(tmp_path, loop=None, axis=None) -> str:
    raw = {
        "node": "rig",
        "loop": loop or {"rate_hz": 100},
        "axes": [{"name": "a", "profile": "pmsm_linear_eda", "bus": "inproc", **(axis or {})}],
    }
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def test_loop_key_typo_names_the_key_the_known_keys_and_the_nearest(tmp_path, capsys):
    path = _config(tmp_path, loop={"rate_hz": 100, "overun": "skip"})
    assert main(["run", path, "--duration", "0.1"]) == 2
    err = _one_line(capsys)
    assert f"{path}: loop.overun: unknown key 'overun'" in err
    assert "'rate_hz'" in err and "'catch_up_max'" in err  # the known keys
    assert err.endswith("did you mean 'overrun'?")
    assert "__init__" not in err


def test_axis_key_typo_suggests_the_nearest(tmp_path, capsys):
    path = _config(tmp_path, axis={"controler": "pid"})
    assert main(["run", path, "--duration", "0.1"]) == 2
    err = _one_line(capsys)
    assert "axes[0].controler: unknown key" in err and err.endswith("did you mean 'controller'?")


def test_far_typo_gets_no_suggestion(tmp_path, capsys):
    path = _config(tmp_path, loop={"rate_hz": 100, "zzzz": 1})
    assert main(["run", path, "--duration", "0.1"]) == 2
    err = _one_line(capsys)
    assert "loop.zzzz: unknown key" in err and "did you mean" not in err


def test_profile_typo_suggests_the_nearest_shipped_name(capsys):
    assert main(["sim", "pmsm_linera_eda"]) == 2
    err = _one_line(capsys)
    assert "no such profile" in err and err.endswith("did you mean 'pmsm_linear_eda'?")
    assert main(["check", "hda_cylindre.yaml"]) == 2
    assert _one_line(capsys).endswith("did you mean 'hda_cylinder'?")


def test_profile_key_typo_in_a_profile_suggests_the_nearest(tmp_path, capsys):
    from grc_hil.config.profile import resolve

    raw = yaml.safe_load(open(resolve("pda_cylinder")).read())
    raw["refrence"] = dict(raw["reference"])
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert main(["check", str(path)]) == 2
    err = _one_line(capsys)
    assert "refrence: unknown key" in err and "did you mean 'reference'?" in err


@pytest.mark.parametrize(
    "profile,expect",
    [
        ("pmsm_linear_ed", "did you mean 'pmsm_linear_eda'?"),
        ("hda_cylinder_x.yaml", "did you mean 'hda_cylinder'?"),
    ],
)
def test_bad_profile_in_a_config_names_the_config_key(tmp_path, capsys, profile, expect):
    path = _config(tmp_path, axis={"profile": profile})
    assert main(["run", path, "--duration", "0.1"]) == 2
    err = _one_line(capsys)
    assert err.startswith(f"grc-hil run: error: {path}: axes[0].profile: {profile}: no such profile")
    assert err.endswith(expect)


def test_invalid_profile_file_in_a_config_names_both_files(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nkind: hda_cylinder\n")
    path = _config(tmp_path, axis={"profile": "bad.yaml"})
    assert main(["run", path, "--duration", "0.1"]) == 2
    err = _one_line(capsys)
    assert f"{path}: axes[0].profile: " in err and str(bad) in err


def _exit_code(argv) -> int:
    """main's return value, or the code a parser error exits with."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


@pytest.mark.parametrize(
    "argv,expect",
    [
        (["sim", "pmsm_linear_eda", "--controller", "foo"], "invalid choice: 'foo'"),
        (["sim", "pmsm_linear_eda", "--duration", "abc"], "--duration"),
        (["tune", "pmsm_linear_eda", "--controller", "grc"], "invalid choice: 'grc'"),
        (["sim"], "profile"),
        (["reproduce", "--only", "exp3"], "invalid choice: 'exp3'"),
    ],
)
def test_a_bad_argument_is_one_line_and_exit_2(argv, expect, capsys):
    assert _exit_code(argv) == 2
    err = _one_line(capsys)
    assert err.startswith(f"grc-hil {argv[0]}: error: ") and expect in err
    assert f"grc-hil {argv[0]} --help" in err  # where the usage is


@pytest.mark.parametrize(
    "argv",
    [
        ["sim", "universal_motor_eda", "--duration", "0.01", "--seed", "-1"],
        ["tune", "universal_motor_eda", "--controller", "pid", "--budget", "1", "--seed", "-1"],
        ["advise", "universal_motor_eda", "--no-refine", "--seed", "-3"],
        ["emulate", "universal_motor_eda", "--bus", "inproc", "--duration", "0.01", "--seed", "-1"],
        ["sim", "universal_motor_eda", "--seed", "1.5"],
    ],
)
def test_a_negative_or_fractional_seed_is_refused(argv, capsys):
    assert _exit_code(argv) == 2
    err = _one_line(capsys)
    assert "--seed" in err and "non-negative integer" in err


@pytest.mark.parametrize(
    "argv,expect",
    [
        (["advise", "universal_motor_eda", "--no-refine", "--rate", "inf"], "--rate"),
        (["advise", "universal_motor_eda", "--no-refine", "--rate", "1e6"], "--rate"),
        (
            ["emulate", "universal_motor_eda", "--bus", "inproc", "--duration", "0.01", "--rate", "0"],
            "--rate",
        ),
        (
            ["emulate", "universal_motor_eda", "--bus", "inproc", "--duration", "0.01", "--rate", "inf"],
            "--rate",
        ),
        (
            [
                "emulate",
                "universal_motor_eda",
                "--bus",
                "inproc",
                "--duration",
                "0.01",
                "--watchdog-ms",
                "nan",
            ],
            "--watchdog-ms",
        ),
    ],
)
def test_a_rate_or_watchdog_out_of_bounds_is_refused(argv, expect, capsys):
    assert _exit_code(argv) == 2
    err = _one_line(capsys)
    assert err.startswith(f"grc-hil {argv[0]}: error: {expect}")


@pytest.mark.parametrize(
    "loop,realtime,key",
    [
        ({"rate_hz": -1}, None, "loop.rate_hz"),
        ({"rate_hz": 100, "overun": "skip"}, None, "loop.overun"),
        ({"rate_hz": 100, "spin_s": 0.5}, None, "loop.spin_s"),
        ({"rate_hz": 100, "overrun": "later"}, None, "loop.overrun"),
        ({"rate_hz": 100}, {"policy": "fast"}, "realtime.policy"),
        ({"rate_hz": 100}, {"gcc": "idle"}, "realtime.gcc"),
    ],
)
def test_check_refuses_the_loop_and_realtime_settings_run_refuses(tmp_path, capsys, loop, realtime, key):
    """`check CONFIG` says OK only to a config `run` takes: the same loop and realtime
    validation, and both name the config file and the key."""
    path = _config(tmp_path, loop=loop)
    if realtime is not None:
        raw = yaml.safe_load(open(path))
        raw["realtime"] = realtime
        open(path, "w").write(yaml.safe_dump(raw))
    for cmd in (["check", path], ["run", path, "--duration", "0.1"]):
        assert main(cmd) == 2, cmd
        err = _one_line(capsys)
        assert err.startswith(f"grc-hil {cmd[0]}: error: {path}: {key}: "), err


@pytest.mark.parametrize("name", ["x/**", "a b", "w*", "q?", "$x", "#1", "x:1", "a+b", "ä"])
def test_an_axis_name_that_is_no_plain_key_is_refused(tmp_path, capsys, name):
    """An axis name is a segment of its Zenoh keys and MCAP topics (grc/<node>/<axis>/state):
    `x/**` would publish on a wildcard that other axes' subscribers match."""
    path = _config(tmp_path, axis={"name": name})
    for cmd in (["check", path], ["run", path, "--duration", "0.1"]):
        assert main(cmd) == 2
        err = _one_line(capsys)
        assert f"{path}: axes[0].name: expected a plain name" in err and repr(name) in err


@pytest.mark.slow  # a child process
def test_output_into_a_closed_pipe_ends_quietly():
    """`grc-hil check PROFILE | head -1`: the reader goes away; no traceback on stderr."""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)  # every write to stdout fails with EPIPE
    try:
        p = subprocess.run(
            [sys.executable, "-m", "grc_hil.cli", "check", "pmsm_linear_eda"],
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    finally:
        os.close(w)
    assert "Traceback" not in p.stderr and "BrokenPipeError" not in p.stderr, p.stderr
    assert p.stderr == "" and p.returncode == 1


def test_a_config_with_an_unadvised_profile_says_to_run_advise(tmp_path, capsys):
    """`scale: auto` in a config's profile: `check` and `run` say which axis and states have
    no scale and the `advise` line that chooses them (as `check PROFILE` does)."""
    from grc_hil.config.profile import resolve

    raw = yaml.safe_load(open(resolve("universal_motor_eda")).read())
    for st in raw["states"].values():
        st["scale"] = "auto"
    prof = tmp_path / "um_auto.yaml"
    prof.write_text(yaml.safe_dump(raw))
    path = _config(tmp_path, loop={"rate_hz": 1000}, axis={"profile": str(prof)})
    assert main(["check", path]) == 0
    err = capsys.readouterr().err
    line = next(ln for ln in err.splitlines() if "advise" in ln)
    assert line.startswith(f"grc-hil check: warning: {path}: axes[0].profile: ")
    assert "x1, x2, x3 have no scale (scale: auto)" in line and f"grc-hil advise {prof}" in line
    assert main(["check", path, "--json"]) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert any("scale: auto" in w for w in doc["warnings"])
    # `run` says it too, before the loop starts (inproc: no device, the axis waits in INIT)
    assert main(["run", path, "--duration", "0.05"]) == 0
    err = capsys.readouterr().err
    assert any("scale: auto" in ln and "axes[0].profile" in ln and "WARNING" in ln for ln in err.splitlines())


@pytest.mark.parametrize("node", ["rig+1", "rig:1", "-rig"])
def test_check_refuses_a_node_name_the_zenoh_publisher_refuses(tmp_path, capsys, node):
    """One rule for node names, the Zenoh publisher's: `check` said OK to `rig+1`, which
    `run` then refused without naming the config file."""
    path = _config(tmp_path)
    raw = yaml.safe_load(open(path))
    raw["node"] = node
    open(path, "w").write(yaml.safe_dump(raw))
    for cmd in (["check", path], ["run", path, "--duration", "0.1"]):
        assert main(cmd) == 2
        err = _one_line(capsys)
        assert f"{path}: node: expected a plain name" in err and repr(node) in err


def test_a_loop_rate_other_than_the_profiles_is_warned_by_check_and_run(tmp_path, capsys):
    """The control laws advance by the profile's period each cycle: a loop at another rate
    runs them as if retuned. `check` and `run` say so per axis, with both rates; at the
    profile's own rate they say nothing of it."""
    path = _config(tmp_path, loop={"rate_hz": 250}, axis={"profile": "hda_wheel_motor"})
    assert main(["check", path]) == 0
    err = capsys.readouterr().err
    line = next(ln for ln in err.splitlines() if "Hz" in ln)
    assert line.startswith(f"grc-hil check: warning: {path}: axes[0].profile: ")
    assert (
        "set for 1000 Hz, the loop runs at 250 Hz" in line
        and "axis a's laws advance by 1 ms per 4 ms" in line
    )
    assert main(["run", path, "--duration", "0.05"]) == 0
    err = capsys.readouterr().err
    assert any("the loop runs at 250 Hz" in ln and "WARNING" in ln for ln in err.splitlines()), err
    same = _config(tmp_path, loop={"rate_hz": 1000}, axis={"profile": "hda_wheel_motor"})
    assert main(["check", same]) == 0
    assert "the loop runs at" not in capsys.readouterr().err


@pytest.mark.parametrize("bus", ["inproc", "virtual:channel=rig0"])
def test_a_daemon_axis_on_an_in_process_bus_is_warned(tmp_path, capsys, bus):
    """An in-process bus reaches no device or emulator in another process: `check` and `run`
    say so for the axis (a socketcan or ecat bus says nothing of it)."""
    path = _config(tmp_path, loop={"rate_hz": 1000}, axis={"bus": bus})
    assert main(["check", path]) == 0
    err = capsys.readouterr().err
    kind = bus.split(":")[0]
    line = next(ln for ln in err.splitlines() if "reaches only this process" in ln)
    assert line.startswith(f"grc-hil check: warning: {path}: axes[0].bus: {kind} reaches only")
    assert main(["run", path, "--duration", "0.05"]) == 0
    assert "reaches only this process" in capsys.readouterr().err
    other = _config(tmp_path, loop={"rate_hz": 1000}, axis={"bus": "ecat-udp:host=127.0.0.1,port=34980"})
    assert main(["check", other]) == 0
    assert "reaches only this process" not in capsys.readouterr().err


@pytest.mark.parametrize("name", ["um/**", "my cylinder", "a$b", "-x"])
def test_a_profile_name_that_is_no_plain_name_is_refused(tmp_path, capsys, name):
    """A sim's axis is named after its profile, and that name is a segment of its MCAP topics
    and Zenoh keys (`/grc/<axis>/state`): the one rule for node and axis names holds for it."""
    from grc_hil.config.profile import resolve

    raw = yaml.safe_load(open(resolve("universal_motor_eda")).read())
    raw["name"] = name
    prof = tmp_path / "p.yaml"
    prof.write_text(yaml.safe_dump(raw))
    for cmd in (["check", str(prof)], ["sim", str(prof), "--duration", "0.1"]):
        assert main(cmd) == 2
        err = _one_line(capsys)
        assert f"{prof}: name: expected a plain name" in err and repr(name) in err, err


@pytest.mark.parametrize("bus", ["inproc", "inproc:name=x", "virtual:channel=grc9"])
def test_emulate_on_a_bus_no_other_process_can_join_is_refused(bus, capsys):
    assert _exit_code(["emulate", "universal_motor_eda", "--bus", bus, "--duration", "0.01"]) == 2
    err = _one_line(capsys)
    assert f"--bus {bus}" in err and "reaches only this process" in err and "socketcan" in err
