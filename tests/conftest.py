"""Shared fixtures. Shared helpers live in modules of their own: fakes.py (loop fakes),
rig.py (daemon and emulator processes), wsclient.py (a WebSocket client)."""

from __future__ import annotations

import json
import os
import sys
from collections import Counter

import pytest
from rig import Proc


@pytest.fixture(autouse=True)
def _process_settings():
    """The daemon sets process-wide settings (the interpreter's switch interval, the
    scheduling policy, the CPUs); a test that runs it in-process gives the next test, and
    the processes it starts, which inherit them, the settings it found."""
    switch = sys.getswitchinterval()
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    cpus = os.sched_getaffinity(0)
    yield
    sys.setswitchinterval(switch)
    if os.sched_getaffinity(0) != cpus:
        os.sched_setaffinity(0, cpus)
    if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
        os.sched_setscheduler(0, policy, param)


def _no_constant(c: str):
    pytest.fail(f"{c} in a logged message (not JSON)")


#: a state message's fields keyed by name (grc_hil.state/2), and the list naming their keys
_KEYED = {
    "x": "state_names",
    "x_d": "state_names",
    "e": "state_names",
    "z": "state_names",
    "chi_hat": "u_names",
    "u": "u_names",
    "u_sat": "u_names",
    "saturated": "u_names",
}


def _declared(schema: dict, field: str) -> set:
    return set(schema.get("properties", {}).get(field, {}).get("properties", {}))


def _check_mcap_schemas(*paths, names: bool = True) -> Counter:
    """Validate every message of MCAP file(s) against the JSON Schema its channel declares
    (draft-07); returns the message count per topic. Fails on the first invalid message,
    naming topic, index and the validator's reason. With `names`, a state channel's schema
    must also name every key its messages carry (x.x_L, chi_hat.u0, chi_hat.ui4, ...: the
    paths a plot tool offers from the schema), from its first message on, and its names
    lists (state_names, u_names, integral_names)."""
    import jsonschema
    from mcap.reader import make_reader

    counts: Counter = Counter()
    validators: dict = {}
    for path in paths:
        with open(path, "rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
                assert channel.message_encoding == "json", channel.topic
                assert schema is not None and schema.encoding == "jsonschema", channel.topic
                key = (str(path), schema.id)
                v = validators.get(key)
                if v is None:
                    doc = json.loads(schema.data)
                    jsonschema.Draft7Validator.check_schema(doc)
                    v = validators[key] = jsonschema.Draft7Validator(doc)
                body = json.loads(msg.data, parse_constant=_no_constant)
                err = next(iter(v.iter_errors(body)), None)
                assert err is None, (
                    f"{path}: {channel.topic} message {counts[channel.topic]} fails {schema.name}: "
                    f"{err.message} at {list(err.absolute_path)}"
                )
                if names and schema.name == "grc_hil.state/2":
                    where = f"{path}: {channel.topic} message {counts[channel.topic]}"
                    for field, order in _KEYED.items():
                        have = _declared(v.schema, field)
                        missing = set(body.get(field) or ()) - have
                        assert not missing, f"{where}: {field}.{sorted(missing)} not named by its schema"
                        listed = set(body.get(order) or ())
                        if field not in ("x", "x_d", "e"):  # z and the controls' fields
                            listed |= set(body.get("integral_names") or ())
                        assert listed <= have, f"{where}: {field} lacks {sorted(listed - have)}"
                counts[channel.topic] += 1
    return counts


@pytest.fixture
def check_mcap_schemas():
    """`check_mcap_schemas(path, ..., names=True)`: every message validates against its
    channel's schema, and a state channel's schema names every key of its messages."""
    return _check_mcap_schemas


@pytest.fixture
def procs():
    """Child processes (rig.Proc) a test starts; killed when it ends."""
    started: list[Proc] = []
    yield started
    for p in reversed(started):
        p.kill()


def pytest_collection_modifyitems(config, items):
    """vcan tests need a real vcan0 and run only when asked for (`-m vcan`, inside
    tools/vcan-rig): another -m expression (`-m "not slow"`) replaces the configured
    `-m 'not vcan'`, so they are deselected here unless the expression names them."""
    if "vcan" in (config.getoption("markexpr") or ""):
        return
    keep = [it for it in items if it.get_closest_marker("vcan") is None]
    if len(keep) < len(items):
        config.hook.pytest_deselected(items=[it for it in items if it.get_closest_marker("vcan")])
        items[:] = keep
